"""
Benchmark the batch engine against a plain one-at-a-time Python loop.

A 1,000-scenario sweep of the paper's 3 s adaptive-predictive ramp (Eq. 36, N = 20, 100
Euler substeps per sample), c1 x c3 on a 40 x 25 grid. The loop calls
``simulate()`` for each scenario; it is timed on a sample of the scenarios (every 25th) and
its rate is per scenario. Both are measured in this one run, so the ratio is what counts on
a shared, noisy machine.

Usage: python benchmark/bench_batch.py [--scenarios 1000] [--loop-sample 40]
"""

import argparse
import os
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pneu_teleop.core.batch import simulate_batch  # noqa: E402
from pneu_teleop.core.config import load_scenario, with_overrides  # noqa: E402
from pneu_teleop.core.simulation import simulate  # noqa: E402


def sweep(count):
    """Build `count` scenarios: a grid over c1 and c3 of the adaptive-predictive ramp."""
    base = load_scenario(ROOT / 'config' / 'paper' / 'adaptive_predictive_ramp.yaml')
    side = 40
    scenarios = []
    for i in range(count):
        c1 = 10.0 + 0.5 * (i % side)
        c3 = 5.0 + 1.0 * (i // side)
        scenarios.append(with_overrides(base, [f'controller.c1={c1}', f'controller.c3={c3}']))
    return scenarios


def main():
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--scenarios', type=int, default=1000)
    parser.add_argument('--loop-sample', type=int, default=40)
    args = parser.parse_args()
    scenarios = sweep(args.scenarios)
    stride = max(1, len(scenarios) // args.loop_sample)
    sample = scenarios[::stride][:args.loop_sample]
    start = time.perf_counter()
    for scenario in sample:
        simulate(scenario)
    loop_rate = len(sample) / (time.perf_counter() - start)
    print(f'scenarios: {len(scenarios)} x {scenarios[0].reference.duration:g} s '
          f'({scenarios[0].reference.samples} samples, {scenarios[0].plant.substeps} '
          f'substeps each), CPUs: {os.cpu_count()}')
    print(f'loop     simulate() one at a time : {loop_rate:8.1f} scenarios/s '
          f'(timed on {len(sample)})')
    for workers in (1, 2):
        start = time.perf_counter()
        simulate_batch(scenarios, workers=workers, trajectories=False)
        elapsed = time.perf_counter() - start
        rate = len(scenarios) / elapsed
        print(f'batch    {workers} process{"es" if workers > 1 else "  "}'
              f'                : {rate:8.1f} scenarios/s ({elapsed:.1f} s)  '
              f'{rate / loop_rate:5.1f}x the loop')


if __name__ == '__main__':
    main()
