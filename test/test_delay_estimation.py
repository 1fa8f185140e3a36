"""
The delay estimator, the controller's delay adaptation and the plant's changing delay.

Synthetic data first (known lag, known noise: the expected figures are derived in each
test), then every row of the README's "Delay estimation" tables as an offline run. The
graph's lockstep runs of the same scenario are in test_graph.py (bit for bit).
"""

import dataclasses
import pathlib

import numpy as np
from pneu_teleop.core.batch import simulate_batch
from pneu_teleop.core.config import load_scenario
from pneu_teleop.core.controllers import Controller
from pneu_teleop.core.delay_estimation import (
    DelayEstimator, LOW_CONFIDENCE, NO_EXCITATION, TRACKING)
from pneu_teleop.core.delay_metrics import errors_after, lock_samples
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.node_configs import PlantConfig
from pneu_teleop.core.plant import DelaySchedule
from pneu_teleop.core.simulation import simulate
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'config' / 'delay_step.yaml'
PAPER = ROOT / 'config' / 'paper'
OFF = ["controller.delay_adaptation='off'"]
STEP_TIME = 1.5
STEP_SAMPLE = 1500


def feed(estimator, commands, lag, gain=1.0, offset=0.0, noise=None):
    """
    Drive an estimator as the controller does: z_k = g u_{k-1-lag} + c (+ noise).

    :returns: the estimate after every sample
    """
    estimates = []
    for k in range(len(commands)):
        j = k - 1 - lag
        z = offset + gain * (commands[j] if j >= 0 else 0.0)
        if noise is not None:
            z += noise[k]
        estimator.update(z)
        estimator.push_command(commands[k] - (commands[k - 1] if k else 0.0))
        estimates.append(estimator.estimate)
    return np.array(estimates)


def test_exact_lag_is_found_with_full_confidence():
    # white commands, z = 2 u_{k-1-17} + 5: rho(17) = 1, so J = 0 and the confidence is 1
    commands = np.random.default_rng(1).normal(size=600)
    estimator = DelayEstimator(1, 40, 100, 20, 1e-3, 0.5)
    estimates = feed(estimator, commands, 17, gain=2.0, offset=5.0)
    assert estimates[99] == 20.0  # the window is not full yet: the initial value
    assert abs(estimates[-1] - 17.0) <= 0.5
    assert estimator.holding == TRACKING
    assert estimator.confidence == pytest.approx(1.0, abs=1e-9)


def test_noisy_lag_with_derived_confidence():
    # du white with variance s^2 = 2 (differences of unit white u); the noise on dz has
    # variance 2 sigma^2. At the true lag rho^2 = g^2 s^2 / (g^2 s^2 + 2 sigma^2): with
    # g = 1, sigma = 0.3: J(D) = 0.18 / 2.18 = 0.083. At other lags rho^2 is the sample
    # correlation of independent series, about 1/W = 0.005 (W = 200), except the
    # neighbours D +- 1: du_j and du_{j+1} share u_j, correlation -1/2, J = 1 - 0.25 * 0.92.
    # The best far lag has J >= 1 - 5/W, so confidence >= (0.975 - 0.083) / 0.975 = 0.91.
    rng = np.random.default_rng(7)
    commands = rng.normal(size=2000)
    noise = rng.normal(scale=0.3, size=2000)
    estimator = DelayEstimator(5, 45, 200, 10, 1e-3, 0.5)
    estimates = feed(estimator, commands, 30, noise=noise)
    assert np.all(np.abs(estimates[300:] - 30.0) <= 0.5)
    assert estimator.confidence > 0.85


def test_no_excitation_holds_the_last_estimate():
    # excitation, then a constant command: the window's centred variance of du falls to
    # 0 once the varying part has left it (W samples later); the estimate never moves
    rng = np.random.default_rng(3)
    commands = np.concatenate([rng.normal(size=400), np.full(400, 2.5)])
    estimator = DelayEstimator(1, 30, 100, 20, 1e-3, 0.5)
    estimates = feed(estimator, commands, 12)
    assert abs(estimates[399] - 12.0) <= 0.5
    held = estimates[399 + 100 + 31:]
    assert np.all(held == estimates[399])  # never a jump, not even a small one
    assert estimator.holding == NO_EXCITATION
    assert estimator.confidence == 0.0


