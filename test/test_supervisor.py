"""
The controller's supervision, pure: a fake clock, no rclpy, no sleeps.

Each test names the rule of :mod:`pneu_teleop.core.supervisor` it checks.
"""

import dataclasses
import math
import os
import pathlib
import subprocess
import sys

from pneu_teleop.core import parameters as param_table
from pneu_teleop.core.config import resolve_values
from pneu_teleop.core.controllers import Controller
from pneu_teleop.core.node_configs import controller_config, run_settings
from pneu_teleop.core.supervisor import (
    Command, CONTROL, DISABLED, DUPLICATE, FAULT, LATCHED, SHUTDOWN, STARTUP, Supervisor,
    SupervisorSettings, WATCHDOG)
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
T_NS = 1_000_000  # T = 1 ms, the default sample period
POINTS = 21       # delay_steps + 1, the default window


class FakeClock:
    """Monotonic seconds that move only when told."""

    def __init__(self, start=1000.0):
        self.now = start

    def __call__(self):
        return self.now

    def advance(self, seconds):
        self.now += seconds


def make(**values):
    """Return a supervisor built from the parameter table with overrides, and its clock."""
    resolved = resolve_values({param_table.CONTROLLER: values}, 'test')[param_table.CONTROLLER]
    config = controller_config(resolved, 'test')
    settings = SupervisorSettings.from_config(config, run_settings(resolved),
                                              round(resolved['sample_period'] * 1e9))
    clock = FakeClock()
    return Supervisor(config, settings, clock, enabled=config.start_enabled), clock


def window(x1=0.01, points=POINTS):
    """Return a constant reference window: x1D at every point, x2D = x3D = 0."""
    return [x1] * points, [0.0] * points, [0.0] * points


def ramp(points=POINTS):
    """Return a window whose point i has x1D = i mm, x2D = 2 i mm/s, x3D = 3 i mm/s^2."""
    return ([1e-3 * i for i in range(points)], [2e-3 * i for i in range(points)],
            [3e-3 * i for i in range(points)])


def spy(supervisor):
    """Record every Controller.compute call as (x1, x2, refs); the calls still happen."""
    calls = []
    compute = supervisor.controller.compute

    def recording(x1, x2, refs, effort=0.0):
        calls.append((x1, x2, tuple(tuple(column) for column in refs)))
        return compute(x1, x2, refs, effort)
    supervisor.controller.compute = recording
    return calls


def latch_by_staleness(supervisor, clock):
    """Let the inputs go stale and run the two watchdog checks that latch the fault."""
    clock.advance(1.0)
    first = supervisor.on_watchdog()
    return first + supervisor.on_watchdog()


def running(**values):
    """Return a supervisor that has answered state 0 with window 0, its clock and answer."""
    supervisor, clock = make(**values)
    supervisor.on_window(0, window())
    answer = supervisor.on_state(0, 0.0, 0.0)
    return supervisor, clock, answer


# pairing ------------------------------------------------------------------------------------
def test_a_state_is_answered_with_the_window_of_its_stamp():
    """Pairing: x(t_k) is answered with the window stamped t_k (Eq. 9 at rest: c1 c2 x1D)."""
    supervisor, _ = make(mode='baseline', delay_steps=0)
    calls = spy(supervisor)
    assert supervisor.on_window(0, window(points=1)) == []
    answers = supervisor.on_state(0, 0.0, 0.0)
    assert answers == [Command(0, pytest.approx(40 * 25 * 0.01), 0.0, CONTROL)]
    assert calls == [(0.0, 0.0, ((0.01,), (0.0,), (0.0,)))]
    assert supervisor.counters['unpaired_references'] == 0


@pytest.mark.parametrize('lag_ns, shift', [
    (3 * T_NS, 3),                  # 3 ms after the window: points 3.. start at t_k
    (2 * T_NS + 600_000, 3),        # 2.6 ms: rounded to the nearest sample, 3
    (2 * T_NS + 400_000, 2),        # 2.4 ms: 2
    (30 * T_NS, POINTS - 1),        # beyond the window's end: its last point only
    (-2 * T_NS, 0),                 # a window newer than the state: used as it is
])
def test_an_unpaired_state_takes_the_newest_window_shifted_by_its_stamp(lag_ns, shift):
    """
    Pairing, real time: without the window of t_k, the newest is shifted to start at t_k.

    The shift is round(lag / T) points, at most all but the last (held beyond the end):
    hand-derived per case.
    """
    supervisor, _ = make()
    calls = spy(supervisor)
    stamp = 10 * T_NS
    supervisor.on_window(stamp - lag_ns, ramp())
    assert supervisor.on_window(stamp - lag_ns - T_NS, window()) == []  # older: not newest
    [answer] = supervisor.on_state(stamp, 0.0, 0.0)
    assert answer.stamp == stamp and answer.reason == CONTROL
    x1, x2, x3 = ramp()
    assert calls == [(0.0, 0.0, (tuple(x1[shift:]), tuple(x2[shift:]), tuple(x3[shift:])))]
    assert supervisor.counters['unpaired_references'] == 1


