"""
Benchmark recording: the real-time 1 kHz graph recorded, a bare writer, and kill losses.

1. The real-time graph (one process per node, the 0.5 Hz sine of ``bench_graph.py``) runs
   for ``--seconds`` (default 30) with the ``recorder`` in its own process; reported: the
   messages per second it wrote, its CPU (of one core), drops (the recorder's dropped
   counter, and gaps in every publisher's sequence numbers on the six control topics),
   and the graph's CPU beside it.
2. The writer alone: microseconds per message for :class:`~pneu_teleop.bag.writer.BagWriter`
   writing the graph's mix of messages with a flush every 50 ms worth of samples.
3. Kill losses: a 1 kHz source (``test/_publisher.py``), the recorder SIGKILLed ``--kills``
   times (default 5) at random moments after its first message; for each, the recorder's
   start-up (spawn to first message) and the time between the last recovered message and
   the kill. A recorder that recorded nothing is reported as such.

Usage: python benchmark/bench_record.py [--seconds 30] [--kills 5]
"""

import argparse
import os
import pathlib
import random
import signal
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'test'))

from pneu_teleop.bag.analysis import analyze  # noqa: E402
from pneu_teleop.bag.recover import recover  # noqa: E402
from pneu_teleop.bag.writer import BagWriter  # noqa: E402
from pneu_teleop.core.config import load_scenario  # noqa: E402
from pneu_teleop.graph_run import run_graph  # noqa: E402
from pneu_teleop.interface.topics import TOPICS  # noqa: E402
from pneu_teleop.interface.wire import PressureCodec, StateCodec, WindowCodec, WrenchCodec  # noqa
from pneu_teleop.processes import start_process, stop_processes  # noqa: E402
from _waiting import log_says, wait_until  # noqa: E402, I100

SINE = ['master_reference.trajectory=sine', 'master_reference.amplitude=0.01',
        'master_reference.frequency=0.5']


def graph(seconds, work):
    """Record the real-time graph; return the figures."""
    scenario = load_scenario(ROOT / 'config' / 'teleop.yaml',
                             SINE + [f'master_reference.duration={float(seconds)}'])
    bag = work / 'graph'
    run = run_graph(scenario, duration=seconds, log_dir=work / 'logs', record=bag)
    _, _, report = analyze(bag, duration=seconds)
    topics = report['timing']['topics']
    gaps = {topic: figures['sequence_gaps'] for topic, figures in topics.items()}
    written = sum(report['counts'].values())
    return {'messages_per_s': written / seconds, 'written': written,
            'sequence_gaps': gaps, 'recorder_cpu_percent': run.cpu_percent.get('recorder'),
            'cpu_percent': run.cpu_percent, 'dropped': _dropped(bag)}


def _dropped(bag):
    from pneu_teleop.bag.reader import open_bag
    return int(open_bag(bag).metadata['custom_data']['dropped'])


def writer_cost(samples, work):
    """Microseconds per message for the bag writer alone."""
    window = WindowCodec(21, 1_000_000).encode(0, [0.0] * 21, [0.0] * 21, [0.0] * 21)
    payloads = {TOPICS['reference']: window,
                TOPICS['state']: StateCodec().encode(0, 0.0, 0.0, 0.0),
                TOPICS['command']: PressureCodec().encode(0, 0.0, 0.0),
                TOPICS['force']: WrenchCodec().encode(0, 0.0, 0, 0, 0, 0, 0),
                TOPICS['estimate']: WrenchCodec().encode(0, 0.0, 0, 0, 0, 0, 0),
                TOPICS['feedback']: WrenchCodec().encode(0, 0.0, 0, 0, 0, 0, 0)}
    from pneu_teleop.bag.format import qos_profile
    from pneu_teleop.interface.topics import TOPIC_TYPES
    writer = BagWriter(work / 'writer')
    for topic in payloads:
        writer.add_topic(topic, TOPIC_TYPES[topic], [qos_profile()])
    began = time.perf_counter()
    for k in range(samples):
        for topic, data in payloads.items():
            writer.write(topic, data, k * 1_000_000, k * 1_000_000, k + 1)
        if k % 50 == 49:
            writer.flush()
    writer.close()
    return 1e6 * (time.perf_counter() - began) / (samples * len(payloads))


def kill_losses(kills, work):
    """
    SIGKILL the recorder at random moments; return each kill's start-up and lost tail.

    The random moment counts from the recorder's first message: after a SIGKILLed peer,
    DDS discovery takes seconds, and a kill before the first message would measure that.

    :returns: [(seconds from spawn to the first message, or None; lost tail in ms, or None)]
    """
    source = start_process([sys.executable, str(ROOT / 'test' / '_publisher.py')],
                           work / 'publisher.log', dict(os.environ))
    rng = random.Random(7)
    results = []
    try:
        for index in range(kills):
            bag = work / f'kill{index}'
            log = work / f'recorder{index}.log'
            command = [sys.executable, '-m', 'pneu_teleop.nodes.recorder', '--ros-args',
                       '-p', f'output:={bag}', '-p', "start_topic:=''", '-p',
                       "topics:=['/slave/pressure_command','/slave/force']"]
            spawned = time.monotonic()
            recorder = start_process(command, log, dict(os.environ))
            try:
                wait_until(log_says(log, 'first message after'), 30.0, 'the first message')
                started = time.monotonic() - spawned
                time.sleep(rng.uniform(0.5, 3.0))  # the moment of the kill
            except TimeoutError:
                started = None
            killed_at = time.time_ns()
            os.killpg(recorder.pid, signal.SIGKILL)
            recorder.wait()
            report = recover(bag)
            lost = None if report.last_log_time is None else \
                (killed_at - report.last_log_time) * 1e-6
            results.append((started, lost))
    finally:
        stop_processes({'publisher': source})
    return results


def main():
    """Run the three measurements and print them."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=30.0)
    parser.add_argument('--kills', type=int, default=5)
    args = parser.parse_args()
    os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    work = pathlib.Path(tempfile.mkdtemp(prefix='pneu_teleop_bench_record_'))
    figures = graph(args.seconds, work)
    print(f'recording the real-time graph for {args.seconds:g} s (one process per node):')
    print(f'  written                 {figures["written"]} messages, '
          f'{figures["messages_per_s"]:.0f} per second')
    print(f'  recorder CPU            {figures["recorder_cpu_percent"]:.1f} % of one core')
    print(f'  dropped by the recorder {figures["dropped"]}')
    print('  sequence gaps           ' + ', '.join(
        f'{topic} {gaps}' for topic, gaps in figures['sequence_gaps'].items()))
    print('  CPU of every process    ' + ', '.join(
        f'{name} {value:.0f} %' for name, value in sorted(figures['cpu_percent'].items())))
    cost = writer_cost(20_000, work)
    print(f'bag writer alone: {cost:.2f} us per message (graph mix, flush every 50 samples)')
    results = kill_losses(args.kills, work)
    print(f'recorder SIGKILLed {len(results)} times:')
    for started, lost in results:
        print('  first message ' + ('never, in 30 s' if started is None else
                                    f'{started:.2f} s after spawn') +
              ', lost tail ' + ('-: nothing recorded' if lost is None else f'{lost:.0f} ms'))
    losses = [lost for _, lost in results if lost is not None]
    if losses:
        print(f'  max lost tail {max(losses):.0f} ms (bound 100 ms)')


if __name__ == '__main__':
    main()
