"""
The delay-estimation figures of the README ("Delay estimation"), measured with ``simulate``.

Every row uses ``config/delay_step.yaml`` (the paper's ramp and disturbance, Table 1 gains,
``issued`` predictor inputs) with the overrides the row names; ``off`` keeps N = 20, the
oracle's N is the plant's true delay at every sample (``simulate(..., oracle=True)``).
Also the estimator's cost per sample in the controller (the scalar
``Controller.compute`` with and without adaptation, one run each, on this machine under
whatever load it has).

Usage: python benchmark/bench_delay.py [--cost-only]
"""

import argparse
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from pneu_teleop.core.config import load_scenario  # noqa: E402
from pneu_teleop.core.controllers import Controller  # noqa: E402
from pneu_teleop.core.delay_metrics import errors_after, lock_samples  # noqa: E402
from pneu_teleop.core.simulation import simulate  # noqa: E402

SCENARIO = ROOT / 'config' / 'delay_step.yaml'
OFF = ["controller.delay_adaptation='off'"]

STEPS = {
    '20 -> 40': ['plant_simulator.delay_schedule=[1.5, 40.0]'],
    '20 -> 30': ['plant_simulator.delay_schedule=[1.5, 30.0]'],
    '20 -> 10': ['plant_simulator.delay_schedule=[1.5, 10.0]'],
}
DRIFT = ['/**.delay_steps=15', 'plant_simulator.delay_schedule=[3.0, 35.0]',
         'plant_simulator.delay_schedule_interpolation=linear']


def run(overrides, oracle=False):
    """Simulate the delay scenario with overrides; return the trajectories."""
    return simulate(load_scenario(SCENARIO, overrides), oracle=oracle).trajectories


def change_row(overrides, start_time=1.5, source='force'):
    """Figures of one change of the true delay: lock, and errors after it."""
    follow = run(overrides + [f'controller.delay_source={source}'])
    start = round(start_time / 1e-3)
    figures = {
        'estimate_lock': lock_samples(follow.delay_estimate, follow.delay, start),
        'n_lock': lock_samples(follow.delay_in_use, follow.delay, start, 0.0),
        'final_error': float(follow.delay_estimate[-1] - follow.delay[-1]),
        'n_values': sorted({int(n) for n in follow.delay_in_use}),
        'follow': errors_after(follow.time, follow.x1_ref, follow.x1, start_time),
    }
    if source == 'force':
        for name, trajectories in (('off', run(overrides + OFF)),
                                   ('oracle', run(overrides + OFF, oracle=True))):
            figures[name] = errors_after(trajectories.time, trajectories.x1_ref,
                                         trajectories.x1, start_time)
    return figures


def drift_row():
    """Measure the slow drift 15 -> 35 over 3 s: how closely the estimate and N follow it."""
    follow = run(DRIFT)
    start = round(0.5 / 1e-3)
    error = np.abs(follow.delay_estimate[start:] - follow.delay[start:])
    figures = {'within_1': float(np.mean(error <= 1.0)), 'max_error': float(error.max()),
               'n_error_max': float(np.max(np.abs(follow.delay_in_use[start:]
                                                  - follow.delay[start:])))}
    for name, trajectories in (('follow', follow), ('off', run(DRIFT + OFF)),
                               ('oracle', run(DRIFT + OFF, oracle=True))):
        figures[name] = errors_after(trajectories.time, trajectories.x1_ref, trajectories.x1,
                                     0.5)
    return figures


RANDOM = ['plant_simulator.delay_mode=random', 'plant_simulator.delay_schedule=[]',
          'plant_simulator.delay_min_steps=1',
          'plant_simulator.delay_steps=20', 'controller.delay_min=1', 'controller.delay_max=20']