def test_a_state_re_sent_after_its_answer_gets_the_same_answer_again():
    """Duplicates, real time: a state with the stamp just answered is not computed again."""
    supervisor, _, [first] = running()
    calls = spy(supervisor)
    assert supervisor.on_state(0, 0.5, 0.5) == [first._replace(reason=DUPLICATE)]
    assert calls == [] and supervisor.counters['duplicate_states'] == 1


# start-up -----------------------------------------------------------------------------------
def test_start_up_answers_with_the_safe_command_and_is_not_a_fault():
    """Start-up: until a state and a window both arrived, the safe command, not a fault."""
    supervisor, clock = make(safe_mode='vent', pressure_min=-5.0, pressure_max=5.0)
    calls = spy(supervisor)
    assert supervisor.on_state(0, 0.0, 0.0) == [Command(0, 0.0, 0.0, STARTUP)]
    assert supervisor.on_state(T_NS, 0.0, 0.0) == [Command(T_NS, 0.0, 0.0, STARTUP)]
    assert supervisor.counters['waiting_for_reference'] == 2 and calls == []
    clock.advance(1.0)  # the state goes stale; there is no window to judge yet
    assert supervisor.on_watchdog() == [] and supervisor.on_watchdog() == []
    assert not supervisor.fault and supervisor.counters['faults'] == 0
    assert supervisor.on_window(2 * T_NS, window()) == []  # nothing waits: the answer went
    [answer] = supervisor.on_state(2 * T_NS, 0.0, 0.0)
    assert answer.reason == CONTROL and answer.command != 0.0 and len(calls) == 1


def test_a_window_alone_is_not_stale_at_start_up():
    """Start-up: with a window but no state yet, nothing can go stale."""
    supervisor, clock = make()
    supervisor.on_window(0, window())
    clock.advance(1.0)
    assert supervisor.on_watchdog() == [] and supervisor.on_watchdog() == []
    assert not supervisor.fault


def test_lockstep_start_up_waits_for_the_window_instead():
    """Start-up, lockstep: a state waits for its own window; no safe command meanwhile."""
    supervisor, _ = make(lockstep=True)
    assert supervisor.on_state(0, 0.0, 0.0) == []
    assert supervisor.counters['waiting_for_reference'] == 0
    [answer] = supervisor.on_window(0, window())
    assert answer.stamp == 0 and answer.reason == CONTROL


# rejected inputs ----------------------------------------------------------------------------
@pytest.mark.parametrize('x1, x2', [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 0.0)])
def test_a_non_finite_state_is_rejected_counted_and_not_fresh(x1, x2):
    """Rejected inputs: a non-finite state is dropped, counted, and does not count as alive."""
    supervisor, _ = make()
    supervisor.on_window(0, window())
    assert supervisor.on_state(0, x1, x2) == []
    assert supervisor.counters['rejected_inputs'] == 1
    assert supervisor.last_state_time is None and supervisor.last_answer is None


@pytest.mark.parametrize('column', [0, 1, 2])
def test_a_non_finite_window_is_rejected_counted_and_not_fresh(column):
    """Rejected inputs: a window with a non-finite x1D, x2D or x3D point is dropped."""
    supervisor, _ = make()
    bad = [list(values) for values in window()]
    bad[column][7] = math.nan
    assert supervisor.on_window(0, bad) == []
    assert supervisor.counters['rejected_inputs'] == 1
    assert supervisor.references.newest() is None and supervisor.last_reference_time is None
    assert supervisor.on_state(0, 0.0, 0.0)[0].reason == STARTUP  # still no window


