"""Core tier: the batch engine is bit-identical to the single run, scenario by scenario."""

import pathlib

import numpy as np
from pneu_teleop.core.batch import group_key, simulate_batch
from pneu_teleop.core.config import load_scenario, with_overrides
from pneu_teleop.core.simulation import simulate
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAPER = sorted((ROOT / 'config' / 'paper').glob('*.yaml'))


def assert_identical(single, batched):
    for name, values in single.trajectories.as_columns().items():
        other = getattr(batched.trajectories, name)
        assert np.array_equal(values, other, equal_nan=True), name
    assert single.metrics == batched.metrics


def variants():
    base = load_scenario(ROOT / 'config' / 'paper' / 'adaptive_predictive_ramp.yaml')
    scenarios = [load_scenario(path) for path in PAPER]
    scenarios.append(load_scenario(ROOT / 'config' / 'needle_insertion.yaml',
                                   ['master_reference.duration=1.5']))
    for overrides in (['controller.predictor_inputs=issued'],
                      ['controller.pressure_min=-0.5', 'controller.pressure_max=1.5'],
                      ['controller.mass=2.0', 'plant_simulator.mass=2.0',
                       'controller.piston_area=0.5', 'plant_simulator.piston_area=0.5'],
                      ['controller.c3=10.0'], ['controller.c1=15.0'],
                      ['master_reference.preview_steps=5'],
                      ['controller.mode=adaptive'],  # unstable: diverges to inf / nan
                      ['plant_simulator.delay_steps=25']):
        scenarios.append(with_overrides(base, overrides))
    return scenarios


def test_batch_equals_single_run_bit_for_bit():
    scenarios = variants()
    batched = simulate_batch(scenarios)
    assert len({group_key(s) for s in scenarios}) < len(scenarios)  # some really are grouped
    for scenario, result in zip(scenarios, batched):
        assert_identical(simulate(scenario), result)


def test_mixed_gains_in_one_group():
    base = load_scenario(ROOT / 'config' / 'paper' / 'robustness_ramp.yaml',
                         ['master_reference.duration=1.0'])
    scenarios = [with_overrides(base, [f'controller.c3={c3}', f'plant_simulator.seed={seed}'])
                 for c3 in (5.0, 10.0, 30.0) for seed in (1, 2)]
    assert len({group_key(s) for s in scenarios}) == 1
    for scenario, result in zip(scenarios, simulate_batch(scenarios)):
        assert_identical(simulate(scenario), result)


@pytest.mark.slow
def test_workers_do_not_change_results():
    base = load_scenario(ROOT / 'config' / 'paper' / 'adaptive_step.yaml',
                         ['master_reference.duration=1.0'])
    scenarios = [with_overrides(base, [f'controller.c3={1.0 + i}']) for i in range(70)]
    one = simulate_batch(scenarios, workers=1, trajectories=False)
    two = simulate_batch(scenarios, workers=2, trajectories=False)
    assert [r.metrics for r in one] == [r.metrics for r in two]
    assert all(r.trajectories is None for r in two)


def test_progress_reaches_the_total():
    base = load_scenario(ROOT / 'config' / 'paper' / 'baseline_step.yaml',
                         ['master_reference.duration=0.25'])
    seen = []
    simulate_batch([base, with_overrides(base, ['controller.c1=20.0'])],
                   progress=lambda done, total: seen.append((done, total)))
    assert seen[-1] == (500, 500)