def test_a_ramp_carries_no_information():
    # u = 0.01 k: the kink at k = 0 (commands before 0 are 0) tells the lag, but once it has
    # left every window (W + delay_max + 1 samples), du is constant and its centred
    # variance is 0 (up to the rounding of the running sums, far below
    # delay_excitation^2 W = 1e-6): the estimate holds
    commands = 0.01 * np.arange(600)
    estimator = DelayEstimator(1, 30, 100, 20, 1e-4, 0.5)
    estimates = feed(estimator, commands, 12)
    assert np.all(estimates[132:] == estimates[131])
    assert estimator.holding == NO_EXCITATION


def test_ambiguous_data_is_low_confidence():
    # a command periodic with period 10: once the start (commands before 0 are 0) has
    # left every window, lags 12 and 22 fit exactly alike (J = 0 both, to rounding): the
    # confidence is ~0 and the estimate holds
    commands = np.tile(np.random.default_rng(5).normal(size=10), 60)
    estimator = DelayEstimator(5, 30, 100, 20, 1e-3, 0.5)
    estimates = feed(estimator, commands, 12)
    assert estimator.holding == LOW_CONFIDENCE and estimator.confidence < 1e-3
    assert np.all(estimates[132:] == estimates[131])


def test_the_estimate_follows_a_change_of_lag_within_a_window():
    # the lag goes 10 -> 25 at sample 1000: once the window holds more samples of the new
    # lag than of the old, the new one has the smaller residual; with white commands the
    # switch comes after about W / 2 samples and always before W
    rng = np.random.default_rng(11)
    commands = rng.normal(size=2000)
    estimator = DelayEstimator(1, 40, 100, 10, 1e-3, 0.5)
    estimates = []
    for k in range(2000):
        lag = 10 if k < 1000 else 25
        j = k - 1 - lag
        estimator.update(commands[j] if j >= 0 else 0.0)
        estimator.push_command(commands[k] - (commands[k - 1] if k else 0.0))
        estimates.append(estimator.estimate)
    estimates = np.array(estimates)
    truth = np.where(np.arange(2000) < 1000, 10.0, 25.0)
    locked = lock_samples(estimates, truth, 1000)
    assert locked is not None and locked <= 100


def test_batch_form_equals_scalar_form_bit_for_bit():
    rng = np.random.default_rng(2)
    commands = rng.normal(size=(900, 3)).cumsum(axis=0) * 0.1
    lags = (8, 19, 33)
    batch = DelayEstimator(2, 40, 80, 20, np.array([1e-3, 1e-3, 5.0]),
                           np.array([0.5, 0.9, 0.5]), scenarios=3)
    settings = ((1e-3, 0.5), (1e-3, 0.9), (5.0, 0.5))
    scalars = [DelayEstimator(2, 40, 80, 20, e, c) for e, c in settings]
    for k in range(900):
        z = np.array([commands[k - 1 - lag, i] if k - 1 - lag >= 0 else 0.0
                      for i, lag in enumerate(lags)])
        du = commands[k] - (commands[k - 1] if k else 0.0)
        batch.update(z)
        batch.push_command(du)
        for i, scalar in enumerate(scalars):
            scalar.update(float(z[i]))
            scalar.push_command(float(du[i]))
            assert batch.estimate[i] == scalar.estimate
            assert batch.confidence[i] == scalar.confidence
            assert (batch.holding[i] or '') == scalar.holding
    assert scalars[2].holding == NO_EXCITATION  # excitation 5 Pa per sample is never met


# --- the plant's delay -------------------------------------------------------------------