# staleness: checks on time, two checks ------------------------------------------------------
def test_one_stale_check_does_not_latch_two_in_a_row_do():
    """Staleness: an input stale on one watchdog check is only noted; on the next, latched."""
    supervisor, clock, [answer] = running(state_timeout=0.05)
    clock.advance(0.06)
    assert supervisor.on_watchdog() == []
    assert not supervisor.fault and supervisor.stale_seen
    assert supervisor.counters['stale_events'] == 0
    latched = supervisor.on_watchdog()
    assert supervisor.fault == 'state stale for 0.060 s'
    assert latched == [Command(0, 0.0, answer.estimate, LATCHED)]
    assert supervisor.counters['stale_events'] == 1 and supervisor.counters['faults'] == 1


def test_after_checks_on_time_the_first_stale_check_latches():
    """
    Staleness, real time: when the check before came on time, the first stale check latches.

    A plant dead after state 0: checks 4 ms apart (within two 5 ms watchdog periods) find
    the state 48 ms old (fresh: state_timeout 50 ms), then 52 ms old, and latch there: a
    dead input latches within its timeout + one watchdog period.
    """
    supervisor, clock, [answer] = running(state_timeout=0.05)
    for _ in range(12):
        clock.advance(0.004)
        assert supervisor.on_watchdog() == []
    clock.advance(0.004)
    assert supervisor.on_watchdog() == [Command(0, 0.0, answer.estimate, LATCHED)]
    assert supervisor.fault == 'state stale for 0.052 s'
    assert supervisor.counters['stale_events'] == 1


def test_after_a_gap_or_in_lockstep_staleness_needs_two_checks():
    """
    Staleness: after a gap between checks, or in lockstep, the first stale check only notes.

    A check 11 ms after the one before is over two 5 ms periods: the inputs may be queued
    behind it. In lockstep every check needs a second one, on time or not.
    """
    supervisor, clock, _ = running(state_timeout=0.05)
    supervisor.on_watchdog()
    clock.advance(0.045)
    supervisor.on_watchdog()
    clock.advance(0.011)
    assert supervisor.on_watchdog() == [] and supervisor.stale_seen
    assert supervisor.on_watchdog()[0].reason == LATCHED
    supervisor, clock = make(lockstep=True, lockstep_timeout=0.05)
    supervisor.on_window(0, window())
    supervisor.on_state(0, 0.0, 0.0)
    for _ in range(13):
        clock.advance(0.004)
        assert supervisor.on_watchdog() == []
    assert not supervisor.fault and supervisor.stale_seen
    assert supervisor.on_watchdog()[0].reason == LATCHED


def test_a_fresh_input_between_two_stale_checks_resets_the_rule():
    """Staleness: a check that finds the inputs fresh again starts the two-check rule anew."""
    supervisor, clock, _ = running(state_timeout=0.05)
    # checks no further apart than the state timeout (a longer gap is a stall of its own)
    supervisor.on_watchdog()
    clock.advance(0.045)
    supervisor.on_watchdog()
    clock.advance(0.015)
    supervisor.on_watchdog()  # stale for 60 ms: noted
    assert supervisor.stale_seen and not supervisor.fault
    supervisor.on_window(T_NS, window())
    supervisor.on_state(T_NS, 0.0, 0.0)  # the inputs that had queued up behind the check
    clock.advance(0.005)
    assert supervisor.on_watchdog() == [] and not supervisor.stale_seen
    clock.advance(0.045)
    supervisor.on_watchdog()
    clock.advance(0.015)
    assert supervisor.on_watchdog() == [] and not supervisor.fault  # first stale check again
    assert supervisor.on_watchdog()[0].reason == LATCHED


def test_a_stale_window_latches_while_states_flow():
    """Staleness: the window has its own timeout, reference_timeout, on the clock."""
    supervisor, clock, _ = running(reference_timeout=0.1, state_timeout=0.05)
    clock.advance(0.11)
    assert supervisor.on_state(5 * T_NS, 0.0, 0.0)[0].reason == CONTROL  # 5 ms by stamp: used
    supervisor.on_watchdog()
    supervisor.on_watchdog()
    assert supervisor.fault == 'reference stale for 0.110 s'


def test_lockstep_staleness_uses_the_lockstep_timeout_for_both():
    """Staleness, lockstep: lockstep_timeout for state and window (sim time may pause)."""
    supervisor, clock = make(lockstep=True, lockstep_timeout=1.0, state_timeout=0.05,
                             reference_timeout=0.1)
    supervisor.on_state(0, 0.0, 0.0)
    supervisor.on_window(0, window())
    clock.advance(0.5)
    assert supervisor.on_watchdog() == [] and supervisor.on_watchdog() == []
    assert not supervisor.fault
    clock.advance(0.6)
    supervisor.on_watchdog()
    supervisor.on_watchdog()
    assert supervisor.fault.startswith('state stale for 1.1')


