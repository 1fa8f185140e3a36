"""
The slave controller's supervision: which command answers which state, and when to be safe.

A pure state machine around :class:`~pneu_teleop.core.controllers.Controller` (DESIGN
sections 1, 3 and 4); the ``controller`` node decodes messages, calls it and publishes what it
returns. Time comes from an injected clock (monotonic seconds), so every rule is testable
without waiting.

Pairing: the state x(t_k) is answered with the window stamped t_k if there is one (in
lockstep the master publishes one sample ahead, so there is), else with the newest window
shifted to start at t_k by its stamp (real time, where master and plant keep their own sample
clocks; ``unpaired_references``). In lockstep a state waits for the window of t_k; states
that arrive meanwhile (a replayed bag does not wait for answers) queue up and are answered in
order. A re-sent state that was just answered gets the same answer again; in lockstep one
already queued or answered earlier is dropped, so each sample is computed once (both counted
as ``duplicate_states``). A command carries the state's stamp.

Safety:

- a non-finite state or window, or one with a value beyond ``MAX_MAGNITUDE`` (1e308 is
  finite, and no measurement), is dropped and counted (``rejected_inputs``), never used;
- until a state and a window have both arrived once, states are answered with the safe
  command (start-up, not a fault; ``waiting_for_reference``);
- a state older than ``state_timeout`` or a window older than ``reference_timeout`` on the
  clock (``lockstep_timeout`` for both in lockstep, where sim time may legitimately pause),
  latches a fault (``stale_events``) on the first watchdog check that sees it if the check
  before came on time (within two watchdog periods; real time), else on the second check in
  a row: after a gap the inputs may still be queued behind the check, but checks on time
  mean this process ran, and its executor takes events in their order of arrival;
- in real time a window older than the state by more than ``reference_timeout`` (by their
  stamps) is never used: the state waits for a fresher one (``stale_reference_waits``), so a
  stall of this process cannot answer queued states from a dead master's last window;
- a computed command or estimate that is not finite latches a fault;
- in real time, a gap between two watchdog checks longer than ``state_timeout`` (this
  process was stalled: SIGSTOP, starvation) latches a fault (``controller stalled``), seen by
  the next check or by the first input that arrives before it: the actuator's own watchdog
  has vented meanwhile, and answering the queued states would resume motion without the
  operator;
- in a fault every command is the safe command (``vent`` = 0 Pa, ``hold`` = the last valid
  command, both clipped to the limits), on each state and on each watchdog tick while no state
  arrives, until :meth:`Supervisor.reset` succeeds, which it does only with fresh inputs; it
  restarts the estimator and the command history.
"""

import collections
from dataclasses import dataclass
from typing import Callable, NamedTuple, Sequence

from pneu_teleop.core.controllers import Controller
from pneu_teleop.core.node_configs import ControllerConfig, RunSettings
from pneu_teleop.core.parameters import SAFE_MODES
from pneu_teleop.core.sample_grid import finite, physical, StampedBuffer

WATCHDOG_PERIOD = 0.005  # s: the freshness check runs at 200 Hz
# a check at most this many watchdog periods after the one before came on time (no stall)
ON_TIME_PERIODS = 2
# lockstep: windows kept while their states are awaited (interface.qos.LOCKSTEP's depth)
LOCKSTEP_WINDOWS = 20_000

# why a command is published
CONTROL = 'control'      # u_k of the law, for a state
FAULT = 'fault'          # the safe command for a state, in a fault
STARTUP = 'startup'      # the safe command for a state before any window arrived
DISABLED = 'disabled'    # the safe command for a state while the controller is disabled
DUPLICATE = 'duplicate'  # a re-sent state: the answer it already had
LATCHED = 'latched'      # a fault has just latched: the safe command at once
WATCHDOG = 'watchdog'    # in a fault while no state arrives: the safe command again
SHUTDOWN = 'shutdown'    # on the way out
# states that went through the loop: their latency and work time are loop statistics
LOOP_REASONS = frozenset((CONTROL, FAULT))

