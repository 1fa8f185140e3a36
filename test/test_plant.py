"""Core tier: plant integration, delays and disturbance models against hand-derived values."""

from dataclasses import replace
import math

import numpy as np
from pneu_teleop.core.config import load_scenario
from pneu_teleop.core.disturbance import Disturbance, square_sign, square_sign_array
from pneu_teleop.core.node_configs import DisturbanceConfig, PlantConfig
from pneu_teleop.core.plant import DelayLine, DelaySchedule, Plant
from pneu_teleop.core.simulation import simulate
import pytest

FREE = PlantConfig(mass=1.0, damping=0.0, piston_area=1.0, delay_steps=0)


def test_euler_substeps_by_hand():
    # d = 0, b = 0, m = A = 1, u = 1 over one 1 ms sample with h = 10 us (100 substeps):
    # x2 = 100 h = 1e-3 m/s; x1 = sum_{j=0}^{99} (j h) h = 4950 h^2 = 4.95e-7 m.
    plant = Plant(FREE)
    plant.integrate(0, 1.0)
    assert plant.x2 == pytest.approx(1e-3, rel=1e-12)
    assert plant.x1 == pytest.approx(4.95e-7, rel=1e-9)


def test_mass_area_and_damping_enter_as_eq1():
    # One substep from x2 = 0.1 with m = 2, A = 0.5, b = 4, u = 3, d = 1 (h = T = 1 ms):
    # x2+ = 0.1 + (0.5 * 3 - 1 - 4 * 0.1) 0.001 / 2 = 0.10005
    config = PlantConfig(mass=2.0, damping=4.0, piston_area=0.5, delay_steps=0,
                         integration_step=0.001, disturbance=DisturbanceConfig(offset=1.0))
    plant = Plant(config)
    plant.x2 = 0.1
    plant.integrate(0, 3.0)
    assert plant.x2 == pytest.approx(0.10005, rel=1e-12)
    assert plant.x1 == pytest.approx(0.1 * 0.001, rel=1e-12)


def test_disturbance_is_evaluated_at_every_substep():
    # d = 100 x1 + 10 x2 with the plant at rest under u = 0 stays at rest; with x2 = 0.01
    # the damping term alone decelerates: one 10 us substep gives
    # x2+ = 0.01 + (0 - (0 + 10 * 0.01) - 0) 1e-5 = 0.01 - 1e-6
    config = replace(FREE, disturbance=DisturbanceConfig(stiffness=100.0, damping=10.0),
                     integration_step=1e-5, sample_period=1e-5)
    plant = Plant(config)
    plant.x2 = 0.01
    plant.integrate(0, 0.0)
    assert plant.x2 == pytest.approx(0.01 - 1e-6, rel=1e-12)


def test_fixed_delay_line():
    line = DelayLine(3)
    assert line.get(-1) == 0.0  # before k = 0, commands are 0
    for k in range(10):
        line.put(k, float(k))
    assert line.get(9 - 3) == 6.0
    assert line.get(2) is None  # older than the capacity


def test_plant_applies_the_command_n_samples_late():
    scenario = load_scenario('config/paper/predictive_step.yaml')
    run = simulate(scenario).trajectories
    first_command = int(np.argmax(run.command != 0.0))
    first_applied = int(np.argmax(run.applied != 0.0))
    assert first_applied - first_command == 20
    np.testing.assert_array_equal(run.applied[20:], run.command[:-20])
    assert np.all(run.applied[:20] == 0.0)


def test_random_delay_is_uniform_seeded_and_the_same_read_either_way():
    config = PlantConfig(delay_steps=20, delay_mode='random', delay_min_steps=1, seed=7)
    one_by_one = DelaySchedule(config)
    singles = [one_by_one.delay(k) for k in range(20000)]
    bulk = DelaySchedule(config).sequence(20000)
    assert singles == bulk.tolist()
    assert min(singles) == 1 and max(singles) == 20
    counts = np.bincount(singles, minlength=21)[1:]
    assert counts.min() > 0.8 * 1000 and counts.max() < 1.2 * 1000
    other = DelaySchedule(replace(config, seed=8)).sequence(100)
    assert other.tolist() != bulk[:100].tolist()


def test_random_delay_applies_u_k_minus_d_k():
    scenario = load_scenario('config/paper/robustness_ramp.yaml')
    run = simulate(scenario).trajectories
    k = np.arange(run.command.size)
    source = k - run.delay.astype(int)
    expected = np.where(source >= 0, run.command[np.maximum(source, 0)], 0.0)
    np.testing.assert_array_equal(run.applied, expected)
    assert set(np.unique(run.delay)) <= set(range(1, 21))