# the window-age rule ------------------------------------------------------------------------
def test_a_window_older_than_the_state_by_the_timeout_is_not_used():
    """
    Window age, real time: a window older than the state by more than reference_timeout.

    Judged by the stamps, not the clock: the state waits (counted) and is answered when a
    fresh window comes; if none comes, the latched fault answers it with the safe command.
    """
    supervisor, clock = make(reference_timeout=0.05, state_timeout=10.0)
    calls = spy(supervisor)
    supervisor.on_window(0, window())
    assert supervisor.on_state(30 * T_NS, 0.0, 0.0)[0].stamp == 30 * T_NS  # 30 ms: used
    assert supervisor.on_state(51 * T_NS, 0.0, 0.0) == []  # 51 ms: the state waits
    assert supervisor.counters['stale_reference_waits'] == 1 and len(calls) == 1
    [answer] = supervisor.on_window(52 * T_NS, window(0.02))  # fresh: it answers the state
    assert answer.stamp == 51 * T_NS and answer.reason == CONTROL
    assert calls[-1][2][0][0] == 0.02 and not supervisor.fault
    assert supervisor.on_state(103 * T_NS, 0.0, 0.0) == []  # the master is gone: it waits
    assert supervisor.counters['stale_reference_waits'] == 2
    clock.advance(1.0)
    supervisor.on_state(104 * T_NS, 0.0, 0.0)  # the plant lives on; the window is stale
    assert supervisor.on_watchdog() == []  # one stale check: noted
    assert supervisor.on_watchdog() == [
        Command(51 * T_NS, 0.0, answer.estimate, LATCHED),
        Command(104 * T_NS, 0.0, supervisor.controller.estimate, FAULT)]
    assert supervisor.fault.startswith('reference stale')
    assert len(calls) == 2  # nothing was computed from the dead master's window


def test_the_window_age_rule_does_not_hold_back_in_a_fault():
    """Window age: in a fault, a state with only an old window gets the safe command."""
    supervisor, clock, _ = running(reference_timeout=0.05)
    latch_by_staleness(supervisor, clock)
    assert supervisor.on_state(500 * T_NS, 0.0, 0.0) == [
        Command(500 * T_NS, 0.0, supervisor.controller.estimate, FAULT)]
    assert supervisor.counters['stale_reference_waits'] == 0


# the lockstep queue -------------------------------------------------------------------------
def test_lockstep_states_queue_until_their_windows_and_are_answered_in_order():
    """Lockstep queue: states wait for the window of their stamp, answered in stamp order."""
    supervisor, _ = make(lockstep=True)
    calls = spy(supervisor)
    for k in range(3):
        assert supervisor.on_state(k * T_NS, 1e-3 * k, 0.0) == []
    assert supervisor.on_window(T_NS, window(0.011)) == []  # state 0 is first in line
    answers = supervisor.on_window(0, window(0.010))
    assert [(a.stamp, a.reason) for a in answers] == [(0, CONTROL), (T_NS, CONTROL)]
    assert [(x1, refs[0][0]) for x1, _, refs in calls] == [(0.0, 0.010), (1e-3, 0.011)]
    assert [a.stamp for a in supervisor.on_window(2 * T_NS, window())] == [2 * T_NS]
    assert supervisor.counters['unpaired_references'] == 0


def test_lockstep_a_re_sent_answered_state_gets_the_same_answer():
    """Lockstep queue: a re-send of the state just answered gets its answer again."""
    supervisor, _ = make(lockstep=True)
    supervisor.on_window(0, window())
    [answer] = supervisor.on_state(0, 0.0, 0.0)
    calls = spy(supervisor)
    assert supervisor.on_state(0, 0.0, 0.0) == [answer._replace(reason=DUPLICATE)]
    assert calls == [] and supervisor.counters['duplicate_states'] == 1


