"""
Core tier: the four control laws and the I&I estimator against values derived by hand.

Every expected number below was computed on paper from the equations cited, not from the
code under test.
"""

from dataclasses import replace

from pneu_teleop.core.control_laws import control_law, disturbance_estimate, estimator_update
from pneu_teleop.core.controllers import Controller
from pneu_teleop.core.node_configs import ControllerConfig
import pytest

T = 0.001
GAINS = ControllerConfig(c1=25.0, c2=40.0, c3=30.0, damping=10.0, mass=1.0, piston_area=1.0,
                         known_disturbance=0.5, delay_steps=0, sample_period=T,
                         mode_switch_blend=0.0)


def window(*points):
    """Build a reference window from (x1D, x2D, x3D) points."""
    return ([p[0] for p in points], [p[1] for p in points], [p[2] for p in points])


def test_eq9_by_hand():
    # x1 = 2 mm, x2 = 10 mm/s; x1D = 10 mm, x2D = 20 mm/s, x3D = 0.1 m/s^2, d* = 0.5 N.
    # Eq. 5: S = 25 (0.01 - 0.002) + (0.02 - 0.01) = 0.21
    # Eq. 9: u = 0.5 + 10 * 0.01 + 0.1 + 25 (0.02 - 0.01) + 40 * 0.21 = 9.35
    u = control_law(GAINS, 0.002, 0.01, 0.01, 0.02, 0.1, 0.5)
    assert u == pytest.approx(9.35, rel=1e-12)
    controller = Controller(replace(GAINS, mode='baseline'))
    assert controller.compute(0.002, 0.01, window((0.01, 0.02, 0.1))) == \
        pytest.approx(9.35, rel=1e-12)


def test_eq9_equals_the_printed_form_bit_for_bit_with_unit_mass_and_area():
    x1, x2, x1d, x2d, x3d, d_star = 0.0031, -0.0123, 0.0107, 0.0099, 0.37, 1.3
    sliding = GAINS.c1 * (x1d - x1) + (x2d - x2)
    printed = d_star + GAINS.damping * x2 + x3d + GAINS.c1 * (x2d - x2) + GAINS.c2 * sliding
    assert control_law(GAINS, x1, x2, x1d, x2d, x3d, d_star) == printed


def test_general_mass_and_area():
    # DESIGN section 2: u = (d* + b x2 + m (x3D + c1 (x2D - x2) + c2 S)) / A
    # with m = 2, A = 0.5: (0.5 + 0.1 + 2 (0.1 + 0.25 + 8.4)) / 0.5 = 36.2
    gains = replace(GAINS, mass=2.0, piston_area=0.5)
    assert control_law(gains, 0.002, 0.01, 0.01, 0.02, 0.1, 0.5) == pytest.approx(36.2, rel=1e-12)


def test_eq16_one_step_by_hand():
    # d_hat = 0.3, x2 = 0.01: estimate = 0.3 - 30 * 0.01 = 0 (Eq. 16, first line)
    # u = 0 + 0.1 + 0.1 + 0.25 + 8.4 = 8.85
    # d_hat+ = 0.3 + 30 (8.85 - 0.3 + 30 * 0.01 - 10 * 0.01) 0.001 = 0.5625
    controller = Controller(replace(GAINS, mode='adaptive'))
    controller.d_hat = 0.3
    u = controller.compute(0.002, 0.01, window((0.01, 0.02, 0.1)))
    assert u == pytest.approx(8.85, rel=1e-12)
    assert controller.estimate == pytest.approx(0.0, abs=1e-15)
    assert controller.d_hat == pytest.approx(0.5625, rel=1e-12)


def test_estimation_error_contracts_by_one_minus_c3_t_with_general_mass_and_area():
    # Eq. 15 with beta = -c3 m: for constant d and the Euler model (Eq. 2 with m, A),
    # z+ = (1 - c3 T) z where z = d_hat - c3 m x2 - d, whatever the input.
    gains = replace(GAINS, mass=2.5, piston_area=0.4)
    d_true, d_hat, x2, u = 1.7, 0.2, 0.013, 3.1
    z = disturbance_estimate(gains, d_hat, x2) - d_true
    x2_next = x2 + (gains.piston_area * u - d_true - gains.damping * x2) * T / gains.mass
    d_hat_next = estimator_update(gains, u, d_hat, x2)
    z_next = disturbance_estimate(gains, d_hat_next, x2_next) - d_true
    assert z_next == pytest.approx((1.0 - gains.c3 * T) * z, rel=1e-9)