def test_delay_schedule_steps_and_drifts():
    # D_i from the first sample with k T >= t_i (times between samples: no rounding question)
    steps = DelaySchedule(PlantConfig(delay_steps=20, delay_schedule=(0.0015, 40.0, 0.0035,
                                                                      10.0)))
    assert [steps.delay(k) for k in (0, 1, 2, 3, 4)] == [20, 20, 40, 40, 10]
    # linear from delay_steps at t = 0 to 35 at t = 3 s, rounded half up: D(1.5 s) = 25
    drift = DelaySchedule(PlantConfig(delay_steps=15, delay_schedule=(3.0, 35.0),
                                      delay_schedule_interpolation='linear'))
    assert drift.delay(0) == 15 and drift.delay(1500) == 25 and drift.delay(3000) == 35
    assert drift.delay(75) == 16  # 15 + 20 * 0.075 / 3 = 15.5, rounded half up
    assert list(drift.sequence(3001)) == [drift.delay(k) for k in range(3001)]
    drift.set_delay(100, 7)
    assert drift.delay(99) == 16 and drift.delay(100) == 7 and drift.max_delay == 35


@pytest.mark.parametrize('override, rule', [
    ('plant_simulator.delay_schedule=[1.5]', 'pairs t, D'),
    ('plant_simulator.delay_schedule=[1.5, 40.5]', 'whole numbers'),
    ('plant_simulator.delay_schedule=[1.5, 40.0, 1.0, 20.0]', 'strictly increasing'),
    ('master_reference.preview_steps=40', 'preview_steps >= controller.delay_max'),
    ('controller.delay_min=60', 'delay_min <= delay_max'),
    ('controller.delay_steps=60', 'delay_min <= delay_steps <= delay_max'),
    ('controller.delay_adaptation=off', "quote it, e.g. 'off'"),
])
def test_rules_are_named_on_one_line(override, rule):
    with pytest.raises(ConfigError) as error:
        load_scenario(SCENARIO, [override])
    assert rule in str(error.value) and '\n' not in str(error.value)


# --- what the delay does to each predictor (README table, reproduced) ---------------------

PREDICTOR_TABLE = [
    # inputs, N, true delay, ramp RMSE mm, step overshoot %, settling s (None: never)
    ('control_law', 20, 20, 0.190, 0.49, 0.216),
    ('control_law', 20, 40, 0.192, 8.23, 0.388),
    ('control_law', 40, 40, 2.496, 0.0, 1.896),
    ('issued', 20, 20, 0.107, 0.49, 0.183),
    ('issued', 20, 40, 4.502, 413.99, None),
    ('issued', 40, 40, 0.205, 0.66, 0.215),
]


@pytest.mark.parametrize('inputs, steps, delay, rmse, overshoot, settling', PREDICTOR_TABLE)
def test_what_the_delay_does_to_each_predictor(inputs, steps, delay, rmse, overshoot,
                                               settling):
    # the figures as the README prints them (3 decimals, 2 for %): a deterministic run
    # reproduces them to the last printed digit
    overrides = [f'controller.predictor_inputs={inputs}', f'controller.delay_steps={steps}',
                 f'plant_simulator.delay_steps={delay}', 'master_reference.preview_steps=40']
    ramp = simulate(load_scenario(PAPER / 'adaptive_predictive_ramp.yaml', overrides)).metrics
    step = simulate(load_scenario(PAPER / 'adaptive_predictive_step.yaml', overrides)).metrics
    assert ramp['rmse_mm'] == pytest.approx(rmse, abs=5e-4)
    assert step['overshoot_pct'] == pytest.approx(overshoot, abs=5e-3)
    if settling is None:
        assert step['settling_time_s'] is None
    else:
        assert step['settling_time_s'] == pytest.approx(settling, abs=5e-4)


# --- the "Show, with figures" rows, offline ----------------------------------------------

def run(overrides, oracle=False):
    """Return the result of the delay scenario with overrides."""
    return simulate(load_scenario(SCENARIO, overrides), oracle=oracle)