def test_lockstep_a_re_sent_queued_or_older_state_is_dropped():
    """Lockstep queue: a state already queued, or older than the last answer, is dropped."""
    supervisor, _ = make(lockstep=True)
    supervisor.on_state(0, 0.0, 0.0)
    assert supervisor.on_state(0, 0.0, 0.0) == []  # already queued
    assert len(supervisor.waiting_states) == 1
    supervisor.on_window(0, window())
    supervisor.on_window(T_NS, window())
    supervisor.on_state(T_NS, 0.0, 0.0)
    calls = spy(supervisor)
    assert supervisor.on_state(0, 0.0, 0.0) == []  # older than the answered sample 1
    assert calls == [] and supervisor.counters['duplicate_states'] == 2


def test_lockstep_computes_exactly_what_the_offline_loop_computes():
    """Lockstep: the Controller.compute calls are the offline loop's, so runs equal it."""
    supervisor, _ = make(lockstep=True)
    offline = Controller(supervisor.controller.config)
    expected, got = [], []
    for k in range(60):
        refs = ramp()
        state = (1e-4 * k, 1e-3 * math.sin(k))
        expected.append(offline.compute(*state, refs))
        if k % 7 == 3:  # a state that came before its window, and the plant's re-send
            got += supervisor.on_state(k * T_NS, *state) + supervisor.on_state(k * T_NS, *state)
            got += supervisor.on_window(k * T_NS, refs)
        else:
            got += supervisor.on_window(k * T_NS, refs) + supervisor.on_state(k * T_NS, *state)
    assert [a.command for a in got if a.reason == CONTROL] == expected  # bit for bit
    assert supervisor.controller.d_hat == offline.d_hat


# the fault latch ----------------------------------------------------------------------------
def test_a_latched_fault_answers_every_state_with_the_safe_command():
    """Fault latch: every state gets the safe command; nothing is computed; it stays."""
    supervisor, clock, _ = running(safe_mode='vent')
    latch_by_staleness(supervisor, clock)
    calls = spy(supervisor)
    for k in (1, 2):
        supervisor.on_window(k * T_NS, window())
        [answer] = supervisor.on_state(k * T_NS, 0.0, 0.0)
        assert (answer.stamp, answer.command, answer.reason) == (k * T_NS, 0.0, FAULT)
    assert calls == [] and supervisor.fault.startswith('state stale')
    assert supervisor.on_watchdog() == []  # fresh inputs do not clear it
    assert supervisor.fault and supervisor.counters['faults'] == 1


def test_a_latched_fault_repeats_the_safe_command_while_no_state_arrives():
    """Fault latch: each watchdog tick without a state repeats the last stamp's safe command."""
    supervisor, clock, [answer] = running()
    latched = latch_by_staleness(supervisor, clock)
    assert latched == [Command(0, 0.0, answer.estimate, LATCHED)]
    clock.advance(0.006)
    assert supervisor.on_watchdog() == [Command(0, 0.0, answer.estimate, WATCHDOG)]
    supervisor.on_window(7 * T_NS, window())
    supervisor.on_state(7 * T_NS, 0.0, 0.0)
    assert supervisor.on_watchdog() == []  # a state within the watchdog period: no repeat
    clock.advance(0.006)
    assert supervisor.on_watchdog() == [Command(7 * T_NS, 0.0, answer.estimate, WATCHDOG)]
    assert supervisor.counters['stale_events'] == 1  # latched once, not on every check


def test_a_fault_answers_the_queued_lockstep_states():
    """Fault latch, lockstep: states waiting for a window get the safe command at the latch."""
    supervisor, clock = make(lockstep=True)
    supervisor.on_window(0, window())
    supervisor.on_state(0, 0.0, 0.0)
    supervisor.on_state(T_NS, 0.0, 0.0)  # its window never comes
    clock.advance(1.5)
    answers = supervisor.on_watchdog() + supervisor.on_watchdog()
    assert [(a.stamp, a.reason) for a in answers] == [(0, LATCHED), (T_NS, FAULT)]
    assert not supervisor.waiting_states


@pytest.mark.parametrize('mode, low, high, expected', [
    ('vent', -math.inf, math.inf, 0.0),
    ('vent', 5.0, 100.0, 5.0),      # 0 Pa clipped up to pressure_min
    ('vent', -100.0, -5.0, -5.0),   # and down to pressure_max
    ('hold', -math.inf, math.inf, 'last'),
    ('hold', -math.inf, 4.0, 4.0),  # the last valid command (10 Pa) clipped
])
def test_safe_modes_vent_and_hold_within_the_limits(mode, low, high, expected):
    """Safe command: vent = 0 Pa, hold = the last valid command; clipped to the limits."""
    supervisor, clock, [answer] = running(mode='baseline', delay_steps=0, safe_mode=mode,
                                          pressure_min=low, pressure_max=high)
    assert answer.reason == CONTROL
    if expected == 'last':
        expected = answer.command
        assert expected == pytest.approx(10.0)  # hold is told apart from vent
    latched = latch_by_staleness(supervisor, clock)
    assert supervisor.safe_command() == expected and latched[0].command == expected
    assert supervisor.on_state(T_NS, 0.0, 0.0)[0].command == expected


