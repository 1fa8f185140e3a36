"""
Benchmark the graph at 1 kHz beside the floors of this machine, in one run, as ratios.

Real time (a 0.5 Hz, 10 mm sine for ``--seconds``, default 30, per layout): the plant's rate
and ticks skipped against the wall clock, the controller's state-to-command latency (stamp
of the state to the command's publication) p50/p99/p99.9, and the CPU of every process
(the run observer and the recorder apart). Floors: a two-process rclpy ping-pong at 1 kHz
(``benchmark/pingpong.py``), and one process publishing the six topics at 1 kHz
pre-serialized with one raw subscription (``benchmark/six_topics.py``; seen from a separate
subscriber too). Layouts: composed with the run observer (in-process delivery, and through
the middleware: ``intra_process: false``), composed with the observer and the recorder, and
one process per node (plant and controller SCHED_FIFO). Each graph row is also given as a
ratio to the ping-pong floor of the same run.

Lockstep (``--lockstep-seconds``, default 10): simulated seconds per wall-clock second of
the adaptive-predictive ramp, composed and one process per node, with the run observer and
without any external subscriber (``benchmark/lockstep_speed.py``).

Usage: python benchmark/bench_graph.py [--seconds 30] [--priority 50] [--lockstep-seconds 10]
"""

import argparse
import json
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'benchmark'))

from pneu_teleop.core.config import load_scenario  # noqa: E402
from pneu_teleop.graph_run import run_graph  # noqa: E402
from pneu_teleop.processes import cpu_seconds  # noqa: E402

import lockstep_speed  # noqa: E402, I100

STATS = 10 ** 6


def _pair(first, second, seconds, priority):
    """Run two benchmark processes side by side; return their JSON figures and CPU."""
    extra = ['--priority', str(priority)] if priority else []
    processes = [subprocess.Popen([sys.executable, str(ROOT / 'benchmark' / script), role]
                                  + extra, stdout=subprocess.PIPE, text=True)
                 for script, role in (first, second)]
    time.sleep(3.0)  # start-up and discovery
    start = {p.pid: cpu_seconds(p.pid) for p in processes}
    began = time.monotonic()
    time.sleep(seconds)
    elapsed = time.monotonic() - began
    cpu = [100.0 * (cpu_seconds(p.pid) - start[p.pid]) / elapsed for p in processes]
    for process in processes:
        process.send_signal(signal.SIGINT)
    outputs = [p.communicate(timeout=20)[0].strip().splitlines() for p in processes]
    figures = [json.loads(lines[-1]) if lines else {} for lines in outputs]  # pong: none
    return figures, cpu


def ping_pong(seconds, priority):
    """Run the bare ping-pong; return the ping's figures and the CPU of both."""
    (ping, _), cpu = _pair(('pingpong.py', 'ping'), ('pingpong.py', 'pong'), seconds, priority)
    return ping, sum(cpu)


def six_topics(seconds):
    """Run the six-topic floor and its outside view; return both figures and CPUs."""
    (floor, view), (floor_cpu, view_cpu) = _pair(('six_topics.py', 'floor'),
                                                 ('six_topics.py', 'view'), seconds, 0)
    return floor, view, floor_cpu, view_cpu


def graph(seconds, composed, priority, work, intra_process=True, record=False):
    """Run the graph in real time and return the run."""
    scenario = load_scenario(ROOT / 'config' / 'teleop.yaml', [
        'master_reference.trajectory=sine', 'master_reference.amplitude=0.01',
        'master_reference.frequency=0.5', f'master_reference.duration={seconds}'])
    node_parameters = None
    extra = {'stats_window': STATS, 'intra_process': intra_process}
    if priority:
        node_parameters = {node: {'realtime_priority': priority}
                           for node in ('plant_simulator', 'controller')}
    return run_graph(scenario, composed=composed, duration=seconds, log_dir=work,
                     extra_parameters=extra, node_parameters=node_parameters,
                     record=work / 'bag' if record else None)


def _skip_pct(figures):
    samples = figures.get('samples') or 0
    skipped = figures.get('ticks_skipped') or 0
    return 100.0 * skipped / max(1, samples + skipped)


