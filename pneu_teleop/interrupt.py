"""
Ctrl-C while a graph runs: a first one ends the run in order, a second one at once.

Used by :mod:`pneu_teleop.graph_run` (its waits raise KeyboardInterrupt between spins; the
nodes are a clean-up of the forced exit), by :mod:`pneu_teleop.graph_hosts` (the hosts are
one too) and by :mod:`pneu_teleop.cli` (its main thread leaves the exit to a forced one).
"""

import contextlib
import os
import signal
import subprocess
import sys
import threading


class _Interrupted:
    """
    SIGINT while a graph runs: noted by the handler, raised between two spins; twice: force.

    A KeyboardInterrupt raised inside this rclpy's EventsExecutor does not unwind cleanly
    (a Ctrl-C could hang the run), so the handler only takes note. A second SIGINT stops at
    once: a watcher thread reads the signals from Python's wakeup fd, which the C-level
    handler writes even while the main thread is stuck in C code and runs no Python handler
    (a two-host run once ignored Ctrl-C for over 3 min, its main thread inside a spin). It
    runs the registered clean-ups (kill the nodes, remove the hosts), then exits with 130.
    """

    def __init__(self, force_exit=os._exit):
        self.requested = False
        self.previous = None
        self.previous_fd = None
        self.write_fd = None
        self.cleanups = []  # run, newest first, before a forced exit
        self.force_exit = force_exit
        self.forcing = threading.Event()  # the watcher has begun a forced exit
        self.forced = threading.Event()   # ... and force_exit returned (a test's stand-in)

    def install(self):
        """Take SIGINT over (from the main thread only; elsewhere signals are not ours)."""
        if threading.current_thread() is not threading.main_thread():
            return
        self.previous = signal.signal(signal.SIGINT, self._note)
        read_fd, self.write_fd = os.pipe()
        os.set_blocking(self.write_fd, False)
        self.previous_fd = signal.set_wakeup_fd(self.write_fd, warn_on_full_buffer=False)
        threading.Thread(target=self._watch, args=(read_fd,), daemon=True,
                         name='pneu-teleop-sigint').start()

    def _note(self, signum, frame):
        self.requested = True

    def _watch(self, read_fd):
        seen = 0
        with os.fdopen(read_fd, 'rb', buffering=0) as signals:
            while True:
                received = signals.read(64)
                if not received:
                    return  # restore() closed the other end
                seen += received.count(signal.SIGINT)
                if seen >= 2:
                    self._force()
                    return

    def _force(self):
        self.forcing.set()
        sys.stderr.write('pneu-teleop: second Ctrl-C: killing the nodes and exiting now\n')
        try:
            for cleanup in reversed(list(self.cleanups)):
                try:
                    cleanup()
                except (OSError, RuntimeError, ValueError, subprocess.SubprocessError) as error:
                    sys.stderr.write(f'pneu-teleop: clean-up failed: {error}\n')
        finally:
            self.force_exit(130)  # whatever a clean-up raised
            self.forced.set()

    def await_forced_exit(self, timeout=60.0):
        """
        Let a forced exit that has begun end the process, rather than the main thread's return.

        :param timeout: seconds to wait at most for the watcher
        """
        if self.forcing.is_set():
            self.forced.wait(timeout)

    @contextlib.contextmanager
    def cleanup(self, function):
        """
        Register a clean-up of a forced exit for the duration of a ``with`` block.

        :param function: called with no arguments, newest first, before the exit
        """
        self.cleanups.append(function)
        try:
            yield
        finally:
            self.cleanups.remove(function)

    def restore(self):
        """Give SIGINT back to the handler it had; stop watching."""
        if self.previous is None:
            return
        signal.signal(signal.SIGINT, self.previous)
        signal.set_wakeup_fd(self.previous_fd)
        os.close(self.write_fd)
        self.previous = self.previous_fd = self.write_fd = None

    def check(self):
        """Raise KeyboardInterrupt once a SIGINT has been noted."""
        if self.requested:
            self.requested = False
            raise KeyboardInterrupt


INTERRUPT = _Interrupted()