def test_lyapunov_v1_decreases_by_one_minus_c2_t_squared():
    # Eq. 10: with the baseline law and the Euler model (Eq. 2, d = d*), S+ = (1 - c2 T) S,
    # hence V1+ = (1 - c2 T)^2 V1 < V1; the reference follows Eq. 4.
    gains = replace(GAINS, mode='baseline')
    x1, x2 = 0.001, 0.004
    x1d, x2d, x3d = 0.006, 0.01, 0.2
    u = control_law(gains, x1, x2, x1d, x2d, x3d, gains.known_disturbance)
    x1n = x1 + x2 * T
    x2n = x2 + (u - gains.known_disturbance - gains.damping * x2) * T
    x1dn, x2dn = x1d + x2d * T, x2d + x3d * T
    s = gains.c1 * (x1d - x1) + (x2d - x2)
    s_next = gains.c1 * (x1dn - x1n) + (x2dn - x2n)
    assert s_next == pytest.approx((1.0 - gains.c2 * T) * s, rel=1e-9)
    assert s_next ** 2 < s ** 2


def test_eq19_predictor_with_n_equal_one_by_hand():
    # N = 1, x = 0, d* = 0, reference 10 mm at t_k and t_k + T, as printed (control_law):
    # S = 25 * 0.01 = 0.25; y1 = 40 * 0.25 = 10 (Eq. 18)
    # x1+ = 0, x2+ = (10 - 0 - 0) 0.001 = 0.01 (Eq. 17)
    # S+ = 25 (0.01 - 0) + (0 - 0.01) = 0.24
    # u = 10 * 0.01 + 25 (0 - 0.01) + 40 * 0.24 = 9.45 (Eq. 19)
    gains = replace(GAINS, mode='predictive', delay_steps=1, known_disturbance=0.0)
    refs = window((0.01, 0.0, 0.0), (0.01, 0.0, 0.0))
    assert Controller(gains).compute(0.0, 0.0, refs) == pytest.approx(9.45, rel=1e-12)
    # issued: y1 = u_{k-1} = 0 (nothing issued before k = 0), so x2+ = 0, S+ = 0.25, u = 10
    issued = replace(gains, predictor_inputs='issued')
    assert Controller(issued).compute(0.0, 0.0, refs) == pytest.approx(10.0, rel=1e-12)


def test_eq36_with_n_equal_one_by_hand():
    # d_hat = 0.2, x = 0, reference 10 mm:
    # y1 = (0.2 - 0) + 40 * 0.25 = 10.2; bracket = 10.2 - 0.2 + 0 - 0 = 10
    # x2^1 = 0.01, d^1 = 0.2 + 30 * 10 * 0.001 = 0.5, x1^1 = 0
    # estimate^1 = 0.5 - 30 * 0.01 = 0.2, S^1 = 0.24
    # u = 0.2 + 10 * 0.01 + 25 (0 - 0.01) + 40 * 0.24 = 9.65
    # real-time estimator with y_1 = u_{k-1} = 0: d_hat+ = 0.2 + 30 (0 - 0.2) 0.001 = 0.194
    gains = replace(GAINS, mode='adaptive_predictive', delay_steps=1)
    controller = Controller(gains)
    controller.d_hat = 0.2
    u = controller.compute(0.0, 0.0, window((0.01, 0.0, 0.0), (0.01, 0.0, 0.0)))
    assert u == pytest.approx(9.65, rel=1e-12)
    assert controller.d_hat == pytest.approx(0.194, rel=1e-12)


def test_predictive_with_no_delay_is_the_baseline():
    refs = window((0.01, 0.02, 0.1))
    baseline = Controller(replace(GAINS, mode='baseline'))
    predictive = Controller(replace(GAINS, mode='predictive', delay_steps=0))
    for x1, x2 in ((0.0, 0.0), (0.003, 0.01), (0.009, -0.002)):
        assert predictive.compute(x1, x2, refs) == baseline.compute(x1, x2, refs)


def test_window_shorter_than_n_holds_its_last_point():
    gains = replace(GAINS, mode='predictive', delay_steps=3)
    short = window((0.0, 0.0, 0.0), (0.01, 0.0, 0.0))
    held = window((0.0, 0.0, 0.0), (0.01, 0.0, 0.0), (0.01, 0.0, 0.0), (0.01, 0.0, 0.0))
    assert Controller(gains).compute(0.0, 0.0, short) == Controller(gains).compute(0.0, 0.0, held)


