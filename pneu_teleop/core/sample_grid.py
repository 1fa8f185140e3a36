"""
Samples on the grid t_k = k T: indices of stamps and ticks, a buffer by stamp, input checks.

Pure Python, shared by the nodes and :mod:`pneu_teleop.core.supervisor`; stamps are integer
nanoseconds.
"""

import bisect
import math
from typing import Any, Callable

# no input of this graph is physical beyond this magnitude (SI: 1000 km, 1000 km/s, 1 MN,
# 10 bar of 100 kPa... by six orders): 1e308 is finite, and still not a measurement
MAX_MAGNITUDE = 1e6
# how far a stamp may run ahead of the time that passed since the newest one (s)
STAMP_SLACK_S = 1.0


def finite(*values: float) -> bool:
    """
    Tell whether every value is a finite number.

    :param values: floats
    :returns: True when all are finite
    """
    return all(map(math.isfinite, values))


def physical(*values: float) -> bool:
    """
    Tell whether every value is finite and no larger in magnitude than ``MAX_MAGNITUDE``.

    :param values: floats
    :returns: True when all could be measurements or commands of this graph
    """
    return all(math.isfinite(v) and abs(v) <= MAX_MAGNITUDE for v in values)


class StampGate:
    """
    Admit a real-time input only if its stamp moves forward, and no faster than time.

    A stream of one publisher carries increasing stamps that advance as the clock does. A
    stamp older than the newest admitted one (duplicated and out-of-order messages) is
    refused (``strict``: an equal one too), and so is one further ahead of the newest than the
    time elapsed since it was admitted, plus ``STAMP_SLACK_S`` (a stamp far in the future
    would otherwise lock the stream out). A stall of the publisher leaves a gap in its stamps
    that the clock covers; one far in the past is older than the newest.

    :param clock: monotonic seconds
    :param strict: refuse a stamp equal to the newest (else let it through: a re-sent
        state is answered with the answer it had)
    :param slack_s: the look-ahead allowed beyond the elapsed time (s)
    """

    def __init__(self, clock: Callable[[], float], strict: bool = True,
                 slack_s: float = STAMP_SLACK_S):
        self.clock = clock
        self.strict = strict
        self.slack_ns = round(slack_s * 1e9)
        self.newest = None
        self.admitted_at = None

    def admit(self, stamp_ns: int) -> str:
        """
        Judge a stamp; remember it when admitted.

        :param stamp_ns: the input's stamp (ns)
        :returns: ``''`` when admitted, else the rule it breaks (``out_of_order`` or
            ``ahead_of_time``)
        """
        now = self.clock()
        if self.newest is not None:
            if stamp_ns < self.newest or (self.strict and stamp_ns == self.newest):
                return 'out_of_order'
            elapsed_ns = round((now - self.admitted_at) * 1e9)
            if stamp_ns - self.newest > elapsed_ns + self.slack_ns:
                return 'ahead_of_time'
        self.newest, self.admitted_at = stamp_ns, now
        return ''


def due_sample(elapsed_ns: int, period_ns: int) -> int:
    """
    Return the sample a real-time tick serves.

    A steady timer wakes a few microseconds early or late, and a loaded machine may delay
    it further. A tick up to T/4 early still serves its own sample, and a tick up to 3 T / 4
    late too (it publishes that sample late rather than skip it); only a tick later than
    that finds the next sample due, and the loop catches up (``ticks_skipped``).

    :param elapsed_ns: steady time since sample 0 (ns)
    :param period_ns: T (ns)
    :returns: k
    """
    return (elapsed_ns + period_ns // 4) // period_ns


def window_due(elapsed_ns: int, period_ns: int, published_up_to: int) -> tuple:
    """
    Return the window a real-time master tick publishes, and the windows it skipped.

    A tick serving sample k publishes the window of k + 1 (one sample ahead). Two ticks may
    serve the same sample (one late, the next on time): the second publishes nothing, for a
    window sent twice under one stamp is a duplicate the controller must refuse. A tick
    that finds several samples due publishes only the newest window; the ones between are
    skipped.

    :param elapsed_ns: steady time since sample 0 (ns)
    :param period_ns: T (ns)
    :param published_up_to: the newest window published (-1: none yet)
    :returns: (the window's sample, or ``None`` when it is already out; windows skipped)
    """
    window = due_sample(elapsed_ns, period_ns) + 1
    if window <= published_up_to:
        return None, 0
    return window, max(0, window - published_up_to - 1) if published_up_to >= 0 else 0


def sample_index(nanoseconds: int, period_ns: int) -> int:
    """
    Return the sample index of a stamp on the sample grid.

    :param nanoseconds: the stamp
    :param period_ns: T in nanoseconds
    :returns: k
    """
    return (nanoseconds + period_ns // 2) // period_ns


class StampedBuffer:
    """
    The last few messages by stamp: the one for a given stamp, or the newest.

    :param capacity: how many to keep
    """

    def __init__(self, capacity: int = 64):
        self.capacity = capacity
        self._stamps = []
        self._items = {}

    def put(self, nanoseconds: int, item: Any) -> None:
        """
        Store an item under its stamp.

        :param nanoseconds: the stamp
        :param item: anything
        """
        if nanoseconds not in self._items:
            bisect.insort(self._stamps, nanoseconds)
        self._items[nanoseconds] = item
        while len(self._stamps) > self.capacity:
            del self._items[self._stamps.pop(0)]

    def get(self, nanoseconds: int) -> Any:
        """
        Return the item stored under a stamp, or ``None``.

        :param nanoseconds: the stamp
        :returns: the item
        """
        return self._items.get(nanoseconds)

    def newest(self) -> tuple[int, Any] | None:
        """
        Return (stamp, item) of the newest item, or ``None``.

        :returns: the pair
        """
        if not self._stamps:
            return None
        stamp = self._stamps[-1]
        return stamp, self._items[stamp]

    def discard_through(self, nanoseconds: int) -> None:
        """
        Forget every item stamped at or before a stamp (what is no longer needed).

        :param nanoseconds: the stamp
        """
        index = bisect.bisect_right(self._stamps, nanoseconds)
        for stamp in self._stamps[:index]:
            del self._items[stamp]
        del self._stamps[:index]

    def clear(self) -> None:
        """Forget everything."""
        self._stamps.clear()
        self._items.clear()
