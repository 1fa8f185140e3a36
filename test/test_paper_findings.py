"""
The paper's findings as tests (Franco 2016, section Results; Table 2; Figures 3-9).

Each scenario is a shipped file in config/paper/ with the paper's Table 1 values; the runs
go through the batch engine (bit-identical to the single run, see test_batch.py).
"""

from pneu_teleop.core.batch import simulate_batch
from pneu_teleop.paper import paper_scenario
import pytest

CASES = {
    'baseline_step': ('baseline_step', ()),
    'baseline_disturbed': ('adaptive_step', ('controller.mode=baseline',)),
    'adaptive_c3_10': ('adaptive_step', ('controller.c3=10.0',)),
    'adaptive_c3_30': ('adaptive_step', ()),
    'adaptive_c3_50': ('adaptive_step', ('controller.c3=50.0',)),
    'delayed_baseline_c1_25': ('predictive_step', ('controller.mode=baseline',)),
    'delayed_baseline_c1_15': ('predictive_step',
                               ('controller.mode=baseline', 'controller.c1=15.0')),
    'predictive': ('predictive_step', ()),
    'delayed_adaptive_c1_25': ('adaptive_predictive_step', ('controller.mode=adaptive',)),
    'delayed_adaptive_c1_15': ('adaptive_predictive_step',
                               ('controller.mode=adaptive', 'controller.c1=15.0')),
    'disturbed_predictive': ('adaptive_predictive_step', ('controller.mode=predictive',)),
    'adaptive_predictive': ('adaptive_predictive_step', ()),
    'robust_control_law': ('robustness_ramp', ()),
    'robust_issued': ('robustness_ramp', ('controller.predictor_inputs=issued',)),
    'robust_adaptive': ('robustness_ramp', ('controller.mode=adaptive', 'controller.c1=15.0',
                                            'controller.c3=10.0')),
}


@pytest.fixture(scope='module')
def runs():
    names = list(CASES)
    results = simulate_batch([paper_scenario(*CASES[name]) for name in names], workers=0)
    return dict(zip(names, results))


def test_a_baseline_meets_the_tuning_spec(runs):
    # Results, Table 2: no delay, no disturbance; rise < 0.15 s, settling < 0.2 s, null
    # steady-state error, overshoot < 1 %.
    m = runs['baseline_step'].metrics
    assert m['stable']
    assert m['steady_state_error_mm'] < 1e-3
    assert m['overshoot_pct'] < 1.0
    assert m['rise_time_s'] < 0.15
    assert m['settling_time_s'] < 0.2


def test_b_adaptive_removes_the_steady_state_error_of_the_baseline(runs):
    # Figure 4: with d = 1 + 100 x1 + 10 x2 the baseline fails to reach the set-point,
    # the adaptive controller (Eq. 16) reaches it.
    assert runs['baseline_disturbed'].metrics['steady_state_error_mm'] > 1.0
    for name in ('adaptive_c3_10', 'adaptive_c3_30', 'adaptive_c3_50'):
        assert runs[name].metrics['steady_state_error_mm'] < 1e-3


def test_b_larger_c3_gives_a_higher_estimate_peak(runs):
    # Figure 4(B): "larger values result in a higher peak in the disturbance estimate".
    peaks = [runs[name].trajectories.estimate.max()
             for name in ('adaptive_c3_10', 'adaptive_c3_30', 'adaptive_c3_50')]
    assert peaks[0] < peaks[1] < peaks[2]


def test_c_delay_makes_the_baseline_overshoot_unless_c1_is_retuned(runs):
    # Figure 6: N = 20, no disturbance. c1 = 25 oscillates; c1 = 15 < 1 / (3 N T) and the
    # predictive controller (Eq. 25) do not overshoot.
    assert runs['delayed_baseline_c1_25'].metrics['overshoot_pct'] > 1.0
    assert runs['delayed_baseline_c1_15'].metrics['overshoot_pct'] < 0.1
    assert runs['predictive'].metrics['overshoot_pct'] < 0.1
    assert runs['predictive'].metrics['stable']


def test_d_adaptive_alone_is_unstable_with_delay_and_disturbance(runs):
    # Figures 7-8: "The controller (Eq. 16) becomes unstable with either c1 = 25 or
    # c1 = 15 and c3 = 30."
    assert runs['delayed_adaptive_c1_25'].metrics['stable'] is False
    assert runs['delayed_adaptive_c1_15'].metrics['stable'] is False


def test_d_predictive_keeps_an_error_adaptive_predictive_does_not(runs):
    # Figures 7-8: Eq. 25 "shows a noticeable steady-state error"; Eq. 36 is stable with
    # null steady-state error.
    assert runs['disturbed_predictive'].metrics['steady_state_error_mm'] > 1.0
    m = runs['adaptive_predictive'].metrics
    assert m['stable']
    assert m['steady_state_error_mm'] < 1e-3


def test_e_robustness_issued_inputs_beat_adaptive_control_law_inputs_do_not(runs):
    # Figure 9: d' = 1 + 200 x1 + 10 x2 + 0.1 sign(sin(pi t)) and a random delay of 1..20.
    # The paper has Eq. 36 (RMSE 0.74 mm) better than Eq. 16 with c1 = 15, c3 = 10
    # (0.85 mm). Here that holds with predictor_inputs: issued (the Karafyllis-Krstic
    # predictor, which knows the commands in flight); with the inputs re-evaluated from the
    # control law as printed in Eq. 36, the retuned adaptive controller tracks better.
    issued = runs['robust_issued'].metrics['rmse_mm']
    control_law = runs['robust_control_law'].metrics['rmse_mm']
    adaptive = runs['robust_adaptive'].metrics['rmse_mm']
    assert all(runs[name].metrics['stable']
               for name in ('robust_issued', 'robust_control_law', 'robust_adaptive'))
    assert issued < adaptive
    assert control_law > adaptive
