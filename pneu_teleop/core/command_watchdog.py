"""
The actuator's own command watchdog (DESIGN section 9): the valve driver vents by itself.

If the controller dies, nothing else would ever change the pressure the valve was last told
to hold, and the needle would keep pushing with whatever force it had. The actuator side
therefore watches its input: once no fresh command has arrived for ``command_timeout`` (by
the wall clock), it commands ``safe_pressure`` itself (0 Pa gauge: vent) for every sample
that has no command, reports it and counts it. It follows commands again as soon as fresh
ones arrive; latching a fault stays the controller's job. Before the first command ever
arrives the watchdog is not armed: the commands issued before sample 0 are 0 (DESIGN 5).

Time comes from an injected clock (monotonic seconds), so the rule is tested without waiting.
"""

from typing import Callable


class CommandWatchdog:
    """
    Trip when commands stop; recover when they come back.

    :param timeout: seconds without a fresh command after which it trips (> 0)
    :param safe_pressure: what the actuator commands itself while tripped (Pa gauge)
    :param clock: a callable returning monotonic seconds
    """

    def __init__(self, timeout: float, safe_pressure: float, clock: Callable[[], float]):
        if not timeout > 0.0:
            raise ValueError(f'command_timeout must be > 0, got {timeout!r}')
        self.timeout = timeout
        self.safe_pressure = safe_pressure
        self.clock = clock
        self.last_command_time = None
        self.tripped = False
        self.trips = 0

    def command_arrived(self) -> None:
        """Note a fresh, valid command: the actuator follows commands again."""
        self.last_command_time = self.clock()
        self.tripped = False

    def check(self) -> bool:
        """
        Tell whether the actuator must command the safe pressure now.

        :returns: True while no fresh command has arrived for longer than the timeout
        """
        if self.last_command_time is None or self.tripped:
            return self.tripped
        if self.clock() - self.last_command_time > self.timeout:
            self.tripped = True
            self.trips += 1
        return self.tripped

    def silence(self) -> float | None:
        """
        Return how long no command has arrived (s), or ``None`` before the first.

        :returns: seconds
        """
        if self.last_command_time is None:
            return None
        return self.clock() - self.last_command_time
