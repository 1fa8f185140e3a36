"""
Figures of a run with a changing delay: how fast the estimate locks, and how well it tracks.

Used by the delay benchmark (``benchmark/bench_delay.py``) and its tests; the definitions
are the README's ("Delay estimation").
"""

import numpy as np


def lock_samples(estimate: np.ndarray, truth: np.ndarray, start: int,
                 tolerance: float = 1.0) -> int | None:
    """
    Return the samples from ``start`` until ``|estimate - truth| <= tolerance`` for good.

    :param estimate: the estimate per sample
    :param truth: the true value per sample
    :param start: the first sample counted (the change of the truth)
    :param tolerance: the lock band (samples)
    :returns: the count (0: locked from ``start`` on), ``None`` if not locked at the end
    """
    outside = np.nonzero(~(np.abs(estimate[start:] - truth[start:]) <= tolerance))[0]
    if not len(outside):
        return 0
    last = int(outside[-1]) + 1
    return None if start + last >= len(estimate) else last


def errors_after(time: np.ndarray, x1_ref: np.ndarray, x1: np.ndarray,
                 start_time: float) -> tuple[float, float]:
    """
    Return the RMSE and the largest |x1D - x1| from ``start_time`` on, in mm.

    :param time: t_k (s)
    :param x1_ref: x1D (m)
    :param x1: x1 (m)
    :param start_time: where to start (s), e.g. the change of the true delay
    :returns: (rmse_mm, max_abs_error_mm)
    """
    error = (x1_ref - x1)[time >= start_time - 1e-12]
    return float(np.sqrt(np.mean(error * error)) * 1e3), float(np.max(np.abs(error)) * 1e3)