COUNTERS = ('rejected_inputs', 'stale_events', 'unpaired_references', 'faults',
            'duplicate_states', 'waiting_for_reference', 'stale_reference_waits')

Window = Sequence[Sequence[float]]  # (x1D, x2D, x3D), one value per point


@dataclass(frozen=True)
class SupervisorSettings:
    """
    The controller parameters the supervisor obeys, typed.

    :param safe_mode: ``vent`` (0 Pa) or ``hold`` (the last valid command)
    :param state_timeout: a state older than this is stale (s, real time)
    :param reference_timeout: a window older than this is stale (s, real time), and one
        older than the state by more than this is never used
    :param lockstep: deterministic sim-time run: each state waits for its own window
    :param lockstep_timeout: both timeouts in lockstep (s)
    :param period_ns: the sample period T (ns)
    :param watchdog_period: the period of :meth:`Supervisor.on_watchdog` (s)
    """

    safe_mode: str = 'vent'
    state_timeout: float = 0.05
    reference_timeout: float = 0.1
    lockstep: bool = False
    lockstep_timeout: float = 1.0
    period_ns: int = 1_000_000
    watchdog_period: float = WATCHDOG_PERIOD

    def __post_init__(self):
        if self.safe_mode not in SAFE_MODES:
            raise ValueError(f'safe_mode: one of {SAFE_MODES} is required, '
                             f'got {self.safe_mode!r}')
        if self.period_ns <= 0:
            raise ValueError(f'period_ns must be positive, got {self.period_ns}')

    @classmethod
    def from_config(cls, config: ControllerConfig, run: RunSettings,
                    period_ns: int) -> 'SupervisorSettings':
        """
        Build the settings from the controller's typed configuration.

        :param config: the controller's configuration (safe mode, timeouts)
        :param run: the shared run settings (lockstep and its timeout)
        :param period_ns: the sample period T (ns)
        :returns: the settings
        """
        return cls(safe_mode=config.safe_mode, state_timeout=config.state_timeout,
                   reference_timeout=config.reference_timeout, lockstep=run.lockstep,
                   lockstep_timeout=run.lockstep_timeout, period_ns=period_ns)

    def timeouts(self) -> tuple[float, float]:
        """
        Return the watchdog's (state, reference) timeouts.

        :returns: seconds; ``lockstep_timeout`` for both in lockstep
        """
        if self.lockstep:
            return self.lockstep_timeout, self.lockstep_timeout
        return self.state_timeout, self.reference_timeout


class Command(NamedTuple):
    """A command to publish: u (Pa) for the state stamped ``stamp`` (ns), d estimate, why."""

    stamp: int
    command: float
    estimate: float
    reason: str


