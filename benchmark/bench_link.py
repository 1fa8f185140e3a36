"""
Benchmark the two-host layout: the relay itself, and tracking against link delay and loss.

1. The relay: a sender on the master's host sends 6 UDP datagrams every millisecond (1 kHz x
   6 topics, 200 to 1400 bytes, as the graph's topics) to a receiver on the slave's host,
   for ``--relay-seconds``, both at normal priority; they stamp with CLOCK_MONOTONIC (one
   clock: the hosts are namespaces of one machine). Reported: the configured delay, the
   one-way delay measured end to end (p50 / p99), the delay the relay says it imposed, and
   the relay's CPU.
2. The graph: ``config/teleop.yaml`` (real time, SCHED_FIFO 50) on one host, and on two hosts
   with the controller on the slave and on the master, for one-way delays 0 / 5 / 10 / 20 ms
   without loss, and losses 1 / 5 % at 10 ms: RMSE, steady-state error, and the safety events (the
   controller's latched fault, the actuator watchdog's trips, commands outside
   [pressure_min, pressure_max] or not finite).

Usage (root): python benchmark/bench_link.py [--seconds 3] [--relay-seconds 10]
    [--json OUT.json] [--plot OUT.png]
"""

import argparse
import json
import math
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pneu_teleop.core.config import load_scenario  # noqa: E402
from pneu_teleop.core.link import parse_link  # noqa: E402
from pneu_teleop.graph_hosts import HostsLayout  # noqa: E402
from pneu_teleop.graph_run import GraphError, run_graph  # noqa: E402
from pneu_teleop.hosts import two_hosts  # noqa: E402

DELAYS_MS = (0, 5, 10, 20)
LOSSES_PCT = (0, 1, 5)
LOSS_AT_MS = 10  # the losses are run at this delay (the delays without loss)
SIZES = (200, 400, 600, 800, 1000, 1400)
# sender and receiver at normal priority: under SCHED_FIFO they wait for the machine's RT
# bandwidth, which the other real-time runs on this shared machine exhaust
REALTIME = []
RECEIVE = """
import socket, struct, sys, time
server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
server.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
server.bind(('192.0.2.2', 9999))
server.settimeout(30.0)  # the sender's start-up, on a loaded machine
print('ready', flush=True)
delays = []
try:
    while True:
        data = server.recv(2000)
        server.settimeout(2.0)
        delays.append(time.monotonic() - struct.unpack('d', data[:8])[0])
except TimeoutError:
    pass
delays.sort()
print(len(delays), delays[len(delays) // 2] * 1e3, delays[int(0.99 * len(delays))] * 1e3)
"""
SEND = """
import socket, struct, sys, time
sizes = [int(s) for s in sys.argv[2].split(',')]
client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
end = time.monotonic() + float(sys.argv[1])
tick = time.monotonic()
sent = 0
while tick < end:
    for size in sizes:
        client.sendto(struct.pack('d', time.monotonic()) + bytes(size - 8), ('192.0.2.2', 9999))
        sent += 1
    tick += 0.001
    time.sleep(max(0.0, tick - time.monotonic()))
print(sent)
"""


def measure_relay(link, seconds):
    """Send 1 kHz x 6 datagrams through a link; return what was measured."""
    with two_hosts(link, tag='bench') as hosts:
        hosts.start()
        receiver = hosts.run_in('slave', REALTIME + [sys.executable, '-c', RECEIVE],
                                stdout=subprocess.PIPE, text=True)
        assert receiver.stdout.readline().strip() == 'ready'
        sender = subprocess.run(hosts.command_in('master', REALTIME + [
            sys.executable, '-c', SEND, str(seconds), ','.join(map(str, SIZES))]),
            capture_output=True, text=True, check=True, env=hosts.environment('master'))
        received, p50, p99 = receiver.communicate(timeout=30)[0].split()
    relay = hosts.final['master_to_slave']
    return {'link': link, 'sent': int(sender.stdout), 'received': int(received),
            'one_way_p50_ms': float(p50), 'one_way_p99_ms': float(p99),
            'relay_p50_ms': relay['delay_p50_ms'], 'relay_p99_ms': relay['delay_p99_ms'],
            'relay_cpu_percent': hosts.final['relay_cpu_percent']}


def safety_events(run, scenario):
    """Return the run's safety events: fault, watchdog trips, commands out of limits."""
    controller = run.timing.get('controller', {})
    plant = run.timing.get('plant_simulator', {})
    low, high = scenario.controller.pressure_min, scenario.controller.pressure_max
    commands = [u for u in run.command if not math.isnan(u)]
    outside = sum(1 for u in commands if not (math.isfinite(u) and low <= u <= high))
    return {'fault': controller.get('fault', '?'),
            'watchdog_trips': plant.get('watchdog_trips', '?'),
            'commands_outside_limits': outside}


