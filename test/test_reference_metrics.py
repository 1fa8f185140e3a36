"""Core tier: reference trajectories (DESIGN 5.1) and metric definitions (DESIGN 7)."""

from dataclasses import replace
import math

import numpy as np
from pneu_teleop.core.metrics import compute_metrics
from pneu_teleop.core.node_configs import ReferenceConfig
from pneu_teleop.core.reference import Reference
import pytest

T = 0.001
BASE = ReferenceConfig(start_time=0.5, amplitude=0.01, velocity=0.01, duration=3.0,
                       preview_steps=20, sample_period=T)


def test_step_has_no_shaping():
    ref = Reference(replace(BASE, trajectory='step'))
    assert ref.at_sample(499) == (0.0, 0.0, 0.0)
    assert ref.at_sample(500) == (0.01, 0.0, 0.0)
    assert ref.at_sample(2999) == (0.01, 0.0, 0.0)


def test_ramp_with_and_without_feedforward():
    ref = Reference(replace(BASE, trajectory='ramp'))
    x1d, x2d, x3d = ref.at_sample(1500)  # t = 1.5 s: 0.01 (1.5 - 0.5) = 10 mm
    assert x1d == pytest.approx(0.01, rel=1e-12) and x2d == 0.01 and x3d == 0.0
    plain = Reference(replace(BASE, trajectory='ramp', feedforward=False))
    assert plain.at_sample(1500) == (x1d, 0.0, 0.0)
    assert ref.at_sample(499) == (0.0, 0.0, 0.0)


def test_sine_and_its_derivatives():
    ref = Reference(replace(BASE, trajectory='sine', frequency=1.0))
    w = 2 * math.pi
    x1d, x2d, x3d = ref.at_sample(750)  # quarter period after t0
    assert x1d == pytest.approx(0.01, rel=1e-9)
    assert x2d == pytest.approx(0.0, abs=1e-12)
    assert x3d == pytest.approx(-0.01 * w * w, rel=1e-9)


def test_hold_is_zero_throughout():
    ref = Reference(replace(BASE, trajectory='hold'))
    assert {ref.at_sample(k) for k in (0, 500, 2999)} == {(0.0, 0.0, 0.0)}


def test_waypoints_are_piecewise_linear_from_zero():
    ref = Reference(replace(BASE, trajectory='waypoints', waypoint_times=(1.0, 2.0),
                            waypoint_positions=(0.02, 0.01)))
    # t = 1.0 s is half-way to the first waypoint (t0 + 1 s): 10 mm at 20 mm/s
    assert ref.at_sample(1000) == pytest.approx((0.01, 0.02, 0.0), rel=1e-12)
    # t = 2.0 s: half-way between 20 mm and 10 mm: 15 mm at -10 mm/s
    assert ref.at_sample(2000) == pytest.approx((0.015, -0.01, 0.0), rel=1e-12)
    assert ref.at_sample(2900) == (0.01, 0.0, 0.0)


def test_window_has_preview_plus_one_points():
    ref = Reference(replace(BASE, trajectory='step'))
    x1d, _, _ = ref.window(480, 20)
    assert len(x1d) == 21 and x1d[19] == 0.0 and x1d[20] == 0.01


def synthetic_step(rise=0.2, peak=1.0, settle_after=None):
    """Build a step response by hand: a linear rise over `rise` seconds from t0 = 0.5 s."""
    t = np.arange(3000) * T
    a = 0.01
    tau = np.clip((t - 0.5) / rise, 0.0, 1.0)
    x1 = a * peak * tau
    if settle_after is not None:
        x1 = np.where(t >= 0.5 + settle_after, a, x1)
    x1d = np.where(t >= 0.5, a, 0.0)
    return t, x1d, x1


def test_step_metrics_on_a_linear_rise():
    t, x1d, x1 = synthetic_step(rise=0.2)
    m = compute_metrics(t, x1d, x1, 0.5, 'step', 0.01, T)
    # 10 % at 0.02 s, 90 % at 0.18 s after t0: rise 0.16 s; within 5 % from 0.19 s on
    assert m['rise_time_s'] == pytest.approx(0.16, abs=T * 1.01)  # one sample
    assert m['settling_time_s'] == pytest.approx(0.19, abs=T * 1.01)
    assert m['overshoot_pct'] == 0.0
    assert m['steady_state_error_mm'] == pytest.approx(0.0, abs=1e-12)
    assert m['stable'] is True


def test_overshoot_and_settling_never():
    t, x1d, x1 = synthetic_step(rise=0.2, peak=1.08)
    m = compute_metrics(t, x1d, x1, 0.5, 'step', 0.01, T)
    assert m['overshoot_pct'] == pytest.approx(8.0, rel=1e-9)
    assert m['settling_time_s'] is None  # ends 8 % above: never within 5 % for good
    assert m['steady_state_error_mm'] == pytest.approx(0.8, rel=1e-9)


def test_rmse_and_max_error_of_a_constant_offset():
    t = np.arange(3000) * T
    x1d = np.where(t >= 0.5, 0.01 * (t - 0.5), 0.0)
    x1 = x1d - 0.001 * (t >= 0.5)
    m = compute_metrics(t, x1d, x1, 0.5, 'ramp', 0.01, T)
    assert m['rmse_mm'] == pytest.approx(1.0, rel=1e-9)
    assert m['max_abs_error_mm'] == pytest.approx(1.0, rel=1e-9)
    assert m['rise_time_s'] is None and m['overshoot_pct'] is None


def test_instability_voids_every_other_metric():
    t, x1d, x1 = synthetic_step()
    x1 = x1.copy()
    x1[2000:] = 0.2  # |e| = 0.19 m > 10 * 0.01 + 0.01
    m = compute_metrics(t, x1d, x1, 0.5, 'step', 0.01, T)
    assert m['stable'] is False
    assert m['unstable_at_s'] == pytest.approx(2.0)
    assert all(m[name] is None for name in ('rmse_mm', 'rise_time_s', 'overshoot_pct'))
    x1[2000:] = np.nan
    assert compute_metrics(t, x1d, x1, 0.5, 'step', 0.01, T)['stable'] is False