def test_paper_disturbance_form():
    # d = 1 + 100 x1 + 10 x2 at x1 = 0.01, x2 = 0.02: 1 + 1 + 0.2 = 2.2
    paper = Disturbance(DisturbanceConfig(offset=1.0, stiffness=100.0, damping=10.0))
    assert paper.force(0.01, 0.02, 0.3) == pytest.approx(2.2, rel=1e-12)
    # d' adds 0.1 sign(sin(pi t)): + 0.1 at t = 0.3 s, - 0.1 at t = 1.3 s
    robust = Disturbance(DisturbanceConfig(offset=1.0, stiffness=200.0, damping=10.0,
                                           square_amplitude=0.1, square_frequency=0.5))
    assert robust.force(0.01, 0.02, 0.3) == pytest.approx(3.3, rel=1e-12)
    assert robust.force(0.01, 0.02, 1.3) == pytest.approx(3.1, rel=1e-12)


@pytest.mark.parametrize('t', [0.0, 0.25, 0.5, 0.999, 1.0, 1.5, 2.0, 2.75, 3.0])
def test_square_sign_matches_sign_of_sine(t):
    expected = 0.0 if t in (0.0, 1.0, 2.0, 3.0) else math.copysign(1.0, math.sin(math.pi * t))
    assert square_sign(t, 0.5) == expected
    assert square_sign_array(t, np.array([0.5]))[0] == expected


def layer_model(**changes):
    """Build a one-layer needle model: surface at 10 mm, 100 N/m, ruptures at 0.5 N."""
    base = {'layer_depths': (0.01,), 'layer_stiffness': (100.0,),
            'layer_puncture_force': (0.5,), 'layer_cutting_force': (0.3,),
            'layer_friction': (20.0,), 'layer_viscous_friction': (0.0,),
            'friction_velocity': 1e-3}
    base.update(changes)
    return Disturbance(DisturbanceConfig(**base))


def test_needle_elastic_then_puncture_then_cutting_and_friction():
    model = layer_model()
    assert model.force(0.005, 0.01, 0.0) == 0.0  # above the surface
    # elastic: 100 (0.014 - 0.01) = 0.4 N < 0.5 N, no puncture yet
    assert model.force(0.014, 0.01, 0.0) == pytest.approx(0.4, rel=1e-12)
    model.advance(0.014)
    assert model.punctured == 0
    # just past 15 mm the surface load exceeds 0.5 N and ruptures
    model.advance(0.0151)
    assert model.punctured == 1
    # inside: cutting 0.3 N + friction 20 N/m * 5.1 mm * sat(0.01 / 1e-3) = 0.102 N
    assert model.force(0.0151, 0.01, 0.0) == pytest.approx(0.402, rel=1e-12)
    # retracting: no cutting; friction reverses: -20 * 0.004 = -0.08 N
    model.advance(0.014)
    assert model.force(0.014, -0.01, 0.0) == pytest.approx(-0.08, rel=1e-12)
    # re-inserting along the path: friction only until the deepest point
    assert model.force(0.014, 0.01, 0.0) == pytest.approx(0.08, rel=1e-12)
    # out of the tissue: nothing, but the layer stays punctured
    model.advance(0.005)
    assert model.force(0.005, 0.01, 0.0) == 0.0
    assert model.punctured == 1


def test_needle_stiction_band_and_layer_thickness():
    model = layer_model(layer_depths=(0.01, 0.02), layer_stiffness=(100.0, 100.0),
                        layer_puncture_force=(0.5, 0.5), layer_cutting_force=(0.0, 0.0),
                        layer_friction=(20.0, 40.0), layer_viscous_friction=(0.0, 0.0))
    model.advance(0.016)
    assert model.punctured == 1
    # below the stiction band the Coulomb term scales: 20 * 6 mm * (0.5e-3 / 1e-3) = 0.06 N
    assert model.force(0.016, 0.5e-3, 0.0) == pytest.approx(0.06, rel=1e-12)
    # loading the second surface at 24 mm: friction of the whole first layer (10 mm) plus
    # elastic 100 * 4 mm; no cutting while pushing on a surface
    assert model.force(0.024, 0.01, 0.0) == pytest.approx(20.0 * 0.01 + 0.4, rel=1e-12)
