"""
Samples on the grid t_k = k T: indices of stamps and ticks, a buffer by stamp, finiteness.

Pure Python, shared by the nodes and :mod:`pneu_teleop.core.supervisor`; stamps are integer
nanoseconds.
"""

import bisect
import math
from typing import Any


def finite(*values: float) -> bool:
    """
    Tell whether every value is a finite number.

    :param values: floats
    :returns: True when all are finite
    """
    return all(map(math.isfinite, values))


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