def test_new_limits_clip_the_safe_command_at_once():
    """Safe command: a parameter change of the limits applies now, not at the next compute."""
    supervisor, _, [answer] = running(mode='baseline', delay_steps=0, safe_mode='hold')
    config = dataclasses.replace(supervisor.config, pressure_max=3.0)
    supervisor.configure(config, dataclasses.replace(supervisor.settings))
    assert answer.command > 3.0 and supervisor.safe_command() == 3.0


@pytest.mark.parametrize('x1, x2, gains', [
    # inputs within MAX_MAGNITUDE (1e6): the gains make the arithmetic overflow
    (1e6, 0.0, {'c1': 1e303}),  # the command, about c1 c2 m x1, overflows
    # the estimate d_hat - c3 m x2 overflows, the command (about -(c1 + c2) m x2) does not
    (0.0, 1e6, {'c1': 1.0, 'c2': 1.0, 'c3': 900.0, 'damping': 0.0, 'mass': 1e300}),
])
def test_a_non_finite_computed_command_or_estimate_latches(x1, x2, gains):
    """Fault latch: a computed command or estimate that is not finite latches the fault."""
    supervisor, _, [first] = running(mode='baseline', safe_mode='hold', **gains)
    answers = supervisor.on_state(T_NS, x1, x2)
    assert supervisor.fault == 'computed command is not finite'
    assert [(a.stamp, a.command, a.reason) for a in answers] == [
        (0, first.command, LATCHED), (T_NS, first.command, FAULT)]
    assert supervisor.last_valid_command == first.command  # not the bad one
    assert supervisor.counters['faults'] == 1


@pytest.mark.parametrize('x1, x2', [(1e308, 0.0), (0.0, -1e7), (math.inf, 0.0)])
def test_a_state_beyond_the_physical_magnitude_is_dropped_and_counted(x1, x2):
    """Inputs: 1e308 is finite, and still no measurement (MAX_MAGNITUDE 1e6): never used."""
    supervisor, _, [first] = running(mode='baseline')
    d_hat = supervisor.controller.d_hat
    assert supervisor.on_state(T_NS, x1, x2) == []
    assert supervisor.counters['rejected_inputs'] == 1
    assert supervisor.controller.d_hat == d_hat and supervisor.last_answer[0] == 0
    bad = window()
    bad[1][3] = 1e308
    assert supervisor.on_window(T_NS, bad) == []
    assert supervisor.counters['rejected_inputs'] == 2
    assert supervisor.references.get(T_NS) is None


def test_a_stall_of_this_process_longer_than_the_state_timeout_latches():
    """Stall: a gap between watchdog checks beyond state_timeout latches (no self-resume)."""
    supervisor, clock, _ = running(state_timeout=0.05)
    assert supervisor.on_watchdog() == []
    clock.advance(0.04)  # shorter than the timeout: nothing
    assert supervisor.on_watchdog() == [] and not supervisor.fault
    clock.advance(0.2)   # SIGSTOP for 200 ms, inputs queued meanwhile
    answers = supervisor.on_watchdog()
    assert supervisor.fault == 'controller stalled for 0.200 s'
    assert [(a.command, a.reason) for a in answers] == [(0.0, LATCHED)]
    # the states queued during the stall are answered with the safe command
    assert [(a.command, a.reason) for a in supervisor.on_state(T_NS, 0.0, 0.0)] == \
        [(0.0, FAULT)]


