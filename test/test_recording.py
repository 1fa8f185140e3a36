"""
Recording real graphs over DDS on loopback: crashes, exactness, replay, a 60 s run.

- SIGKILL the recorder at random moments (one right after its bag file appears, before its
  first flush): ``recover`` yields a valid bag whose messages are, per topic, the
  publisher's samples without a gap, and whose end is within the documented loss bound of
  the kill (100 ms: ``flush_period`` 50 ms, ``drain_period`` 5 ms, and scheduling slack).
- ``run --lockstep --record``: ``analyze`` of the bag gives exactly the metrics (and every
  sample) of ``simulate``; counts agree in ``metadata.yaml``, the MCAP statistics, a linear
  scan and the recorder's receive counters; both Python readers read every message.
- Replaying the recorded reference and states into a fresh ``controller`` re-runs it:
  the same command for every sample, bit for bit.
- 60 s of the real-time graph: every message published on the six control topics is in the
  bag (each publisher's sequence numbers from 1 to its last, no gap), counts agree, and a
  parameter changed during the run is in the bag. The rate the machine gave is not asserted.
"""

import os
import pathlib
import random
import signal
import sys
import threading
import time

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
from pneu_teleop.bag.analysis import analyze, read_run
from pneu_teleop.bag.reader import open_bag
from pneu_teleop.bag.recover import recover
from pneu_teleop.core.config import load_scenario
from pneu_teleop.core.simulation import simulate
from pneu_teleop.graph_run import Observer, run_graph, wait_for
from pneu_teleop.interface.topics import TOPICS
from pneu_teleop.processes import start_process, stop_processes
import pytest
import rclpy
from rclpy.experimental import EventsExecutor
import yaml

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _publisher import payloads  # noqa: E402, I100
from _waiting import log_says, wait_until  # noqa: E402, I100

pytestmark = [pytest.mark.graph, pytest.mark.slow]
ROOT = pathlib.Path(__file__).resolve().parents[1]
RAMP = ROOT / 'config' / 'paper' / 'adaptive_predictive_ramp.yaml'
LOSS_BOUND_S = 0.1
FIRST_MESSAGE = 'first message after'
START_TIMEOUT_S = 30.0
SOURCE_TOPICS = ['/slave/pressure_command', '/slave/force']


def _recorder_command(bag):
    return [sys.executable, '-m', 'pneu_teleop.nodes.recorder', '--ros-args',
            '-p', f'output:={bag}', '-p', "start_topic:=''",
            '-p', 'topics:=[' + ','.join(f"'{t}'" for t in SOURCE_TOPICS) + ']']


def test_killed_recorder_recovers_a_gapless_prefix_within_the_bound(tmp_path):
    rng = random.Random(11)
    # seconds of recording before the kill ('first file': as soon as the file exists)
    delays = ['first file', 1.0] + [rng.uniform(0.5, 3.0) for _ in range(2)]
    # a fresh source for each recorder: one that outlived a SIGKILLed recorder still holds its
    # ghost reader, and rematching beside it once lost 27 samples in the new recorder's first
    # 0.25 s (DDS, not the recorder; README, recorder start-up)
    source = None
    try:
        for index, delay in enumerate(delays):
            source = _fresh_source(source, tmp_path / f'publisher{index}.log')
            bag = tmp_path / f'bag{index}'
            log = tmp_path / f'recorder{index}.log'
            recorder = start_process(_recorder_command(bag), log, dict(os.environ))
            receiving = delay != 'first file'
            if receiving:
                # after a SIGKILLed peer, discovery takes seconds: wait for the recording
                wait_until(log_says(log, FIRST_MESSAGE), START_TIMEOUT_S, 'the first message')
                time.sleep(delay)  # the moment of the kill, not a synchronisation
            else:
                wait_until((bag / f'bag{index}_0.mcap').exists, START_TIMEOUT_S, 'the file')
            killed_at = time.time_ns()
            os.killpg(recorder.pid, signal.SIGKILL)
            recorder.wait()
            assert not (bag / 'metadata.yaml').exists()
            report = recover(bag)
            assert report.damaged_file.exists()
            recovered = open_bag(bag)
            assert recovered.metadata_counts() == recovered.statistics_counts()
            if receiving:
                assert recovered.run['package'] == 'pneu_teleop'  # written before messages
            sequences = {topic: [] for topic in SOURCE_TOPICS}
            for record in recovered.scan():
                k = record.sequence - 1
                assert record.data == payloads(k)[record.topic]  # what was published
                sequences[record.topic].append(record.sequence)
            for topic, seqs in sequences.items():
                if seqs:
                    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), f'{topic}: a gap'
            if receiving:
                assert report.messages > 0
                lost = (killed_at - report.last_log_time) * 1e-9
                assert lost <= LOSS_BOUND_S, f'lost the last {lost * 1e3:.0f} ms'
        # SIGTERM, by contrast, closes the bag: index, summary and metadata.yaml
        source = _fresh_source(source, tmp_path / 'publisher_terminated.log')
        bag = tmp_path / 'terminated'
        log = tmp_path / 'terminated.log'
        recorder = start_process(_recorder_command(bag), log, dict(os.environ))
        wait_until(log_says(log, FIRST_MESSAGE), START_TIMEOUT_S, 'the first message')
        os.killpg(recorder.pid, signal.SIGTERM)
        assert recorder.wait(timeout=20) == 0
        closed = open_bag(bag)
        custom = closed.metadata['custom_data']
        assert sum(closed.metadata_counts().values()) == int(custom['received']) > 0
        assert recover(bag).already_valid
    finally:
        if source is not None:
            stop_processes({'publisher': source})
    assert source.returncode == 0