class Table:
    """The real-time rows, printed with their ratios to the ping-pong floor."""

    def __init__(self):
        self.floor = None
        print(f'  {"layout":58s} {"rate Hz":>8s} {"skip %":>7s} {"p50 ms":>7s} '
              f'{"p99 ms":>7s} {"p999 ms":>7s} {"CPU":>6s}  ratios to the ping-pong floor')

    def add(self, label, figures, cpu, apart=''):
        """Print one row: rate, skips and latency from `figures`, CPU in % of a core."""
        row = (figures.get('rate_hz') or 0.0, _skip_pct(figures),
               figures.get('latency_p50_ms'), figures.get('latency_p99_ms'),
               figures.get('latency_p999_ms'), cpu / 100.0)
        if self.floor is None:
            self.floor = row
        rate, skip, p50, p99, p999, cores = row
        ratios = (f'rate {rate / self.floor[0]:.4f}, skip {skip - self.floor[1]:+.2f} pp, '
                  f'p99 {p99 / self.floor[3]:.2f}x' if p99 and self.floor[3] else '')
        print(f'  {label:58s} {rate:8.1f} {skip:7.2f} {_ms(p50)} {_ms(p99)} {_ms(p999)} '
              f'{cores:6.2f}  {ratios}{apart}', flush=True)


def _ms(value):
    return f'{value:7.3f}' if isinstance(value, (int, float)) else f'{"-":>7s}'


def real_time(args, work):
    """Run the floors and the real-time layouts; print one table."""
    table = Table()
    figures, cpu = ping_pong(args.seconds, 0)
    table.add('floor: bare rclpy ping-pong, 2 processes', figures, cpu)
    floor, view, floor_cpu, view_cpu = six_topics(args.seconds)
    table.add('floor: six topics at 1 kHz, one process (own timer)', floor, floor_cpu,
              f'; seen from outside: {_outside(view)} (view CPU {view_cpu / 100:.2f})')
    layouts = (('composed, run observer', True, 0, True, False),
               ('composed, run observer, intra_process false', True, 0, False, False),
               ('composed, run observer and recorder', True, 0, True, True),
               (f'one process per node, plant and controller SCHED_FIFO {args.priority}',
                False, args.priority, True, False))
    for label, composed, priority, intra, record in layouts:
        run = graph(args.seconds, composed, priority, work / label.replace(' ', '_'),
                    intra_process=intra, record=record)
        cpu = run.cpu_percent
        graph_cpu = sum(v for k, v in cpu.items() if k not in ('observer', 'recorder'))
        plant, controller = run.timing.get('plant_simulator', {}), \
            run.timing.get('controller', {})
        figures = dict(plant, **{k: v for k, v in controller.items() if 'latency' in k})
        apart = ', '.join(f'{k} {cpu[k] / 100:.2f}' for k in ('observer', 'recorder')
                          if k in cpu)
        table.add(label, figures, graph_cpu,
                  f'; apart: {apart}; rmse {run.metrics["rmse_mm"]:.3f} mm')


def _outside(view):
    return (f'{view.get("state_rate_hz", 0):.1f} Hz, '
            f'{view.get("state_gaps_over_1_5ms_pct", 0):.2f} % gaps > 1.5 ms, '
            f'state-to-command p99 {view.get("latency_p99_ms", 0):.3f} ms')


def lockstep(args, work):
    """Print the lockstep speeds."""
    print(f'\nlockstep, adaptive-predictive ramp (x real time; '
          f'{args.lockstep_seconds:g} s per figure):')
    for label, composed, intra in (('composed', True, True),
                                   ('composed, intra_process false', True, False),
                                   ('one process per node', False, True)):
        observed = lockstep_speed.with_observer(args.lockstep_seconds, composed, intra,
                                                work / f'lockstep_observed_{composed}_{intra}')
        alone, cores = lockstep_speed.alone(args.lockstep_seconds, composed, intra,
                                            work / f'lockstep_alone_{composed}_{intra}')
        print(f'  {label:34s} with the run observer {observed:6.2f}x   without external '
              f'subscribers {alone or 0.0:6.2f}x on {cores or 0.0:.2f} cores '
              f'({(alone or 0.0) / (cores or 1.0):.2f}x per core)', flush=True)


def main():
    """Run every layout and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seconds', type=float, default=30.0)
    parser.add_argument('--priority', type=int, default=50)
    parser.add_argument('--lockstep-seconds', type=float, default=10.0)
    parser.add_argument('--only', choices=('real_time', 'lockstep'))
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    work = pathlib.Path(tempfile.mkdtemp(prefix='pneu_teleop_bench_'))
    print(f'{args.seconds:g} s per real-time layout on {os.cpu_count()} CPUs; logs in {work}; '
          f'CPU in cores; latency: state stamp to command (the floors: ping to pong, and '
          f'stamp to receipt outside)')
    if args.only != 'lockstep':
        real_time(args, work)
    if args.only != 'real_time':
        lockstep(args, work)


if __name__ == '__main__':
    main()
