"""
Benchmark the real-time graph at 1 kHz, beside the bare rclpy floor, in one run.

For each layout it runs the teleoperation graph in real time (a 0.5 Hz, 10 mm sine for
``--seconds``, default 30) and reports for each node the achieved rate, the period error
p50/p99/max, the ticks skipped against the wall clock, the controller's state-to-command
latency p50/p99/p99.9 (stamp of the state to the command's publication), and the CPU of
every process. Layouts: one process per node (normal scheduling, then plant and controller
under SCHED_FIFO), and all nodes composed in one process. The floor is a two-process rclpy
ping-pong at 1 kHz (``benchmark/pingpong.py``) measured the same way.

Usage: python benchmark/bench_graph.py [--seconds 30] [--priority 50]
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

from pneu_teleop.core.config import load_scenario  # noqa: E402
from pneu_teleop.graph_run import run_graph  # noqa: E402
from pneu_teleop.processes import cpu_seconds  # noqa: E402

STATS = 10 ** 6


def ping_pong(seconds, priority):
    """Run the bare ping-pong and return its figures and CPU."""
    env = dict(os.environ)
    extra = ['--priority', str(priority)] if priority else []
    pong = subprocess.Popen([sys.executable, str(ROOT / 'benchmark' / 'pingpong.py'), 'pong']
                            + extra, env=env, stdout=subprocess.DEVNULL)
    ping = subprocess.Popen([sys.executable, str(ROOT / 'benchmark' / 'pingpong.py'), 'ping']
                            + extra, env=env, stdout=subprocess.PIPE, text=True)
    time.sleep(3.0)  # start-up and discovery
    start = {p.pid: cpu_seconds(p.pid) for p in (ping, pong)}
    began = time.monotonic()
    time.sleep(seconds)
    elapsed = time.monotonic() - began
    cpu = {name: 100.0 * (cpu_seconds(p.pid) - start[p.pid]) / elapsed
           for name, p in (('ping', ping), ('pong', pong))}
    for process in (ping, pong):
        process.send_signal(signal.SIGINT)
    output, _ = ping.communicate(timeout=20)
    pong.wait(timeout=20)
    figures = json.loads(output.strip().splitlines()[-1])
    return figures, cpu


def graph(seconds, composed, priority, work):
    """Run the graph in real time and return the run."""
    scenario = load_scenario(ROOT / 'config' / 'teleop.yaml', [
        'master_reference.trajectory=sine', 'master_reference.amplitude=0.01',
        'master_reference.frequency=0.5', f'master_reference.duration={seconds}'])
    node_parameters = None
    extra = {'stats_window': STATS}
    if priority:
        if composed:
            extra['realtime_priority'] = priority
        else:
            node_parameters = {node: {'realtime_priority': priority}
                               for node in ('plant_simulator', 'controller')}
    return run_graph(scenario, composed=composed, duration=seconds, log_dir=work,
                     extra_parameters=extra, node_parameters=node_parameters)


def row(name, figures, samples_key='samples'):
    """Format one node's figures."""
    def get(key, scale=1.0, digits=3):
        value = figures.get(key)
        return f'{value * scale:.{digits}f}' if isinstance(value, (int, float)) else '-'
    samples = figures.get(samples_key) or 0
    skipped = figures.get('ticks_skipped') or 0
    skipped_pct = f'{100.0 * skipped / max(1, samples + skipped):.3f}'
    return (f'  {name:18s} {get("rate_hz", digits=1):>8s} {get("period_error_p50_ms"):>8s} '
            f'{get("period_error_p99_ms"):>8s} {get("period_error_max_ms"):>8s} '
            f'{skipped_pct:>8s} {get("latency_p50_ms"):>8s} {get("latency_p99_ms"):>8s} '
            f'{get("latency_p999_ms"):>8s}')


HEADER = (f'  {"node":18s} {"rate Hz":>8s} {"err p50":>8s} {"err p99":>8s} {"err max":>8s} '
          f'{"skip %":>8s} {"lat p50":>8s} {"lat p99":>8s} {"lat p999":>8s}   (times in ms)')


def main():
    """Run every layout and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seconds', type=float, default=30.0)
    parser.add_argument('--priority', type=int, default=50)
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    work = pathlib.Path(tempfile.mkdtemp(prefix='pneu_teleop_bench_'))
    print(f'{args.seconds:g} s per layout on {os.cpu_count()} CPUs; logs in {work}')
    for label, priority in (('bare rclpy ping-pong, 2 processes', 0),
                            (f'bare rclpy ping-pong, SCHED_FIFO {args.priority}',
                             args.priority)):
        figures, cpu = ping_pong(args.seconds, priority)
        print(f'\n{label}:  CPU ' + ', '.join(f'{k} {v:.1f} %' for k, v in cpu.items())
              + f', total {sum(cpu.values()):.1f} % of one core')
        print(HEADER)
        print(row('ping', figures))
    layouts = (('one process per node', False, 0),
               (f'one process per node, plant and controller SCHED_FIFO {args.priority}',
                False, args.priority),
               ('composed (one process)', True, 0),
               (f'composed, SCHED_FIFO {args.priority}', True, args.priority))
    for label, composed, priority in layouts:
        run = graph(args.seconds, composed, priority, work / label.split(',')[0].replace(' ', '_'))
        cpu = run.cpu_percent
        graph_cpu = sum(v for k, v in cpu.items() if k != 'observer')
        print(f'\n{label}:  CPU ' + ', '.join(f'{k} {v:.1f} %' for k, v in sorted(cpu.items()))
              + f'; graph total {graph_cpu:.1f} % of one core')
        print(f'  metrics: stable {run.metrics["stable"]}, rmse {run.metrics["rmse_mm"]:.3f} mm')
        print(HEADER)
        for node, figures in sorted(run.timing.items()):
            print(row(node, figures))


if __name__ == '__main__':
    main()