def _fresh_source(previous, log):
    """Stop the previous 1 kHz source (SIGINT, checked) and start a new one."""
    if previous is not None:
        assert stop_processes({'publisher': previous}) == {'publisher': 0}
    return start_process([sys.executable, str(ROOT / 'test' / '_publisher.py')], log,
                         dict(os.environ))


@pytest.fixture(scope='module')
def lockstep_bag(tmp_path_factory):
    work = tmp_path_factory.mktemp('lockstep')
    bag = work / 'ramp'
    run = run_graph(load_scenario(RAMP), lockstep=True, log_dir=work / 'logs', record=bag)
    return bag, run


def test_lockstep_bag_analyzes_exactly_as_simulate(lockstep_bag):
    bag, run = lockstep_bag
    offline = simulate(load_scenario(RAMP))
    assert run.metrics_source == f'the bag {bag}'
    assert all(code == 0 for code in run.exit_codes.values()), run.exit_codes
    scored, bag_run, report = analyze(bag)
    assert scored.metrics == offline.metrics == run.metrics
    for name in ('x1', 'command', 'estimate', 'x1_ref'):
        assert np.array_equal(getattr(scored, name), getattr(offline.trajectories, name)), name
    assert bag_run.mode == 'lockstep'
    for topic in ('reference', 'state', 'command', 'force', 'estimate', 'feedback'):
        figures = report['timing']['topics'][TOPICS[topic]]
        assert figures['sequence_gaps'] == 0, topic
        assert figures['samples_missing_on_grid'] == 0, topic  # every node, every sample


