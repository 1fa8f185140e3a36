"""
Benchmark the batch engines against a plain one-at-a-time Python loop, side by side.

A 1,000-scenario sweep of the paper's 3 s adaptive-predictive ramp (Eq. 36, N = 20, 100
Euler substeps per sample), c1 x c3 on a 40 x 25 grid, through the numpy engine and the
compiled (numba) engine, 1 and 2 processes each. The loop calls ``simulate()`` for each
scenario; it is timed on a sample of the scenarios (every 25th) and its rate is per scenario.
All are measured in this one run, so the ratios are what counts on a shared, noisy machine.

Then the kernel's first-call time, cold (an empty cache) and warm (loaded from the cache),
each in a fresh process; and a robust three-gain tuning-size workload: generations of
candidate (c1, c2, c3) x a robust plant set (true delay 15..25 x tissue stiffness 50..200)
on the paper's adaptive-predictive step, every scenario built and scored as a tuner would,
each generation one ``simulate_batch`` call (a fresh pool) on 2 processes.

Usage: python benchmark/bench_batch.py [--scenarios 1000] [--loop-sample 40]
       [--generations 100] [--no-cold]
"""

import argparse
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pneu_teleop.core import batch_jit  # noqa: E402
from pneu_teleop.core.batch import ENGINE_VARIABLE, simulate_batch  # noqa: E402
from pneu_teleop.core.config import load_scenario, with_overrides  # noqa: E402
from pneu_teleop.core.simulation import simulate  # noqa: E402

CANDIDATES = 20
ROBUST = [(delay, stiffness) for delay in (15, 18, 20, 22, 25) for stiffness in (50.0, 200.0)]
FIRST_CALL = ('import time; t = time.perf_counter(); from pneu_teleop.core import batch_jit; '
              'batch_jit.kernel(); r = batch_jit.compile_report(); '
              'print(round(time.perf_counter() - t, 2), round(r["seconds"], 2), r["from_cache"])')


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


def timed_batch(scenarios, engine, workers):
    """Return the seconds `simulate_batch` takes with that engine and that many processes."""
    os.environ[ENGINE_VARIABLE] = engine
    start = time.perf_counter()
    simulate_batch(scenarios, workers=workers, trajectories=False)
    return time.perf_counter() - start


def first_call():
    """Print the kernel's first-call time in fresh processes: empty cache, then cached."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, 'NUMBA_CACHE_DIR': cache, 'PYTHONPATH': str(ROOT)}
        for label in ('cold (empty cache)', 'warm (from cache)'):
            out = subprocess.run([sys.executable, '-c', FIRST_CALL], env=env, text=True,
                                 capture_output=True, check=True).stdout.split()
            print(f'kernel first call, {label:18s}: {float(out[1]):6.2f} s '
                  f'(import and first call {float(out[0]):.2f} s, from cache: {out[2]})')


def tuning_workload(generations, seed=0):
    """Time `generations` x 20 candidates x 10 robust plants, built, run and scored."""
    os.environ[ENGINE_VARIABLE] = 'numba'
    base = load_scenario(ROOT / 'config' / 'paper' / 'adaptive_predictive_step.yaml')
    rng = np.random.default_rng(seed)
    evaluations = 0
    best = np.inf
    start = time.perf_counter()
    for _ in range(generations):
        gains = []
        while len(gains) < CANDIDATES:  # (c2 + c3) T < 1: the table's hard constraint
            c1, c2, c3 = rng.uniform(5.0, 60.0), rng.uniform(10.0, 400.0), \
                rng.uniform(1.0, 300.0)
            if c2 + c3 < 990.0:
                gains.append((c1, c2, c3))
        scenarios = [with_overrides(base, [
            f'controller.c1={c1!r}', f'controller.c2={c2!r}', f'controller.c3={c3!r}',
            f'plant_simulator.delay_steps={delay}',
            f'plant_simulator.disturbance.stiffness={stiffness!r}'])
            for c1, c2, c3 in gains for delay, stiffness in ROBUST]
        results = simulate_batch(scenarios, workers=2, trajectories=False)
        evaluations += len(results)
        for index in range(CANDIDATES):  # worst case over the robust set
            scores = [r.metrics['rmse_mm'] if r.metrics['stable'] else np.inf
                      for r in results[index * len(ROBUST):(index + 1) * len(ROBUST)]]
            best = min(best, max(scores))
    elapsed = time.perf_counter() - start
    duration = base.reference.duration
    print(f'tuning workload: {generations} generations x {CANDIDATES} candidates x '
          f'{len(ROBUST)} plants = {evaluations} evaluations of {duration:g} s each: '
          f'{elapsed:.1f} s ({evaluations / elapsed:.0f} evaluations/s; best worst-case '
          f'RMSE {best:.3f} mm)')


def main():
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--scenarios', type=int, default=1000)
    parser.add_argument('--loop-sample', type=int, default=40)
    parser.add_argument('--generations', type=int, default=100)
    parser.add_argument('--no-cold', action='store_true', help='skip the first-call timings')
    args = parser.parse_args()
    if not args.no_cold:
        first_call()
    batch_jit.kernel()  # compiled or loaded here, outside the timings below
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
    for engine in ('numpy', 'numba'):
        for workers in (1, 2):
            elapsed = timed_batch(scenarios, engine, workers)
            rate = len(scenarios) / elapsed
            print(f'{engine}    {workers} process{"es" if workers > 1 else "  "}'
                  f'                : {rate:8.1f} scenarios/s ({elapsed:.1f} s)  '
                  f'{rate / loop_rate:5.1f}x the loop')
    if args.generations:
        tuning_workload(args.generations)


if __name__ == '__main__':
    main()
