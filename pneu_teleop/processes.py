"""
Child processes of a run: started in sessions of their own, stopped in order, cleaned up.

Every process gets SIGINT (each publishes its safe output on the way out); one that has not
exited after a grace period is killed, and the Fast DDS shared-memory files it leaves are
cleaned. A node started here ends, as on SIGTERM, when the run that started it is gone, even
killed with SIGKILL (:func:`child_environment`).
"""

import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

GRACE = 8.0
# the plant is stopped first, so the other nodes are not flooded while they shut down;
# the recorder last, so it has every message the others published on their way out
STOP_FIRST = ('plant_simulator',)
STOP_LAST = ('recorder',)


def child_environment(env):
    """
    Return a node's environment, naming this process as the one the node must not outlive.

    Only from the main thread: Linux sends the parent-death signal when the thread that
    started the child ends, and the main thread lives as long as the run
    (:func:`pneu_teleop.nodes.lifecycle.follow_parent`).

    :param env: the environment to start from (``None``: this process's)
    :returns: a new dict
    """
    from pneu_teleop.nodes.lifecycle import PARENT_PID_VARIABLE
    env = dict(os.environ if env is None else env)
    env.pop(PARENT_PID_VARIABLE, None)
    if threading.current_thread() is threading.main_thread():
        env[PARENT_PID_VARIABLE] = str(os.getpid())
    return env


def start_process(command, log_path, env):
    """
    Start a child process in a session of its own, its output into a log file.

    :param command: the command line
    :param log_path: where stdout and stderr go
    :param env: its environment
    :returns: the :class:`subprocess.Popen`
    """
    log = open(log_path, 'w', encoding='utf-8')
    try:
        return subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                env=child_environment(env), start_new_session=True)
    finally:
        log.close()


def cpu_seconds(pid):
    """
    Return the CPU time (user + system, all threads) a process has used.

    :param pid: the process id
    :returns: seconds, or ``None`` when it is gone
    """
    try:
        fields = pathlib.Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def stop_processes(processes):
    """
    Stop child processes: SIGINT, a grace period, then SIGKILL and a shared-memory clean-up.

    :param processes: {name: Popen}
    :returns: {name: exit code}
    """
    first = [name for name in STOP_FIRST if name in processes]
    last = [name for name in STOP_LAST if name in processes]
    middle = [name for name in processes if name not in first + last]
    for group in (first, middle):
        for name in group:
            if processes[name].poll() is None:
                _signal_session(processes[name], signal.SIGINT)
        for name in group:
            _exited_within(processes[name], GRACE / 2)
    for process in processes.values():
        if process.poll() is None:
            _signal_session(process, signal.SIGINT)
    deadline = time.monotonic() + GRACE
    killed = False
    for process in processes.values():
        if not _exited_within(process, max(0.1, deadline - time.monotonic())):
            _signal_session(process, signal.SIGKILL)
            process.wait()
            killed = True
    if killed:
        clean_shared_memory()
    return {name: process.returncode for name, process in processes.items()}


def kill_processes(processes):
    """
    Kill child processes at once, each with its session (a forced exit: no grace period).

    :param processes: {name: Popen}
    """
    running = [p for p in list(processes.values()) if p.poll() is None]  # another thread's
    for process in running:
        _signal_session(process, signal.SIGKILL)
    for process in running:
        _exited_within(process, GRACE)  # fastdds shm clean skips live processes' files
    clean_shared_memory()


def _signal_session(process, signum):
    """
    Signal a child's session; one that ended meanwhile is no error.

    A child can exit between ``poll()`` and the signal, and a forced exit's thread kills the
    sessions while the orderly stop goes on (a run under load once ended with "No such
    process" instead of its exit code 130).
    """
    try:
        os.killpg(process.pid, signum)
    except ProcessLookupError:
        return


def clean_shared_memory():
    """Remove the Fast DDS shared-memory files that killed processes leave in /dev/shm."""
    tool = pathlib.Path(sys.executable).with_name('fastdds')
    if tool.exists():
        subprocess.run([str(tool), 'shm', 'clean'], capture_output=True, check=False,
                       timeout=30)


def _exited_within(process, seconds):
    try:
        process.wait(timeout=seconds)
    except subprocess.TimeoutExpired:
        return False
    return True