def test_lockstep_bag_counts_agree_and_every_reader_reads_it(lockstep_bag):
    bag_dir, _ = lockstep_bag
    bag = open_bag(bag_dir)
    scanned = {}
    for record in bag.scan():
        scanned[record.topic] = scanned.get(record.topic, 0) + 1
    custom = bag.metadata['custom_data']
    receiver = {topic: int(custom[f'received {topic}']) for topic in scanned}
    assert bag.metadata_counts() == bag.statistics_counts() == scanned == receiver
    assert custom['dropped'] == '0'
    assert scanned[TOPICS['state']] >= 3000
    with open(bag.mcap_path, 'rb') as stream:
        decoded = sum(1 for _ in make_reader(
            stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert decoded == sum(scanned.values())
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores
    with AnyReader([bag_dir], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        count = sum(1 for c, _, raw in reader.messages()
                    if reader.deserialize(raw, c.msgtype) is not None)
    assert count == sum(scanned.values())
    # the bag alone is enough: its scenario, version, host, start time
    assert 'adaptive_predictive' in bag.scenario_text
    assert {'package_version', 'host', 'start_time'} <= set(bag.run)


def test_replaying_a_bag_into_a_controller_re_runs_it(lockstep_bag, tmp_path):
    """The recorded reference and states into a fresh lockstep controller: same commands."""
    bag, _ = lockstep_bag
    recorded = read_run(bag).samples.commands
    params = tmp_path / 'params.yaml'
    document = yaml.safe_load(open_bag(bag).scenario_text)
    document.pop('recorder')  # node-specific values would win over the -p below
    # the replay keeps the recorded timing (log times, when the recorder took each message),
    # pauses included: one fresh clone's recorder took no state for 1.175 s after sample 1662
    # while the plant counted on, and the re-run controller, its lockstep_timeout 1 s, took
    # the replayed pause for stale inputs and latched
    document['controller']['ros__parameters']['lockstep_timeout'] = 30.0
    params.write_text(yaml.safe_dump(document), encoding='utf-8')
    replayed = tmp_path / 'replayed'
    ros = ['--ros-args', '--params-file', str(params)]
    recorder = start_process(
        [sys.executable, '-m', 'pneu_teleop.nodes.recorder'] + ros +
        ['-p', f'output:={replayed}', '-p', "start_topic:=''",
         '-p', f"topics:=['{TOPICS['command']}']"], tmp_path / 'recorder.log', dict(os.environ))
    controller = start_process([sys.executable, '-m', 'pneu_teleop.nodes.controller'] + ros,
                               tmp_path / 'controller.log', dict(os.environ))
    context = rclpy.Context()
    rclpy.init(context=context)
    watcher = Observer(context, lean=True, lockstep=True)  # sees the controller's answers
    executor = EventsExecutor(context=context)
    executor.add_node(watcher.node)
    replay = None
    try:
        # the watcher and the recorder matched by the controller's command writer before the
        # first state goes out (volatile: an answer published before the match is never
        # delivered; a reader's own match, get_publisher_count, can come first)
        matched = f'matched_subscribers {TOPICS["command"]}'
        wait_for(executor, {'controller': controller, 'recorder': recorder}, tmp_path,
                 lambda: watcher.diagnostics.get('controller', {}).get(matched, 0) >= 2, 60.0,
                 'the controller to match the watcher and the recorder')
        replay = start_process(
            [sys.executable, '-m', 'pneu_teleop', 'replay', str(bag), '--rate', '1.0',
             '--topics', TOPICS['reference'], TOPICS['state'], '--wait-for-subscribers', '1',
             '--no-clock'], tmp_path / 'replay.log', dict(os.environ))
        wait_for(executor, {'controller': controller}, tmp_path,
                 lambda: replay.poll() is not None and len(watcher.commands) >= len(recorded),
                 120.0, 'every sample answered')
        # the recorder has taken every answer too (its receive counter on /diagnostics)
        wait_for(executor, {'controller': controller, 'recorder': recorder}, tmp_path,
                 lambda: watcher.diagnostics.get('recorder', {}).get(
                     'received /slave/pressure_command', 0) >= len(recorded),
                 10.0, 'the recorder to take every answer')
    finally:
        running = {'controller': controller, 'recorder': recorder, 'replay': replay}
        codes = stop_processes({name: p for name, p in running.items() if p is not None})
        executor.shutdown()
        watcher.node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert codes['replay'] == 0
    assert codes['recorder'] == 0, (tmp_path / 'recorder.log').read_text()
    commands = {}
    from pneu_teleop.interface.wire import PressureCodec
    codec = PressureCodec()
    for record in open_bag(replayed).scan():
        stamp, value, _ = codec.decode(record.data)
        commands.setdefault(stamp, value)
    samples = sorted(recorded)
    assert len(samples) >= 3000
    assert [commands.get(s) for s in samples] == [recorded[s] for s in samples]


def _change_parameter_later(delay, results):
    """Set controller.mode_switch_blend through the parameter service, after a delay."""
    import rclpy
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    time.sleep(delay)  # the moment of the change during the run, not a synchronisation
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('test_tuner', context=context)
    client = node.create_client(SetParameters, '/controller/set_parameters')
    try:
        if client.wait_for_service(timeout_sec=10.0):
            future = client.call_async(SetParameters.Request(
                parameters=[Parameter('mode_switch_blend', value=0.07).to_parameter_msg()]))
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            executor.spin_until_future_complete(future, timeout_sec=10.0)
            results.append(future.result().results[0].successful)
            executor.shutdown()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_sixty_seconds_at_1khz_without_a_gap(tmp_path):
    bag = tmp_path / 'long'
    changes = []
    tuner = threading.Thread(target=_change_parameter_later, args=(20.0, changes))
    tuner.start()
    run = run_graph(load_scenario(RAMP), duration=62.0, log_dir=tmp_path / 'logs', record=bag,
                    extra_parameters={'realtime_priority': 50})  # as deployed (test_graph)
    tuner.join()
    assert changes == [True]
    assert run.metrics_source == f'the bag {bag}'
    _, bag_run, report = analyze(bag)
    recorded = open_bag(bag)
    custom = recorded.metadata['custom_data']
    counts = recorded.statistics_counts()
    assert recorded.metadata_counts() == counts
    assert all(int(custom[f'received {t}']) == n for t, n in counts.items())
    # nothing is lost: every topic's sequence numbers run without a gap from its first
    # recorded message; the plant's topics from its very first message (it starts only once
    # the recorder is subscribed); and the run is covered from sample 0 on every topic that
    # follows the plant's samples (a master may publish windows before the run starts). How
    # many samples the machine gave is a benchmark figure, not asserted.
    receipts = bag_run.receipts
    origin = min(stamp for stamp, _, _ in receipts['state'])
    for topic in ('reference', 'state', 'command', 'force', 'estimate', 'feedback'):
        figures = report['timing']['topics'][TOPICS[topic]]
        assert figures['sequence_gaps'] == 0, (topic, figures)
    for topic in ('state', 'force'):
        assert report['timing']['topics'][TOPICS[topic]]['first_sequence'] == 1, topic
    for topic in ('reference', 'command', 'estimate'):
        assert min(stamp for stamp, _, _ in receipts[topic]) <= origin, topic
    assert [(c['node'], c['name'], c['value']) for c in report['parameter_changes']] == \
        [('/controller', 'mode_switch_blend', 0.07)]