@pytest.mark.parametrize('new', [40, 30, 10])
def test_follow_locks_on_a_step_of_the_true_delay(new):
    schedule = [f'plant_simulator.delay_schedule=[{STEP_TIME}, {float(new)}]']
    follow = run(schedule)
    t = follow.trajectories
    # the target: within 1 sample in at most 0.2 s, and N equal to the true delay
    assert lock_samples(t.delay_estimate, t.delay, STEP_SAMPLE) <= 200
    assert lock_samples(t.delay_in_use, t.delay, STEP_SAMPLE, 0.0) <= 200
    assert set(t.delay_in_use) == {20.0, float(new)}  # one change, no chatter
    assert [kind for _, kind, _ in follow.events if kind == 'change'] == ['change']
    oracle = run(schedule + OFF, oracle=True).trajectories
    followed = errors_after(t.time, t.x1_ref, t.x1, STEP_TIME)[0]
    best = errors_after(oracle.time, oracle.x1_ref, oracle.x1, STEP_TIME)[0]
    assert followed <= 1.1 * best  # the target: within 10 % of the oracle's RMSE
    off = run(schedule + OFF).trajectories
    assert set(off.delay_in_use if off.delay_in_use is not None else [20.0]) == {20.0}


def test_the_step_to_40_is_not_far_worse_with_off_here():
    # measured, against the expectation (README): after a step mid-ramp the loop
    # with N = 20 < D = 40 is unstable but grows slowly from the small excitation, so in
    # the 1.5 s after the step its RMSE is below the oracle's (a larger N tracks a ramp
    # with a larger error with these gains); it is 20x worse only from rest (table above)
    schedule = [f'plant_simulator.delay_schedule=[{STEP_TIME}, 40.0]']
    off = run(schedule + OFF).trajectories
    oracle = run(schedule + OFF, oracle=True).trajectories
    assert errors_after(off.time, off.x1_ref, off.x1, STEP_TIME)[0] < \
        errors_after(oracle.time, oracle.x1_ref, oracle.x1, STEP_TIME)[0]
    # but the error grows: its last 0.5 s oscillate more than its first 0.5 s after it
    error = off.x1_ref - off.x1
    assert np.ptp(error[-500:]) > np.ptp(error[STEP_SAMPLE:STEP_SAMPLE + 500])


def test_off_diverges_after_the_step_to_40_and_follow_does_not():
    """
    Over 8.5 s after the step (a ramp that goes on), ``off`` is far worse: it is unstable.

    N = 20 against D = 40 is an unstable loop: the oscillation of its error grows about
    2.7x a second, and its RMSE after the step passes 20x that of ``follow`` (which stays
    at the oracle's 0.20 mm) within the run; ``follow`` and the oracle stay bounded.
    """
    longer = ['master_reference.duration=10.0', 'master_reference.amplitude=1.0',
              f'plant_simulator.delay_schedule=[{STEP_TIME}, 40.0]']
    off = run(longer + OFF).trajectories
    follow = run(longer).trajectories
    oracle = run(longer + OFF, oracle=True).trajectories
    rmse = {name: errors_after(t.time, t.x1_ref, t.x1, STEP_TIME)[0]
            for name, t in (('off', off), ('follow', follow), ('oracle', oracle))}
    assert rmse['off'] > 20 * rmse['follow']
    assert abs(rmse['follow'] - rmse['oracle']) < 0.1 * rmse['oracle']
    error = off.x1_ref - off.x1
    spreads = [np.ptp(error[k:k + 1000]) for k in range(STEP_SAMPLE, 9500, 1000)]
    assert all(later > earlier for earlier, later in zip(spreads, spreads[1:]))


def test_slow_drift_never_moves_n_outside_the_drift():
    drift = ['/**.delay_steps=15', 'plant_simulator.delay_schedule=[3.0, 35.0]',
             'plant_simulator.delay_schedule_interpolation=linear']
    t = run(drift).trajectories
    assert set(t.delay_in_use) <= set(range(15, 36))
    # N changes only towards the true delay: never further from it than before
    changes = np.nonzero(np.diff(t.delay_in_use))[0] + 1
    for k in changes:
        assert abs(t.delay_in_use[k] - t.delay[k]) < abs(t.delay_in_use[k - 1] - t.delay[k])


RANDOM = ['plant_simulator.delay_mode=random', 'plant_simulator.delay_schedule=[]',
          'plant_simulator.delay_min_steps=1', 'plant_simulator.delay_steps=20',
          'controller.delay_min=1', 'controller.delay_max=20']


