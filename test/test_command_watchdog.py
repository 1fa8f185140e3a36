"""
Core tier: the actuator's command watchdog (DESIGN 9), with a fake clock and no sleeps.

Rule: no fresh command for longer than ``command_timeout`` -> the actuator commands
``safe_pressure`` itself until a fresh command arrives; not armed before the first command.
"""

from pneu_teleop.core.command_watchdog import CommandWatchdog
import pytest


class FakeClock:
    """Monotonic seconds that move only when told."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def make(timeout=0.05, safe=0.0):
    clock = FakeClock()
    return CommandWatchdog(timeout, safe, clock), clock


def test_not_armed_before_the_first_command():
    watchdog, clock = make()
    clock.now += 10.0
    assert not watchdog.check() and watchdog.trips == 0 and watchdog.silence() is None


def test_trips_only_after_more_than_the_timeout():
    watchdog, clock = make(timeout=0.05)
    watchdog.command_arrived()
    clock.now += 0.05  # exactly the timeout: still fresh (the rule is "longer than")
    assert not watchdog.check()
    clock.now += 0.001
    assert watchdog.check() and watchdog.tripped and watchdog.trips == 1
    assert watchdog.silence() == pytest.approx(0.051)


def test_one_trip_per_silence_and_recovery_on_a_fresh_command():
    watchdog, clock = make(timeout=0.05, safe=-2.0)
    watchdog.command_arrived()
    clock.now += 0.2
    for _ in range(5):
        assert watchdog.check()
    assert watchdog.trips == 1 and watchdog.safe_pressure == -2.0
    watchdog.command_arrived()  # commands come back: follow them again
    assert not watchdog.tripped and not watchdog.check()
    clock.now += 0.06
    assert watchdog.check() and watchdog.trips == 2


def test_a_timeout_must_be_positive():
    with pytest.raises(ValueError, match='command_timeout'):
        CommandWatchdog(0.0, 0.0, FakeClock())
