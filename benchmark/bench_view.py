"""
Benchmark the live view: what a Foxglove client costs the 1 kHz loop, and what live_view costs.

One real-time graph (one process per node, plant and controller under SCHED_FIFO 50 as
deployed, the 0.5 Hz sine) with ``live_view`` in its own process (normal priority), measured
in one run, ``--seconds`` (default 15) per phase, side by side:

1. no client;
2. a client subscribed to every topic at the default rates (100 Hz for the 1 kHz topics),
   reading everything (what the shipped layout asks for);
3. the same client, reading nothing (a stalled browser);
4. a client with every topic at full rate (``view_rate.* = 0``), reading everything.

Per phase: the plant's rate (samples per second, from its ``/diagnostics`` sample counter),
ticks skipped, live_view's CPU (of one core) and resident memory, messages the client got.
The machine may be shared: the figures are measured under its load; compare within one run.

Usage: python benchmark/bench_view.py [--seconds 15]
"""

import argparse
import json
import os
import pathlib
import re
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'test'))

from pneu_teleop.core.config import load_scenario  # noqa: E402
from pneu_teleop.core.parameters import VIEW_ROLES  # noqa: E402
from pneu_teleop.graph_run import MODULES, VIEW_MODULE, write_parameter_file  # noqa: E402
from pneu_teleop.interface.topics import VIEWED_TOPICS  # noqa: E402
from pneu_teleop.processes import cpu_seconds, start_process, stop_processes  # noqa: E402
from _foxglove_client import FoxgloveClient  # noqa: E402, I100
from _waiting import log_says, wait_until  # noqa: E402
from test_live_view import Watch  # noqa: E402

SINE = ['master_reference.trajectory=sine', 'master_reference.amplitude=0.01',
        'master_reference.frequency=0.5', 'master_reference.duration=3600.0']


def _rss_mb(pid):
    text = pathlib.Path(f'/proc/{pid}/status').read_text()
    return int(re.search(r'VmRSS:\s+(\d+)', text).group(1)) / 1024


def _phase(watch, view, seconds, client=None):
    """Measure one phase; return its figures."""
    got = sum(len(m) for m in client.messages.values()) if client else 0
    cpu, start = cpu_seconds(view.pid), time.monotonic()
    wait_until(lambda: time.monotonic() - start >= seconds, seconds + 5, 'the phase')
    end = time.monotonic()
    reports = [(t, r) for t, r in watch.plant(start) if t <= end]
    if len(reports) < 2:  # a machine too loaded to deliver the plant's 1 Hz diagnostics
        return {'plant_reports': len(reports), 'span_s': round(end - start, 1),
                'live_view_cpu_percent': round(100 * (cpu_seconds(view.pid) - cpu) /
                                               (end - start), 1)}
    first, last = reports[0][1], reports[-1][1]
    span = reports[-1][0] - reports[0][0]
    return {'plant_rate_hz': round((last['sample'] - first['sample']) / span, 1),
            'ticks_skipped': last['ticks_skipped'] - first['ticks_skipped'],
            'span_s': round(span, 1),
            'live_view_cpu_percent': round(100 * (cpu_seconds(view.pid) - cpu) / (end - start), 1),
            'live_view_rss_mb': round(_rss_mb(view.pid), 1),
            'client_messages': (sum(len(m) for m in client.messages.values()) - got
                                if client else 0)}


def _connect(url):
    client = FoxgloveClient(url)
    wait_until(lambda: len(client.channels) >= len(VIEWED_TOPICS), 10, 'advertisements')
    client.subscribe(list(VIEWED_TOPICS.values()))
    return client


def main():
    """Run the benchmark and print its figures as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--seconds', type=float, default=15.0)
    args = parser.parse_args()
    work = pathlib.Path(tempfile.mkdtemp(prefix='bench_view_'))
    params = work / 'scenario.yaml'
    write_parameter_file(load_scenario(ROOT / 'config' / 'teleop.yaml', SINE), params,
                         {'wait_for_subscribers': 1},
                         {'plant_simulator': {'realtime_priority': 50},
                          'controller': {'realtime_priority': 50},
                          'live_view': {'port': 0}})
    modules = dict(MODULES, live_view=VIEW_MODULE)
    processes = {name: start_process([sys.executable, '-m', module, '--ros-args',
                                      '--params-file', str(params)],
                                     work / f'{name}.log', dict(os.environ))
                 for name, module in modules.items()}
    watch = Watch()
    results = {}
    try:
        log = work / 'live_view.log'
        wait_until(log_says(log, 'Foxglove WebSocket server on'), 60, 'live_view')
        url = 'ws://' + re.search(r'ws://(127\.0\.0\.1:\d+)', log.read_text()).group(1)
        wait_until(lambda: len(watch.plant(0)) >= 3, 60, 'the plant running')
        view = processes['live_view']
        results['no client'] = _phase(watch, view, args.seconds)
        client = _connect(url)
        results['client, default rates, reading'] = _phase(watch, view, args.seconds, client)
        client.reading.clear()
        results['client, default rates, reading nothing'] = _phase(watch, view, args.seconds,
                                                                   client)
        client.close()
        for role in VIEW_ROLES:
            watch.set_parameter('live_view', f'view_rate.{role}', 0.0)
        client = _connect(url)
        results['client, full rate, reading'] = _phase(watch, view, args.seconds, client)
        client.close()
    finally:
        watch.close()
        stop_processes(processes)
    print(json.dumps({'seconds_per_phase': args.seconds, 'cpus': os.cpu_count(),
                      'load_average': os.getloadavg(), 'phases': results}, indent=2))


if __name__ == '__main__':
    main()