def test_issued_predictor_reads_the_commands_in_flight():
    # With issued inputs and N = 2 the prediction uses u_{k-2}, u_{k-1}: feeding the same
    # state twice gives different commands once the history is non-zero.
    gains = replace(GAINS, mode='predictive', delay_steps=2, predictor_inputs='issued',
                    known_disturbance=0.0)
    controller = Controller(gains)
    refs = window((0.01, 0.0, 0.0))
    first = controller.compute(0.0, 0.0, refs)
    assert first == pytest.approx(10.0, rel=1e-12)  # history is zero: u = 40 * 0.25
    second = controller.compute(0.0, 0.0, refs)
    # x1^1 = 0, x2^1 = 0 (y1 = u_{k-2} = 0); x1^2 = 0, x2^2 = 10 * 0.001 = 0.01 (y2 = 10)
    # S^2 = 0.25 - 0.01 = 0.24; u = 0.1 - 0.25 + 9.6 = 9.45
    assert second == pytest.approx(9.45, rel=1e-12)


def test_saturation_bounds_every_command():
    gains = replace(GAINS, mode='adaptive_predictive', delay_steps=5, pressure_min=-1.0,
                    pressure_max=2.0)
    controller = Controller(gains)
    for _ in range(50):
        u = controller.compute(0.0, 0.0, window((0.05, 0.0, 0.0)))
        assert -1.0 <= u <= 2.0
    assert u == 2.0


def test_estimator_input_is_u_k_minus_n_in_predictive_modes():
    # Eq. 26: the adaptation uses y_1, the command acting now, u_{k-N}. With N = 3 the first
    # three updates see 0 (nothing issued before k = 0), so d_hat follows
    # d_hat+ = d_hat + c3 (0 - d_hat + (c3 m - b) x2) T with x2 = 0: it stays 0.
    gains = replace(GAINS, mode='adaptive_predictive', delay_steps=3)
    controller = Controller(gains)
    for _ in range(3):
        controller.compute(0.0, 0.0, window((0.01, 0.0, 0.0)))
        assert controller.d_hat == 0.0
    controller.compute(0.0, 0.0, window((0.01, 0.0, 0.0)))
    assert controller.d_hat != 0.0


def test_mode_switch_is_bumpless_and_keeps_the_estimator():
    gains = replace(GAINS, mode='baseline', mode_switch_blend=0.05, known_disturbance=0.0)
    controller = Controller(gains)
    refs = window((0.01, 0.0, 0.0))
    for _ in range(10):
        before = controller.compute(0.002, 0.001, refs)
    d_hat = controller.d_hat
    controller.configure(replace(gains, mode='adaptive'))
    after = controller.compute(0.002, 0.001, refs)
    assert after == pytest.approx(before, abs=1e-12)  # no jump at the switching sample
    assert controller.config.mode == 'adaptive'
    # carried over, not reset: one update (Eq. 16, y_1 = u_k in adaptive) from the old d_hat
    assert d_hat != 0.0
    assert controller.d_hat == estimator_update(controller.config, after, d_hat, 0.001)
    assert controller.d_hat != estimator_update(controller.config, after, 0.0, 0.001)
    hard = Controller(replace(gains, mode_switch_blend=0.0))
    for _ in range(10):
        hard.compute(0.002, 0.001, refs)
    hard.configure(replace(gains, mode='adaptive', mode_switch_blend=0.0))
    assert hard.compute(0.002, 0.001, refs) != pytest.approx(before, abs=1e-6)


def test_blend_decays_to_the_pure_law():
    gains = replace(GAINS, mode='baseline', mode_switch_blend=0.01)
    controller = Controller(gains)
    refs = window((0.01, 0.0, 0.0))
    controller.compute(0.0, 0.0, refs)
    controller.configure(replace(gains, c2=20.0))
    for _ in range(2000):
        u = controller.compute(0.0, 0.0, refs)
    pure = Controller(replace(gains, c2=20.0))
    pure.d_hat = controller.d_hat
    assert u == pure.compute(0.0, 0.0, refs)


def test_reset_forgets_history():
    gains = replace(GAINS, mode='adaptive_predictive', delay_steps=4)
    controller = Controller(gains)
    refs = window((0.01, 0.0, 0.0))
    first = controller.compute(0.0, 0.0, refs)
    for _ in range(5):
        controller.compute(0.001, 0.002, refs)
    controller.reset()
    assert controller.d_hat == 0.0
    assert controller.compute(0.0, 0.0, refs) == first