def test_an_input_before_the_watchdog_after_a_stall_is_answered_safe():
    """Stall: the first input after the gap latches it, before the next check runs."""
    supervisor, clock, _ = running(state_timeout=0.05)
    assert supervisor.on_watchdog() == []
    clock.advance(0.2)  # SIGSTOP for 200 ms; on SIGCONT the executor runs a window first
    answers = supervisor.on_window(T_NS, window())
    assert supervisor.fault == 'controller stalled for 0.200 s'
    assert [(a.command, a.reason) for a in answers] == [(0.0, LATCHED)]
    assert [(a.command, a.reason) for a in supervisor.on_state(T_NS, 0.0, 0.0)] == \
        [(0.0, FAULT)]
    # a state first does the same; a gap within the timeout latches nothing
    other, clock, _ = running(state_timeout=0.05)
    other.on_watchdog()
    clock.advance(0.04)
    assert other.on_state(T_NS, 0.0, 0.0) and not other.fault
    clock.advance(0.2)
    assert [(a.command, a.reason) for a in other.on_state(2 * T_NS, 0.0, 0.0)] == \
        [(0.0, LATCHED), (0.0, FAULT)]


def test_a_stall_latches_only_in_real_time_and_once_inputs_have_started():
    """Stall: lockstep (sim time may pause) and start-up never latch on a gap."""
    lockstep, clock, _ = running(lockstep=True)
    lockstep.on_watchdog()
    clock.advance(0.5)
    lockstep.on_watchdog()
    assert not lockstep.fault
    fresh, clock = make()
    fresh.on_watchdog()
    clock.advance(0.5)
    fresh.on_watchdog()
    assert not fresh.fault


def test_shutdown_commands_the_safe_pressure_at_the_last_stamp():
    """Shutdown: the safe command, stamped like the last answer."""
    supervisor, _, [answer] = running()
    assert supervisor.shutdown_command() == Command(0, 0.0, answer.estimate, SHUTDOWN)


# reset --------------------------------------------------------------------------------------
def test_reset_without_a_fault_does_nothing():
    """Reset: nothing to clear is a success that touches nothing."""
    supervisor, _, _ = running()
    supervisor.on_state(T_NS, 1e-3, 1e-2)
    d_hat = supervisor.controller.d_hat
    assert supervisor.reset() == (True, 'no fault')
    assert supervisor.controller.d_hat == d_hat != 0.0


def test_reset_is_refused_while_the_inputs_are_stale():
    """Reset: refused with stale inputs; the message says the fault and why it is kept."""
    supervisor, clock, _ = running(state_timeout=0.05)
    latch_by_staleness(supervisor, clock)
    clock.advance(1.0)
    success, message = supervisor.reset()
    assert not success
    assert message == ('fault kept (state stale for 1.000 s): inputs not fresh: '
                       'state stale for 2.000 s')
    assert supervisor.fault


def test_reset_with_fresh_inputs_restarts_the_estimator_and_the_history():
    """Reset: accepted with fresh inputs; d_hat = 0 and the command history is cleared."""
    values = {'mode': 'adaptive_predictive', 'predictor_inputs': 'issued'}
    supervisor, clock = make(**values)
    for k in range(40):
        supervisor.on_window(k * T_NS, ramp())
        supervisor.on_state(k * T_NS, 1e-4 * k, 1e-2)
    controller = supervisor.controller
    # what the reset must undo, so the assertions below can fail
    assert controller.d_hat != 0.0 and controller.last_command != 0.0
    latch_by_staleness(supervisor, clock)
    assert supervisor.on_state(40 * T_NS, 0.0, 0.0)[0].reason == FAULT
    supervisor.on_window(41 * T_NS, ramp())
    assert supervisor.reset() == (True, 'fault cleared; estimator restarted')
    assert not supervisor.fault
    assert controller.d_hat == 0.0 and controller.last_command == 0.0
    fresh, _ = make(**values)
    fresh.on_window(41 * T_NS, ramp())
    [expected] = fresh.on_state(41 * T_NS, 2e-3, 1e-2)
    [answer] = supervisor.on_state(41 * T_NS, 2e-3, 1e-2)
    # the issued predictor reads the history: equal only if it was cleared
    assert (answer.command, answer.reason) == (expected.command, CONTROL)


# settings -----------------------------------------------------------------------------------
def test_settings_are_typed_from_the_parameter_table():
    """Settings: built from the node's resolved values; the defaults are the table's."""
    resolved = resolve_values({param_table.CONTROLLER: {'safe_mode': 'hold', 'lockstep': True}},
                              'test')[param_table.CONTROLLER]
    settings = SupervisorSettings.from_config(controller_config(resolved), run_settings(resolved),
                                              2_000_000)
    assert settings == SupervisorSettings(safe_mode='hold', lockstep=True, period_ns=2_000_000)
    defaults = resolve_values({param_table.CONTROLLER: {}}, 'test')[param_table.CONTROLLER]
    assert SupervisorSettings.from_config(controller_config(defaults), run_settings(defaults),
                                          1_000_000) == SupervisorSettings()
    with pytest.raises(ValueError, match='safe_mode'):
        SupervisorSettings(safe_mode='drift')
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.safe_mode = 'vent'