class Supervisor:
    """
    Decide the command for each state, window and watchdog tick.

    Each input method returns the commands to publish, in order (often none or one).

    :param config: the controller's :class:`~pneu_teleop.core.node_configs.ControllerConfig`
    :param settings: the :class:`SupervisorSettings`
    :param clock: a callable of no arguments returning monotonic seconds
    :param enabled: whether it commands motion from the start (else the safe pressure until
        :meth:`set_enabled`)
    """

    def __init__(self, config: ControllerConfig, settings: SupervisorSettings,
                 clock: Callable[[], float], enabled: bool = True):
        self.config = config  # the newest: its limits clip the safe command at once
        self.settings = settings
        self.clock = clock
        self.controller = Controller(config)
        self.counters = dict.fromkeys(COUNTERS, 0)
        # lockstep: windows may run far ahead of states (a replayed bag into a starved
        # process, whose executor may take one queue before the other): every window is kept
        # until its state is answered, as many as a lockstep reader holds
        self.references = StampedBuffer(LOCKSTEP_WINDOWS if settings.lockstep else 64)
        self.pending_state = None  # real time: the newest state not answered yet
        self.waiting_states = collections.deque()  # lockstep: states awaiting their window
        self.last_answer = None  # (stamp, command, estimate) of the last state answered
        self.last_state_time = None
        self.last_reference_time = None
        self.last_valid_command = 0.0
        self.fault = ''
        self.stale_seen = False  # the previous watchdog check found an input stale
        self.last_check_time = None  # when the watchdog last ran (a stall shows as a gap)
        self.checks_on_time = False  # the last check came within ON_TIME_PERIODS of the one before
        self.enabled = enabled

    def configure(self, config: ControllerConfig, settings: SupervisorSettings) -> None:
        """
        Take new parameters: the law's from the next sample on (bumplessly), the rest now.

        :param config: the new ``ControllerConfig``
        :param settings: the new settings (``lockstep`` and ``period_ns`` are read-only)
        :raises ValueError: when ``lockstep`` or ``period_ns`` would change
        """
        if (settings.lockstep, settings.period_ns) != \
                (self.settings.lockstep, self.settings.period_ns):
            raise ValueError('lockstep and period_ns are fixed at start-up')
        self.config, self.settings = config, settings
        self.controller.configure(config)

    # inputs -----------------------------------------------------------------------------
    def on_state(self, stamp_ns: int, x1: float, x2: float,
                 effort: float = 0.0) -> list[Command]:
        """
        Take x(t_k) and answer it with u_k, now or once its window is here.

        :param stamp_ns: the state's stamp t_k (ns)
        :param x1: position (m)
        :param x2: rate (m/s)
        :param effort: the actuator force A u_applied over the last sample (N), for the
            delay estimator; a non-finite one counts as 0 (the estimator then holds)
        :returns: the commands to publish
        """
        out = []
        self._latch_if_stalled(out)
        self._take_state(out, stamp_ns, x1, x2, effort if physical(effort) else 0.0)
        return out

    def on_window(self, stamp_ns: int, window: Window) -> list[Command]:
        """
        Store a reference window under its stamp; answer the states that waited for it.

        :param stamp_ns: the stamp of its first point (ns)
        :param window: (x1D, x2D, x3D), one value per point
        :returns: the commands to publish
        """
        out = []
        self._latch_if_stalled(out)
        self._store_window(out, stamp_ns, window)
        return out

    def on_watchdog(self) -> list[Command]:
        """
        Check input freshness; in a fault, keep the safe command flowing.

        A stale input latches on the first check that sees it when the previous check came
        on time (real time), so a dead input latches within its timeout + one watchdog
        period. After a gap (a stall of this process), or in lockstep, staleness must be
        seen on two checks in a row: the executor may run the watchdog before the inputs
        that queued up meanwhile, and a live input must not be taken for a dead one.

        :returns: the commands to publish
        """
        out = []
        self._check(out)
        return out

    def reset(self) -> tuple[bool, str]:
        """
        Clear a latched fault if the inputs are fresh; restart the estimator and history.

        :returns: (success, message); the message says why a reset was refused
        """
        if not self.fault:
            return True, 'no fault'
        reason = self._stale()
        if reason or self.last_state_time is None or self.last_reference_time is None:
            return False, f'fault kept ({self.fault}): inputs not fresh: ' + \
                (reason or 'no input yet')
        self.fault = ''
        self.controller.reset()
        return True, 'fault cleared; estimator restarted'

    def set_enabled(self, enable: bool) -> tuple[bool, str]:
        """
        Enable motion, or disable it (the safe pressure for every state from now on).

        Enabling restarts the estimator and the command history, as a reset does: while
        disabled the actuator had the safe pressure, not what the history holds. A latched
        fault stays latched: enabling never resumes motion past it.

        :param enable: True to enable, False to disable
        :returns: (success, message)
        """
        if not enable:
            self.enabled = False
            return True, 'disabled: the safe pressure for every state'
        if self.enabled:
            return True, 'already enabled'
        self.enabled = True
        self.controller.reset()
        if self.fault:
            return True, f'enabled; fault still latched ({self.fault}): call reset_fault'
        return True, 'enabled; estimator restarted'

    def shutdown_command(self) -> Command:
        """
        Return the command to publish on the way out: the safe one, at the last stamp.

        :returns: the command
        """
        return self._safe(SHUTDOWN)

    def safe_command(self) -> float:
        """
        Return the documented safe pressure: vent (0 Pa) or hold, within the limits.

        :returns: the command (Pa)
        """
        value = 0.0 if self.settings.safe_mode == 'vent' else self.last_valid_command
        return min(max(value, self.config.pressure_min), self.config.pressure_max)

    # the rules: each appends the commands to publish to ``out`` -----------------------
    def _safe(self, reason):
        stamp = self.last_answer[0] if self.last_answer else 0
        return Command(stamp, self.safe_command(), self.controller.estimate, reason)

    def _take_state(self, out, stamp, x1, x2, effort):
        if not physical(x1, x2):
            self.counters['rejected_inputs'] += 1
            return
        self.last_state_time = self.clock()
        if self.last_answer is not None and self.last_answer[0] == stamp:
            self.counters['duplicate_states'] += 1  # a re-send: the same answer again
            out.append(Command(*self.last_answer, DUPLICATE))
            return
        if self.settings.lockstep:
            self._queue(out, stamp, x1, x2, effort)
            return
        self.pending_state = (stamp, x1, x2, effort)
        self._try_compute(out)

    def _queue(self, out, stamp, x1, x2, effort):
        waiting, last = self.waiting_states, self.last_answer
        newest = waiting[-1][0] if waiting else (last[0] if last is not None else None)
        if newest is not None and stamp <= newest:
            # a re-send of a state already taken: each sample is computed once
            self.counters['duplicate_states'] += 1
            return
        waiting.append((stamp, x1, x2, effort))
        self._answer_waiting(out)

    def _answer_waiting(self, out):
        """Lockstep: answer the waiting states in order, each once its window is here."""
        while self.waiting_states and self.pending_state is None and (
                self.fault or self.references.get(self.waiting_states[0][0]) is not None):
            self.pending_state = self.waiting_states.popleft()
            self._try_compute(out)
            if self.pending_state is None:  # answered: its window is needed no more
                self.references.discard_through(self.last_answer[0])

    def _store_window(self, out, stamp, window):
        if not physical(*window[0], *window[1], *window[2]):
            self.counters['rejected_inputs'] += 1
            return
        self.last_reference_time = self.clock()
        self.references.put(stamp, window)
        if self.settings.lockstep:
            self._answer_waiting(out)
        elif self.pending_state is not None:
            self._try_compute(out)

    def _try_compute(self, out):
        stamp, x1, x2, effort = self.pending_state
        window = self.references.get(stamp)
        if window is None:
            newest = self.references.newest()
            if not self.fault and self._held_back(out, stamp, newest):
                return
            if newest is not None:
                window = _aligned(newest[1], stamp - newest[0], self.settings.period_ns)
                self.counters['unpaired_references'] += 1
        self.pending_state = None
        self._answer(out, stamp, x1, x2, effort, window)

    def _held_back(self, out, stamp, newest):
        """Outside a fault, tell whether a state without its own window is done for now."""
        if self.settings.lockstep:
            return True  # wait for the window of this very sample
        if newest is None:
            # start-up, no reference yet: the safe command, not a fault
            self.pending_state = None
            self.counters['waiting_for_reference'] += 1
            self.last_answer = (stamp, self.safe_command(), self.controller.estimate)
            out.append(Command(*self.last_answer, STARTUP))
            return True
        # judged on the stamps too: a window older than the state by more than the timeout
        # is never used. The state waits for a fresh window (after a stall of the whole
        # machine it comes at once); if none comes, the watchdog latches the fault and the
        # state gets the safe command.
        if (stamp - newest[0]) * 1e-9 > self.settings.reference_timeout:
            self.counters['stale_reference_waits'] += 1
            return True
        return False

    def _answer(self, out, stamp, x1, x2, effort, window):
        if self.fault or not self.enabled:
            command, estimate = self.safe_command(), self.controller.estimate
            reason = FAULT if self.fault else DISABLED
        else:
            command = self.controller.compute(x1, x2, window, effort)
            estimate, reason = self.controller.estimate, CONTROL
            if not finite(command, estimate):
                self._latch(out, 'computed command is not finite')
                command, reason = self.safe_command(), FAULT
            else:
                self.last_valid_command = command
        self.last_answer = (stamp, command, estimate)
        out.append(Command(stamp, command, estimate, reason))

    def _latch(self, out, reason):
        if self.fault:
            return
        self.fault = reason
        self.counters['faults'] += 1
        out.append(self._safe(LATCHED))

    def _stale(self):
        if self.last_state_time is None or self.last_reference_time is None:
            return ''  # start-up: nothing to go stale yet (states get the safe command)
        now = self.clock()
        state_timeout, reference_timeout = self.settings.timeouts()
        if now - self.last_state_time > state_timeout:
            return f'state stale for {now - self.last_state_time:.3f} s'
        if now - self.last_reference_time > reference_timeout:
            return f'reference stale for {now - self.last_reference_time:.3f} s'
        return ''

    def _stalled(self):
        """
        Real time: how long this process went without a watchdog check, if too long.

        Also notes whether this check came on time (``checks_on_time``).
        """
        reason = self._stall_seen()
        now = self.clock()
        self.checks_on_time = not self.settings.lockstep and \
            self.last_check_time is not None and \
            now - self.last_check_time <= ON_TIME_PERIODS * self.settings.watchdog_period
        self.last_check_time = now
        return reason

    def _stall_seen(self):
        now = self.clock()
        gap = 0.0 if self.last_check_time is None else now - self.last_check_time
        started = self.last_state_time is not None and self.last_reference_time is not None
        if self.settings.lockstep or not started or gap <= self.settings.state_timeout:
            return ''
        return f'controller stalled for {gap:.3f} s'

    def _latch_if_stalled(self, out):
        """
        Latch before answering an input that finds the watchdog silent too long.

        After a stall the executor may run the queued inputs before the watchdog: the first
        of them, not the next check, must see the gap, or fresh states would be answered
        (motion resumed) for up to a watchdog period.
        """
        stalled = '' if self.fault else self._stall_seen()
        if stalled:
            self._latch(out, stalled)

    def _check(self, out):
        stalled = self._stalled()
        if stalled and not self.fault:
            # the actuator vented meanwhile (its command_timeout): going on would resume
            # motion by itself, so the stall latches, whatever the queued inputs say
            self._latch(out, stalled)
            if self.pending_state is not None:
                self._try_compute(out)
            return
        reason = self._stale()
        if reason and not self.fault and not self.stale_seen and not self.checks_on_time:
            self.stale_seen = True
            return
        self.stale_seen = bool(reason)
        if reason and not self.fault:
            self.counters['stale_events'] += 1
            self._latch(out, reason)
            if self.pending_state is not None:
                self._try_compute(out)
            self._answer_waiting(out)
        elif self.fault and self.last_state_time is not None and \
                self.clock() - self.last_state_time > self.settings.watchdog_period:
            out.append(self._safe(WATCHDOG))


def _aligned(window, lag_ns, period_ns):
    """Drop the points of a window that lie before the state's time (real time only)."""
    shift = (lag_ns + period_ns // 2) // period_ns
    if shift <= 0:
        return window
    shift = min(shift, len(window[0]) - 1)
    return tuple(column[shift:] for column in window)
