"""
Loop statistics of a node: period error, work time and latency in fixed-bin histograms.

Adding a sample and summarising cost the same whatever the window, so the statistics of a
1 kHz loop never stall it.
"""

import array
import math

import numpy as np


class Histogram:
    """
    Counts of durations in fixed bins: O(1) to add, percentiles in microseconds to compute.

    Bins are 1 us wide up to 10 ms, then 100 us wide up to 1 s (larger values land in the
    last bin; the maximum is kept exactly). A percentile is the centre of the bin that holds
    it, so it is exact to half a bin (0.5 us below 10 ms). Unlike sorting the samples, the
    cost of a summary does not grow with the run: a loop's statistics never stall the loop.
    """

    FINE = 10_000         # 1 us bins: [0, 10 ms)
    COARSE = 9_900        # 100 us bins: [10 ms, 1 s)

    def __init__(self):
        self.counts = array.array('q', bytes(8 * (self.FINE + self.COARSE)))
        self.count = 0
        self.maximum = 0.0

    def add(self, seconds: float) -> None:
        """
        Count one value.

        :param seconds: the value (s); negative values count as 0
        """
        micros = seconds * 1e6
        if 0.0 < micros < self.FINE:
            self.counts[int(micros)] += 1
        elif micros <= 0.0:
            self.counts[0] += 1
        else:
            self.counts[min(self.FINE + int((micros - self.FINE) * 0.01),
                            self.FINE + self.COARSE - 1)] += 1
        self.count += 1
        if seconds > self.maximum:
            self.maximum = seconds

    def merged(self, other: 'Histogram | None') -> np.ndarray:
        """
        Return the counts of this and another histogram, as a numpy array.

        :param other: a :class:`Histogram` or ``None``
        :returns: the counts
        """
        counts = np.frombuffer(self.counts, dtype=np.int64)
        if other is not None:
            counts = counts + np.frombuffer(other.counts, dtype=np.int64)
        return counts

    @classmethod
    def centre(cls, index: int) -> float:
        """
        Return the centre of a bin (s).

        :param index: the bin
        :returns: seconds
        """
        if index < cls.FINE:
            return (index + 0.5) * 1e-6
        return (cls.FINE + (index - cls.FINE + 0.5) * 100.0) * 1e-6


def _histogram_percentiles(counts, percents, maximum):
    total = int(counts.sum())
    if total == 0:
        return [None] * len(percents)
    cumulative = np.cumsum(counts)
    values = []
    for percent in percents:
        rank = max(1, math.ceil(percent / 100.0 * total))
        index = int(np.searchsorted(cumulative, rank))
        values.append(min(Histogram.centre(index), maximum))
    return values


class LoopStats:
    """
    Period, duration and latency statistics of a node's main loop, over a sliding window.

    The window holds the last ``window`` to ``2 window`` samples (two histograms: the current
    one and the one before). Adding a sample and summarising cost the same whatever the
    window, so a long window (the benchmark covers whole runs) never stalls the loop.

    :param period: the nominal period T (s)
    :param window: how many samples the percentiles cover (at least)
    """

    def __init__(self, period, window=2000):
        self.period = period
        self.window = window
        self.reset()

    def reset(self) -> None:
        """Forget everything."""
        self._current = {name: Histogram() for name in ('error', 'duration', 'latency')}
        self._previous = dict.fromkeys(self._current)
        self._period_sum = 0.0
        self._period_count = 0
        self._previous_period = (0.0, 0)
        self.count = 0
        self.overruns = 0
        self.skipped = 0
        self._last = None

    def add_latency(self, seconds: float) -> None:
        """
        Record a latency measured apart from a loop iteration.

        :param seconds: input-to-output latency (s)
        """
        self._add('latency', seconds)

    def _add(self, name, value):
        histogram = self._current[name]
        if histogram.count >= self.window:
            histogram = self._rotate(name)
        histogram.add(value)

    def tick(self, now: float, duration: float | None = None, latency: float | None = None,
             skipped: int = 0) -> None:
        """
        Record one loop iteration.

        :param now: monotonic time of the iteration (s)
        :param duration: how long the iteration's work took (s)
        :param latency: input-to-output latency (s), when it applies
        :param skipped: samples the loop had to catch up on
        """
        last = self._last
        self._last = now
        self.count += 1
        if skipped:
            self.skipped += skipped
        if last is not None:
            period = now - last
            errors = self._current['error']
            if errors.count >= self.window:
                errors = self._rotate('error')
            errors.add(period - self.period if period > self.period else self.period - period)
            self._period_sum += period
            self._period_count += 1
            if period > 1.5 * self.period:
                self.overruns += 1
        if duration is not None:
            self._add('duration', duration)
        if latency is not None:
            self._add('latency', latency)

    def _rotate(self, name):
        self._previous[name] = self._current[name]
        histogram = self._current[name] = Histogram()
        if name == 'error':
            self._previous_period = (self._period_sum, self._period_count)
            self._period_sum, self._period_count = 0.0, 0
        return histogram

    def _figures(self, name, percents):
        current, previous = self._current[name], self._previous[name]
        if current.count == 0 and previous is None:
            return [None] * len(percents), 0.0, 0
        counts = current.merged(previous)
        maximum = max(current.maximum, previous.maximum if previous else 0.0)
        return _histogram_percentiles(counts, percents, maximum), maximum, int(counts.sum())

    def summary(self) -> dict[str, float]:
        """
        Summarise the window.

        :returns: a dict of figures (rates in Hz, times in ms)
        """
        figures = {'samples': self.count, 'overruns': self.overruns,
                   'ticks_skipped': self.skipped}
        (p50, p99), maximum, count = self._figures('error', (50, 99))
        if count:
            total = self._period_sum + self._previous_period[0]
            periods = self._period_count + self._previous_period[1]
            mean = total / periods
            figures.update(rate_hz=1.0 / mean if mean > 0 else 0.0,
                           period_error_p50_ms=1e3 * p50, period_error_p99_ms=1e3 * p99,
                           period_error_max_ms=1e3 * maximum)
        (p50, p99), _, count = self._figures('duration', (50, 99))
        if count:
            figures.update(work_p50_ms=1e3 * p50, work_p99_ms=1e3 * p99)
        (p50, p99, p999), _, count = self._figures('latency', (50, 99, 99.9))
        if count:
            figures.update(latency_p50_ms=1e3 * p50, latency_p99_ms=1e3 * p99,
                           latency_p999_ms=1e3 * p999)
        return figures