def test_lockstep_and_the_period_cannot_change_at_run_time():
    """Settings: lockstep and period_ns are read-only; the rest apply at once."""
    supervisor, _ = make()
    with pytest.raises(ValueError, match='fixed at start-up'):
        supervisor.configure(supervisor.config, SupervisorSettings(lockstep=True))
    supervisor.configure(supervisor.config, SupervisorSettings(safe_mode='hold'))
    assert supervisor.settings.safe_mode == 'hold'


def test_the_supervisor_never_imports_rclpy():
    """Purity: core never imports rclpy nor the nodes (checked in a fresh interpreter)."""
    code = ('import sys, pneu_teleop.core.supervisor; '
            'bad = [m for m in sys.modules if m.split(".")[0] == "rclpy" '
            'or m.startswith("pneu_teleop.nodes")]; print(bad); sys.exit(bool(bad))')
    path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get('PYTHONPATH')]))
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60, cwd=ROOT, env=dict(os.environ, PYTHONPATH=path))
    assert result.returncode == 0, result.stdout + result.stderr


# enable (DESIGN 9: ~/enable, start_enabled) ------------------------------------------------
def test_disabled_from_start_answers_every_state_with_the_safe_pressure():
    """start_enabled false: the safe pressure (vent, clipped) and no law computed."""
    supervisor, clock = make(start_enabled=False, pressure_min=0.5)
    calls = spy(supervisor)
    supervisor.on_window(0, window())
    answers = supervisor.on_state(0, 0.0, 0.0) + supervisor.on_state(T_NS, 0.0, 0.0)
    assert [(a.command, a.reason) for a in answers] == [(0.5, DISABLED), (0.5, DISABLED)]
    assert calls == [] and supervisor.controller.d_hat == 0.0 and not supervisor.fault


def test_enabling_restarts_the_estimator_and_the_law_takes_over():
    """Enable: the history and d_hat restart; the next state is answered by the law."""
    supervisor, clock, _ = running()
    for k in range(1, 20):
        supervisor.on_window(k * T_NS, window())
        supervisor.on_state(k * T_NS, 0.001, 0.01)
    assert supervisor.set_enabled(False) == (True, 'disabled: the safe pressure for every state')
    supervisor.on_window(20 * T_NS, window())
    assert supervisor.on_state(20 * T_NS, 0.001, 0.01)[0].reason == DISABLED
    assert supervisor.controller.d_hat != 0.0  # disabling alone keeps the state
    assert supervisor.set_enabled(True) == (True, 'enabled; estimator restarted')
    assert supervisor.controller.d_hat == 0.0 and supervisor.controller.last_command == 0.0
    supervisor.on_window(21 * T_NS, window())
    answer = supervisor.on_state(21 * T_NS, 0.0, 0.0)[0]
    fresh = Controller(supervisor.config)
    assert (answer.reason, answer.command) == (CONTROL, fresh.compute(0.0, 0.0, window()))
    assert supervisor.set_enabled(True) == (True, 'already enabled')


def test_enabling_never_clears_a_latched_fault():
    """A latched fault stays latched through enable: only reset_fault clears it."""
    supervisor, clock, _ = running(start_enabled=False)
    latch_by_staleness(supervisor, clock)
    ok, message = supervisor.set_enabled(True)
    assert ok and 'fault still latched' in message and supervisor.fault
    supervisor.on_window(5 * T_NS, window())
    assert supervisor.on_state(5 * T_NS, 0.0, 0.0)[0].reason == FAULT


def test_lockstep_windows_far_ahead_of_their_states_are_all_kept_until_used():
    """A starved lockstep controller may take 1,500 windows before the states: none is lost."""
    supervisor, clock = make(lockstep=True)
    for k in range(1500):
        assert supervisor.on_window(k * T_NS, window()) == []
    answers = [a for k in range(1500) for a in supervisor.on_state(k * T_NS, 0.0, 0.0)]
    assert [a.stamp for a in answers] == [k * T_NS for k in range(1500)]
    assert {a.reason for a in answers} == {CONTROL} and not supervisor.fault
    assert supervisor.references.newest() is None  # each window dropped once used