def random_row():
    """Figure 9's random delay 1..20: follow against off with N = 20 and N = 10."""
    figures = {}
    for name, extra in (('off N = 20', OFF), ('off N = 10', OFF + ['controller.delay_steps=10']),
                        ('follow', []), ('monitor', ['controller.delay_adaptation=monitor'])):
        trajectories = run(RANDOM + extra)
        figures[name] = errors_after(trajectories.time, trajectories.x1_ref, trajectories.x1,
                                     0.5)
        if name in ('follow', 'monitor'):
            figures[name + ' N'] = sorted({int(n) for n in trajectories.delay_in_use})
            figures[name + ' estimate'] = (float(np.min(trajectories.delay_estimate)),
                                           float(np.max(trajectories.delay_estimate)))
    return figures


HOLD = ['master_reference.trajectory=hold', 'master_reference.amplitude=0.0',
        'master_reference.start_time=0.0', 'plant_simulator.delay_schedule=[1.5, 40.0]']


def hold_row():
    """Measure a constant command (hold at 0 against the force): the estimate holds."""
    trajectories = run(HOLD)
    late = trajectories.time >= 1.0
    return {'estimate_range': (float(trajectories.delay_estimate[late].min()),
                               float(trajectories.delay_estimate[late].max())),
            'confidence_max': float(trajectories.delay_confidence[late].max()),
            'n_values': sorted({int(n) for n in trajectories.delay_in_use}),
            'command_change_max': float(np.max(np.abs(np.diff(trajectories.command[late]))))}


def cost_per_sample(samples=2000, repeats=5):
    """
    Return per-sample times (us, the best of `repeats`).

    The controller without and with follow, and the estimator and follow logic alone.
    """
    figures = {}
    window = ([0.0] * 51, [0.0] * 51, [0.0] * 51)
    for name, overrides in (('controller, off', OFF), ('controller, follow force', []),
                            ('controller, follow position',
                             ['controller.delay_source=position'])):
        config = load_scenario(SCENARIO, overrides).controller
        best = float('inf')
        for _ in range(repeats):
            controller = Controller(config)
            started = time.perf_counter()
            for k in range(samples):
                controller.compute(1e-3 * np.sin(k * 0.05), 0.0, window, np.sin(k * 0.07))
            best = min(best, (time.perf_counter() - started) / samples * 1e6)
        figures[name] = best
    config = load_scenario(SCENARIO).controller
    best = float('inf')
    for _ in range(repeats):
        adaptation = Controller(config).adaptation
        started = time.perf_counter()
        for k in range(samples):
            adaptation.step(k, adaptation.measurement(0.0, np.sin(k * 0.07), 0.0), 20)
            adaptation.push_command(np.sin(k * 0.05))
        best = min(best, (time.perf_counter() - started) / samples * 1e6)
    figures['estimator and follow logic alone'] = best
    return figures


def longer_row(duration=10.0):
    """Measure the 20 -> 40 step on a ramp that goes on: RMSE after the step, its growth."""
    longer = [f'master_reference.duration={duration}', 'master_reference.amplitude=1.0'] + \
        STEPS['20 -> 40']
    figures = {}
    off = run(longer + OFF)
    for name, trajectories in (('off', off), ('follow', run(longer)),
                               ('oracle', run(longer + OFF, oracle=True))):
        figures[name] = errors_after(trajectories.time, trajectories.x1_ref,
                                     trajectories.x1, 1.5)
    error = (off.x1_ref - off.x1) * 1e3
    figures['off spread per second (mm)'] = [round(float(np.ptp(error[k:k + 1000])), 3)
                                             for k in range(1500, len(error), 1000)]
    return figures


def main():
    """Print every figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--cost-only', action='store_true')
    args = parser.parse_args()
    cost = cost_per_sample()
    print('cost per sample (us):', {k: round(v, 1) for k, v in cost.items()})
    if args.cost_only:
        return
    for name, overrides in STEPS.items():
        print(name, change_row(overrides))
        print(name, 'position source', change_row(overrides, source='position'))
    print('drift 15 -> 35', drift_row())
    print('random 1..20', random_row())
    print('hold', hold_row())
    control_law = ['controller.predictor_inputs=control_law']
    print('20 -> 40 control_law', change_row(STEPS['20 -> 40'] + control_law))
    print('20 -> 40, 10 s run', longer_row())


if __name__ == '__main__':
    main()
