"""
Tracking metrics, exactly as DESIGN section 7 defines them.

Over the samples from the trajectory's ``start_time`` to the end, with e = x1D - x1:

- ``rmse_mm``, ``max_abs_error_mm``;
- ``steady_state_error_mm`` = |mean e| over the last 0.1 s;
- for a step of amplitude a (times from ``start_time``): ``rise_time_s`` from the first
  x1 >= 0.1 a to the first x1 >= 0.9 a; ``settling_time_s``, the first time after which
  |x1 - a| <= 0.05 a for good (null if never); ``overshoot_pct`` = max(0, (max x1 - a) / a
  100). For other trajectories these three are null;
- ``stable`` is false when, at any sample, x1 is non-finite or |e| > 10 max|x1D| + 0.01 m
  (max over the whole reference); then every other metric is null and ``unstable_at_s``
  gives the first such sample's time.
"""

import math
from typing import Sequence

import numpy as np

METRIC_NAMES = ('stable', 'rmse_mm', 'max_abs_error_mm', 'steady_state_error_mm',
                'rise_time_s', 'settling_time_s', 'overshoot_pct')

STEADY_STATE_WINDOW = 0.1

# values by sample: a sequence or an array
Samples = Sequence[float] | np.ndarray


def compute_metrics(time: Samples, x1_ref: Samples, x1: Samples, start_time: float,
                    trajectory: str, amplitude: float,
                    sample_period: float) -> dict[str, float | bool | None]:
    """
    Score one run.

    :param time: t_k (s)
    :param x1_ref: x1D(t_k) (m)
    :param x1: x1(t_k) (m), the position the controller saw
    :param start_time: t0 of the reference (s)
    :param trajectory: the trajectory kind (step metrics only for ``step``)
    :param amplitude: the step amplitude a (m)
    :param sample_period: T (s)
    :returns: a dict with the names of :data:`METRIC_NAMES` plus ``unstable_at_s``; values are
        floats, a bool for ``stable``, or ``None`` where undefined
    """
    time = np.asarray(time, dtype=float)
    x1_ref = np.asarray(x1_ref, dtype=float)
    x1 = np.asarray(x1, dtype=float)
    metrics = dict.fromkeys(METRIC_NAMES)
    metrics['unstable_at_s'] = None
    with np.errstate(invalid='ignore', over='ignore'):
        error = x1_ref - x1
        bound = 10.0 * (np.max(np.abs(x1_ref)) if x1_ref.size else 0.0) + 0.01
        bad = ~np.isfinite(x1) | ~(np.abs(error) <= bound)
    if bad.any():
        metrics['stable'] = False
        metrics['unstable_at_s'] = float(time[np.argmax(bad)])
        return metrics
    metrics['stable'] = True
    window = time >= start_time
    if not window.any():
        return metrics
    e = error[window]
    metrics['rmse_mm'] = float(np.sqrt(np.mean(e * e)) * 1e3)
    metrics['max_abs_error_mm'] = float(np.max(np.abs(e)) * 1e3)
    tail = max(1, round(STEADY_STATE_WINDOW / sample_period))
    metrics['steady_state_error_mm'] = float(abs(np.mean(e[-tail:])) * 1e3)
    if trajectory == 'step' and amplitude != 0.0:
        metrics.update(step_metrics(time[window] - start_time, x1[window], amplitude))
    return metrics


def step_metrics(time: np.ndarray, x1: np.ndarray, amplitude: float) -> dict[str, float | None]:
    """
    Return rise time, settling time and overshoot of a step response.

    :param time: times from the step's start (s)
    :param x1: positions (m)
    :param amplitude: the step amplitude a (m); negative steps are scored on x1 / a
    :returns: dict with ``rise_time_s``, ``settling_time_s``, ``overshoot_pct``
    """
    ratio = x1 / amplitude
    result = {'rise_time_s': None, 'settling_time_s': None,
              'overshoot_pct': max(0.0, float((np.max(ratio) - 1.0) * 100.0))}
    reached_10 = np.flatnonzero(ratio >= 0.1)
    reached_90 = np.flatnonzero(ratio >= 0.9)
    if reached_10.size and reached_90.size:
        result['rise_time_s'] = float(time[reached_90[0]] - time[reached_10[0]])
    outside = np.flatnonzero(~(np.abs(ratio - 1.0) <= 0.05))
    if outside.size == 0:
        result['settling_time_s'] = float(time[0])
    elif outside[-1] < ratio.size - 1:
        result['settling_time_s'] = float(time[outside[-1] + 1])
    return result


def format_metric(value: float | bool | None, digits: int = 3) -> str:
    """
    Format a metric value for a table.

    :param value: a metric (float, bool or None)
    :param digits: decimals for floats
    :returns: the text; ``-`` for None
    """
    if value is None:
        return '-'
    if isinstance(value, bool):
        return 'yes' if value else 'NO'
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return f'{value:.{digits}f}'