def graph_run(seconds, layout):
    """Run the teleoperation graph once; return its figures (or the error)."""
    scenario = load_scenario(ROOT / 'config' / 'teleop.yaml', ['/**.realtime_priority=50'])
    with tempfile.TemporaryDirectory(prefix='bench_link_') as work:
        try:
            run = run_graph(scenario, duration=seconds, log_dir=work, hosts=layout)
        except GraphError as error:
            return {'error': str(error)}
    figures = {'rmse_mm': run.metrics['rmse_mm'],
               'steady_state_error_mm': run.metrics['steady_state_error_mm'],
               'missing': run.missing}
    figures.update(safety_events(run, scenario))
    if run.link and run.link['relay']:
        figures['relay_m2s_p50_ms'] = run.link['relay']['master_to_slave']['delay_p50_ms']
        figures['relay_cpu_percent'] = run.link['relay']['relay_cpu_percent']
    return figures


def graph_grid(seconds):
    """Run the grid: one host, then both layouts for every delay and loss."""
    rows = [dict(layout='one host', delay_ms=0, loss_pct=0, **graph_run(seconds, None))]
    print(rows[-1], file=sys.stderr, flush=True)
    cases = [(delay, 0) for delay in DELAYS_MS] + [(LOSS_AT_MS, loss) for loss in LOSSES_PCT
                                                   if loss]
    for controller_on in ('slave', 'master'):
        for delay, loss in cases:
            link = parse_link(f'delay={delay}ms,loss={loss}%')
            figures = graph_run(seconds, HostsLayout(link=link, controller_on=controller_on))
            rows.append(dict(layout=f'controller on {controller_on}', delay_ms=delay,
                             loss_pct=loss, **figures))
            print(rows[-1], file=sys.stderr, flush=True)
    return rows


def markdown(relay_rows, rows):
    """Return the two tables in Markdown."""
    lines = ['| link | sent | received | one way p50 / p99 (ms) | relay imposed p50 / p99 (ms)'
             ' | relay CPU (% of a core) |', '|---|---|---|---|---|---|']
    for r in relay_rows:
        lines.append(f'| `{r["link"]}` | {r["sent"]} | {r["received"]} | '
                     f'{r["one_way_p50_ms"]:.2f} / {r["one_way_p99_ms"]:.2f} | '
                     f'{r["relay_p50_ms"]:.2f} / {r["relay_p99_ms"]:.2f} | '
                     f'{r["relay_cpu_percent"]:.0f} |')
    lines += ['', '| layout | delay (ms, one way) | loss (%) | RMSE (mm) | steady-state '
              'error (mm) | fault latched | watchdog trips | commands outside limits |',
              '|---|---|---|---|---|---|---|---|']
    for r in rows:
        if 'error' in r:
            lines.append(f'| {r["layout"]} | {r["delay_ms"]} | {r["loss_pct"]} | '
                         f'run failed: {r["error"][:60]} | | | | |')
            continue
        lines.append(f'| {r["layout"]} | {r["delay_ms"]} | {r["loss_pct"]} | '
                     f'{r["rmse_mm"]:.3f} | {r["steady_state_error_mm"]:.3f} | {r["fault"]} | '
                     f'{r["watchdog_trips"]} | {r["commands_outside_limits"]} |')
    return '\n'.join(lines)


def plot(rows, path):
    """Plot RMSE against delay, a line per layout and loss."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    figure, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for axis, controller_on in zip(axes, ('slave', 'master')):
        for loss in LOSSES_PCT:
            points = [(r['delay_ms'], r['rmse_mm']) for r in rows
                      if r['layout'] == f'controller on {controller_on}'
                      and r['loss_pct'] == loss and 'rmse_mm' in r]
            if points:
                axis.plot(*zip(*points), marker='o', label=f'loss {loss} %')
        single = [r['rmse_mm'] for r in rows if r['layout'] == 'one host' and 'rmse_mm' in r]
        if single:
            axis.axhline(single[0], color='grey', linestyle=':', label='one host')
        axis.set_title(f'controller on the {controller_on}')
        axis.set_xlabel('link delay, one way (ms)')
        axis.set_yscale('log')
        axis.grid(True, which='both', alpha=0.3)
        axis.legend()
    axes[0].set_ylabel('RMSE (mm)')
    figure.suptitle('teleop.yaml ramp, real time, two hosts through the emulated link')
    figure.tight_layout()
    figure.savefig(path, dpi=100)


def main():
    """Measure the relay, run the grid, print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seconds', type=float, default=3.0)
    parser.add_argument('--relay-seconds', type=float, default=10.0)
    parser.add_argument('--json', metavar='OUT')
    parser.add_argument('--plot', metavar='PNG')
    parser.add_argument('--skip-graph', action='store_true')
    args = parser.parse_args()
    relay_rows = []
    for link in ('delay=0ms', 'delay=10ms', 'delay=10ms,jitter=2ms'):
        relay_rows.append(measure_relay(link, args.relay_seconds))
        print(relay_rows[-1], file=sys.stderr, flush=True)
    rows = [] if args.skip_graph else graph_grid(args.seconds)
    print(markdown(relay_rows, rows))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({'relay': relay_rows, 'graph': rows},
                                                      indent=1, default=str))
    if args.plot and rows:
        plot(rows, args.plot)


if __name__ == '__main__':
    main()