def test_random_delay_follow_stays_in_range_and_monitor_warns():
    follow = run(RANDOM).trajectories
    assert set(follow.delay_in_use) <= set(range(1, 21))
    monitor = run(RANDOM + ['controller.delay_adaptation=monitor'])
    assert set(monitor.trajectories.delay_in_use) == {20.0}
    assert any(kind == 'mismatch' for _, kind, _ in monitor.events)


def test_constant_command_holds_estimate_and_n():
    hold = ['master_reference.trajectory=hold', 'master_reference.amplitude=0.0',
            'master_reference.start_time=0.0', f'plant_simulator.delay_schedule=[{STEP_TIME},'
            ' 40.0]']
    t = run(hold).trajectories
    late = t.time >= 1.0
    assert np.ptp(t.delay_estimate[late]) == 0.0
    assert np.all(t.delay_confidence[late] == 0.0)
    assert set(t.delay_in_use) == {20.0}


@pytest.mark.parametrize('new, locks', [(30, True), (10, True), (40, False)])
def test_position_source(new, locks):
    # measured (README): the position source locks on 20 -> 30 and 20 -> 10, within
    # 0.25 s; on 20 -> 40 it does not (the closed loop's own correlation wins)
    t = run([f'plant_simulator.delay_schedule=[{STEP_TIME}, {float(new)}]',
             'controller.delay_source=position']).trajectories
    locked = lock_samples(t.delay_estimate, t.delay, STEP_SAMPLE)
    if locks:
        assert locked is not None and locked <= 250
    else:
        assert locked is None


def test_control_law_inputs_follow_is_worse_than_off():
    # measured (README): with control_law inputs a larger N hurts (2.5 mm at 40 / 40),
    # so following the delay is worse than keeping N = 20; the README recommends monitor
    schedule = [f'plant_simulator.delay_schedule=[{STEP_TIME}, 40.0]',
                'controller.predictor_inputs=control_law']
    follow = run(schedule).trajectories
    off = run(schedule + OFF).trajectories
    assert errors_after(follow.time, follow.x1_ref, follow.x1, STEP_TIME)[0] > \
        2.0 * errors_after(off.time, off.x1_ref, off.x1, STEP_TIME)[0]


# --- the controller's adaptation, and offline batch ----------------------------------------

def test_n_change_is_bumpless():
    # at a change of N the command is the old law's, blended out with mode_switch_blend:
    # the step in u at the change is no larger than the steps around it
    t = run([f'plant_simulator.delay_schedule=[{STEP_TIME}, 40.0]']).trajectories
    k = int(np.nonzero(np.diff(t.delay_in_use))[0][0]) + 1
    du = np.abs(np.diff(t.command))
    assert du[k - 1] <= 2.0 * du[k - 20:k - 1].max()


def test_sweep_with_adaptation_equals_simulate_bit_for_bit():
    scenarios = [load_scenario(SCENARIO, [f'plant_simulator.delay_schedule=[{STEP_TIME}, '
                                          f'{d}]']) for d in (40.0, 10.0)]
    scenarios.append(load_scenario(SCENARIO, OFF))
    for result, scenario in zip(simulate_batch(scenarios), scenarios):
        alone = simulate(scenario).trajectories
        for name, values in alone.as_columns().items():
            assert np.array_equal(getattr(result.trajectories, name), values), name


def test_configure_keeps_the_followed_n():
    scenario = load_scenario(SCENARIO)
    controller = Controller(scenario.controller)
    window = ([0.0] * 51,) * 3
    controller.compute(0.0, 0.0, window, 0.0)
    controller._switch(dataclasses.replace(controller.config, delay_steps=40), 0.0, 0.0,
                       window)
    controller.configure(dataclasses.replace(scenario.controller, c1=20.0))
    controller.compute(0.0, 0.0, window, 0.0)
    assert controller.delay_in_use == 40 and controller.config.c1 == 20.0
    controller.configure(dataclasses.replace(scenario.controller, delay_adaptation='off'))
    controller.compute(0.0, 0.0, window, 0.0)
    assert controller.delay_in_use == 20 and controller.adaptation is None
