"""
Bags without a graph: the layout, round trips, recovery of every truncation, offline bags.

- The writer's bag opens with the ``mcap`` reader, ``mcap_ros2`` and ``rosbags``; every
  message comes back byte for byte; counts agree in ``metadata.yaml``, the MCAP statistics
  and a linear scan. Its packed chunk indexes (the recorder's memory) leave the file byte
  for byte as ``mcap``'s own writer makes it.
- A file cut at any byte (a recorder killed at any moment, before its first flush too)
  recovers into a valid bag whose messages are an exact prefix of those written, holding at
  least every chunk flushed before the cut.
- ``simulate --record`` then ``analyze`` gives exactly the metrics of ``simulate``.
- The recorder node (in-process): what it receives is what was published, byte for byte,
  with publisher sequence numbers; a write failure stops the recording, not the node.
"""

import errno
import json
import pathlib
import random
import time

from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory
import numpy as np
from pneu_teleop.bag import format as bag_format
from pneu_teleop.bag.analysis import analyze
from pneu_teleop.bag.packed_index import pack_chunk_indexes
from pneu_teleop.bag.reader import open_bag
from pneu_teleop.bag.recover import recover
from pneu_teleop.bag.writer import BagWriter
from pneu_teleop.cli import main
from pneu_teleop.core.config import load_scenario
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.simulation import simulate
from pneu_teleop.interface.wire import PressureCodec, StateCodec, WindowCodec, WrenchCodec
import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
RAMP = ROOT / 'config' / 'paper' / 'adaptive_predictive_ramp.yaml'
T_NS = 1_000_000
TOPICS = {
    '/slave/joint_states': ('sensor_msgs/msg/JointState',
                            lambda k: StateCodec().encode(k * T_NS, k * 1e-3, 0.5, -k * 1.0)),
    '/slave/pressure_command': ('sensor_msgs/msg/FluidPressure',
                                lambda k: PressureCodec().encode(k * T_NS, k + 0.25, 0.0)),
    '/slave/force': ('geometry_msgs/msg/WrenchStamped',
                     lambda k: WrenchCodec().encode(k * T_NS, -k * 0.5, 0, 0, 0, 0, 0)),
    '/master/reference': ('trajectory_msgs/msg/JointTrajectory',
                          lambda k: WindowCodec(3, T_NS).encode(k * T_NS, [k, k + 1.0, 2.0],
                                                                [0.0] * 3, [0.0] * 3)),
}


def write_synthetic(path, samples, flush_every=None, on_flush=None):
    """Write `samples` messages per topic; return [(topic, data, log, publish, seq)]."""
    writer = BagWriter(path, chunk_size=1 << 20)
    writer.add_metadata(bag_format.RUN_RECORD, {'mode': 'realtime', 'host': 'test'})
    for topic, (type_name, _) in TOPICS.items():
        writer.add_topic(topic, type_name, [bag_format.qos_profile(depth=1000)])
    written = []
    for k in range(samples):
        for topic, (_, encode) in TOPICS.items():
            data = encode(k)
            log_time = 1_700_000_000_000_000_000 + k * T_NS + len(written)
            writer.write(topic, data, log_time, k * T_NS, k + 1)
            written.append((topic, data, log_time, k * T_NS, k + 1))
        if flush_every and (k + 1) % flush_every == 0:
            writer.flush()
            if on_flush:
                on_flush(len(written), writer)
    return writer, written


def test_bag_layout_opens_with_every_reader(tmp_path):
    bag_dir = tmp_path / 'run1'
    writer, written = write_synthetic(bag_dir, 200, flush_every=50)
    writer.close({'note': 'test'})
    assert sorted(p.name for p in bag_dir.iterdir()) == ['metadata.yaml', 'run1_0.mcap']
    info = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['run1_0.mcap']
    entry = info['topics_with_message_count'][0]['topic_metadata']
    assert isinstance(entry['offered_qos_profiles'], list)  # v9: a YAML list, not a string
    assert entry['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert entry['type_description_hash'].startswith('RIHS01_')
    bag = open_bag(bag_dir)
    assert bag.header.profile == 'ros2'
    for schema in bag.summary.schemas.values():
        assert schema.encoding == 'ros2msg'
        assert b'MSG: std_msgs/Header' in schema.data and b'MSG: builtin_interfaces/Time' in \
            schema.data  # every nested definition
    for channel in bag.summary.channels.values():
        assert channel.message_encoding == 'cdr'
        assert yaml.safe_load(channel.metadata['offered_qos_profiles'])[0]['depth'] == 1000
        assert channel.metadata['topic_type_hash'] == \
            bag_format.type_hash(bag.topics[channel.topic])
    # byte for byte, in file order, with times and sequence numbers
    scanned = [(r.topic, r.data, r.log_time, r.publish_time, r.sequence) for r in bag.scan()]
    assert scanned == written
    expected = dict.fromkeys(TOPICS, 200)
    assert bag.metadata_counts() == bag.statistics_counts() == expected
    assert info['message_count'] == len(written)
    # the mcap ROS 2 decoder and the rosbags readers decode every message
    with open(bag.mcap_path, 'rb') as stream:
        decoded = [message for *_, message in make_reader(
            stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    assert len(decoded) == len(written)
    assert decoded[1].fluid_pressure == 0.25
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores
    with AnyReader([bag_dir], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        messages = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()]
        assert {c.msgtype for c in reader.connections} == {t for t, _ in TOPICS.values()}
        assert all(c.ext.offered_qos_profiles[0].depth == 1000 for c in reader.connections)
    assert len(messages) == len(written)


def test_a_bag_is_never_overwritten(tmp_path):
    (tmp_path / 'bag').mkdir()
    with pytest.raises(bag_format.BagExistsError, match='never overwritten'):
        BagWriter(tmp_path / 'bag')


def _mcap_file(path, packed, chunks):
    """Write `chunks` chunks of 6 messages with an mcap Writer; return the file's bytes."""
    with open(path, 'wb') as stream:
        writer = Writer(stream)
        store = pack_chunk_indexes(writer) if packed else None
        writer.start(profile='ros2', library='test')
        schema = writer.register_schema(name='a/msg/B', encoding='ros2msg', data=b'')
        channels = [writer.register_channel(topic=f'/t{i}', message_encoding='cdr',
                                            schema_id=schema) for i in range(6)]
        for chunk in range(chunks):
            for k, channel in enumerate(channels):
                stamp = (chunk * 6 + k) * T_NS
                writer.add_message(channel_id=channel, log_time=stamp, data=bytes([k]) * 9,
                                   publish_time=stamp, sequence=chunk)
            writer._Writer__finalize_chunk()  # what BagWriter.flush does after each period
        if store is not None:
            assert len(store) == chunks
        writer.finish()
    return path.read_bytes()


def test_packed_chunk_indexes_write_the_same_file_byte_for_byte(tmp_path):
    """The recorder's packed chunk indexes change its memory, never the file."""
    plain = _mcap_file(tmp_path / 'plain.mcap', False, 40)
    assert _mcap_file(tmp_path / 'packed.mcap', True, 40) == plain
    with open(tmp_path / 'packed.mcap', 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert len(summary.chunk_indexes) == 40
    writer, _ = write_synthetic(tmp_path / 'bag', 30, flush_every=10)
    assert len(writer.chunk_indexes) == 3
    with pytest.raises(ValueError, match='needs a fresh mcap Writer'):
        pack_chunk_indexes(writer._writer)


def test_every_truncation_recovers_an_exact_prefix(tmp_path):
    """Cut the file of a killed writer anywhere: recover keeps exactly the flushed prefix."""
    flushed = []  # (file size after a flush, messages written by then)
    source = tmp_path / 'source'
    writer, written = write_synthetic(
        source, 300, flush_every=40,
        on_flush=lambda count, w: flushed.append(((source / 'source_0.mcap').stat().st_size,
                                                  count)))
    data = (source / 'source_0.mcap').read_bytes()  # not closed: as a killed recorder left it
    assert len(flushed) == 7
    rng = random.Random(4)
    cuts = [0, 8, 30, flushed[0][0] - 1, flushed[0][0], len(data)] + \
        [rng.randrange(len(data)) for _ in range(25)]
    for index, cut in enumerate(cuts):
        bag_dir = tmp_path / f'cut{index}'
        bag_dir.mkdir()
        (bag_dir / 'cut{}_0.mcap'.format(index)).write_bytes(data[:cut])
        report = recover(bag_dir)
        assert report.damaged_file.exists() and report.damaged_file.read_bytes() == data[:cut]
        bag = open_bag(bag_dir)
        kept = [(r.topic, r.data, r.log_time, r.publish_time, r.sequence) for r in bag.scan()]
        assert kept == written[:len(kept)], f'cut at {cut}: not a prefix'
        assert report.messages == len(kept)
        at_least = max((count for size, count in flushed if size <= cut), default=0)
        assert len(kept) >= at_least, f'cut at {cut}: lost flushed messages'
        assert bag.metadata_counts() == bag.statistics_counts()
        if cut >= flushed[0][0]:  # written before the first chunk: it survives
            assert bag.run == {'mode': 'realtime', 'host': 'test'}
        else:
            assert bag.run in ({}, {'mode': 'realtime', 'host': 'test'})
    assert recover(tmp_path / f'cut{len(cuts) - 1}').already_valid
    (tmp_path / 'other').mkdir()
    (tmp_path / 'other' / 'other_0.mcap').write_bytes(b'not a bag')
    with pytest.raises(bag_format.BagError, match='not an MCAP file'):
        recover(tmp_path / 'other')


def test_offline_bag_analyzes_exactly_as_simulate(tmp_path, capsys):
    bag_dir = tmp_path / 'offline'
    assert main(['simulate', str(RAMP), '--record', str(bag_dir)]) == 0
    run, bag_run, report = analyze(bag_dir)
    offline = simulate(load_scenario(RAMP))
    assert run.metrics == offline.metrics
    for name in ('x1', 'x2', 'command', 'estimate', 'x1_ref'):
        assert np.array_equal(getattr(run, name), getattr(offline.trajectories, name)), name
    assert np.array_equal(run.force, offline.trajectories.disturbance)
    assert np.array_equal(run.applied[1:], offline.trajectories.applied[:-1])
    assert bag_run.mode == 'offline'
    assert all(f['sequence_gaps'] == 0 and f['samples_missing_on_grid'] == 0
               for f in report['timing']['topics'].values())
    assert report['transparency']['gain'] == pytest.approx(1.0, abs=0.01)
    # the bag alone re-simulates the run
    capsys.readouterr()
    assert main(['simulate', str(bag_dir), '--json']) == 0
    assert '"rmse_mm": 0.19' in capsys.readouterr().out
    assert main(['simulate', str(RAMP), '--record', str(bag_dir)]) == 2  # never overwritten


def test_an_adapting_offline_run_records_the_delay_estimate_of_every_sample(tmp_path):
    from pneu_teleop.interface.topics import DELAY_ESTIMATE
    from pneu_teleop.interface.wire import Vector3Codec
    scenario_file = pathlib.Path(__file__).parents[1] / 'config' / 'delay_step.yaml'
    bag_dir = tmp_path / 'adapting'
    assert main(['simulate', str(scenario_file), '--record', str(bag_dir),
                 '--set', 'master_reference.duration=0.5']) == 0
    offline = simulate(load_scenario(scenario_file,
                                     overrides=['master_reference.duration=0.5'])).trajectories
    codec = Vector3Codec()
    records = list(open_bag(bag_dir).messages([DELAY_ESTIMATE]))
    assert [r.sequence for r in records] == list(range(1, offline.x1.size + 1))
    decoded = [codec.decode(r.data) for r in records]
    # as the controller node publishes it: the state's stamp; x, y, z = D_hat, confidence, N
    assert [d[0] for d in decoded] == [k * 1_000_000 for k in range(offline.x1.size)]
    assert [d[1] for d in decoded] == [float(v) for v in offline.delay_estimate]
    assert [d[2] for d in decoded] == [float(v) for v in offline.delay_confidence]
    assert [d[3] for d in decoded] == [float(v) for v in offline.delay_in_use]
    # without adaptation there is no such topic
    plain = tmp_path / 'plain'
    main(['simulate', str(RAMP), '--record', str(plain), '--set', 'master_reference.duration=0.2'])
    assert not list(open_bag(plain).messages([DELAY_ESTIMATE]))


def test_analyze_outputs(tmp_path, capsys):
    bag_dir = tmp_path / 'offline'
    main(['simulate', str(RAMP), '--record', str(bag_dir)])
    other = tmp_path / 'other'
    main(['simulate', str(RAMP), '--set', 'controller.mode=predictive', '--record', str(other)])
    capsys.readouterr()
    png, table = tmp_path / 'run.png', tmp_path / 'run.csv'
    assert main(['analyze', str(bag_dir), '--plot', str(png), '--csv', str(table)]) == 0
    text = capsys.readouterr().out
    assert 'rmse_mm' in text and 'state -> command' in text and 'force feedback' in text
    assert png.stat().st_size > 10_000
    lines = table.read_text().splitlines()
    assert lines[0].startswith('time,stamp_ns,x1_ref,x1') and len(lines) == 3001
    assert main(['analyze', str(bag_dir), '--json']) == 0
    assert {'metrics', 'transparency'} <= set(json.loads(capsys.readouterr().out))
    assert main(['compare', str(bag_dir), str(other)]) == 0
    text = capsys.readouterr().out
    assert 'adaptive_predictive' in text and 'predictive' in text and 'rmse_mm' in text
    assert main(['analyze', str(tmp_path / 'missing')]) == 1


# the recorder node, in-process -------------------------------------------------------------


def _spin(executor, seconds, until=None):
    from rclpy.task import Future
    never = Future()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not (until and until()):
        executor.spin_until_future_complete(never, timeout_sec=0.01)


def _recorder(context, tmp_path, **values):
    from pneu_teleop.nodes.recorder import RecorderNode
    from rclpy.parameter import Parameter
    values.setdefault('output', str(tmp_path / 'bag'))
    values.setdefault('start_timeout', 0.0)
    values.setdefault('topics', list(TOPICS))
    values.setdefault('start_topic', '')
    return RecorderNode(argv=[], context=context, parameter_overrides=[
        Parameter(name, value=value) for name, value in values.items()])


@pytest.mark.ros
def test_recorder_keeps_every_published_byte_with_sequence_numbers(context, tmp_path):
    from pneu_teleop.nodes.qos import PUBLISH_QOS
    from pneu_teleop.interface.wire import message_class
    from rclpy.experimental import EventsExecutor
    recorder = _recorder(context, tmp_path)
    source = __import__('rclpy').create_node('source', context=context)
    publishers = {topic: source.create_publisher(message_class(type_name), topic, PUBLISH_QOS)
                  for topic, (type_name, _) in TOPICS.items()}
    executor = EventsExecutor(context=context)
    executor.add_node(recorder)
    executor.add_node(source)
    _spin(executor, 5.0, until=lambda: all(p.get_subscription_count() for p in
                                           publishers.values()))
    published = {topic: [] for topic in TOPICS}
    sent_between = []
    for k in range(500):
        before = time.time_ns()
        for topic, (_, encode) in TOPICS.items():
            data = encode(k)
            publishers[topic].publish(data)
            published[topic].append(data)
        sent_between.append((before, time.time_ns()))
        _spin(executor, 0.0005)
    _spin(executor, 2.0, until=lambda: recorder.counters['received'] == 500 * len(TOPICS))
    recorder.on_shutdown()
    bag = open_bag(tmp_path / 'bag')
    recorded = {topic: [] for topic in TOPICS}
    for record in bag.scan():
        recorded[record.topic].append((record.data, record.sequence, record.publish_time,
                                       record.log_time))
    for topic in TOPICS:
        assert [r[0] for r in recorded[topic]] == published[topic], topic
        assert [r[1] for r in recorded[topic]] == list(range(1, 501)), topic  # no gap
        # publish_time is the source timestamp (rosbag2), taken inside publish()
        for k, (_, _, sent, received) in enumerate(recorded[topic]):
            assert sent_between[k][0] <= sent <= sent_between[k][1], (topic, k)
            assert sent <= received, (topic, k)
    counts = dict.fromkeys(TOPICS, 500)
    assert bag.metadata_counts() == bag.statistics_counts() == counts
    assert {t: recorder.received[t] for t in TOPICS} == counts
    custom = bag.metadata['custom_data']
    assert all(custom[f'received {t}'] == '500' for t in TOPICS)
    assert recorder.counters['dropped'] == 0
    executor.shutdown()
    recorder.destroy_node()
    source.destroy_node()


class _FullDisk:
    """A stream whose writes fail as a full disk's do."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, data):
        raise OSError(errno.ENOSPC, 'No space left on device')

    def __getattr__(self, name):
        return getattr(self.stream, name)


@pytest.mark.ros
def test_a_failing_disk_stops_the_recording_not_the_node(context, tmp_path):
    from diagnostic_msgs.msg import DiagnosticStatus
    recorder = _recorder(context, tmp_path)
    writer = recorder.writer
    writer._writer._Writer__stream = _FullDisk(writer._stream)
    intake = recorder_intake(recorder)
    recorder.record([(1, intake, b'\0\1\0\0' + bytes(40), 1, 1)])
    assert recorder.counters['written'] == 1  # buffered in the open chunk
    recorder.on_flush()
    assert recorder.fault.startswith('write failed: No space left')
    level, message = recorder.diagnostic_level()
    assert level == DiagnosticStatus.ERROR and 'not recording' in message
    # still running: later messages are received and counted as dropped
    recorder.record([(k, intake, b'\0\1\0\0' + bytes(40), k, k) for k in (2, 3, 4)])
    assert recorder.counters['received'] == 4 and recorder.counters['dropped'] == 3
    assert recorder.received[intake.topic] == 4
    recorder.on_shutdown()
    recorder.destroy_node()


def recorder_intake(recorder):
    """Return a stand-in for an intake subscription of the state topic."""
    class Intake:
        topic = '/slave/joint_states'
        type_name = 'sensor_msgs/msg/JointState'
        channel_registered = False
    return Intake()


@pytest.mark.ros
def test_recorder_start_up_checks(context, tmp_path):
    (tmp_path / 'exists').mkdir()
    with pytest.raises(ConfigError, match='never overwritten'):
        _recorder(context, tmp_path, output=str(tmp_path / 'exists'))
    with pytest.raises(ConfigError, match='start_topic'):
        _recorder(context, tmp_path, start_topic='/not/recorded')
    # an unwritable place: reported, not recording, but the node runs
    recorder = _recorder(context, tmp_path, output='/proc/pneu_teleop_cannot_write/bag')
    assert 'cannot create the bag' in recorder.fault
    recorder.on_drain()
    recorder.on_shutdown()
    recorder.destroy_node()


def test_the_recorder_takes_every_design_topic_but_the_clock_by_default():
    # DESIGN section 3 without /clock, plus /parameter_events (the run's parameter changes)
    from pneu_teleop.core.parameters import RECORDED_TOPICS
    from pneu_teleop.interface import topics
    assert sorted(RECORDED_TOPICS) == sorted(
        set(topics.TOPIC_TYPES) - {topics.CLOCK}), 'the core table and the topics differ'


@pytest.mark.ros
def test_recorder_and_replay_parameters_through_the_services(context, tmp_path):
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import Parameter
    from pneu_teleop.nodes.replay import ReplayNode
    recorder = _recorder(context, tmp_path)
    topics = recorder.describe_parameter('topics')
    assert topics.type == ParameterType.PARAMETER_STRING_ARRAY and topics.read_only
    result = recorder.set_parameters([Parameter('flush_period', value=0.01)])[0]
    assert not result.successful and 'read-only' in result.reason
    recorder.on_shutdown()
    recorder.destroy_node()
    bag = tmp_path / 'offline'
    main(['simulate', str(RAMP), '--record', str(bag), '--set', 'master_reference.duration=0.2'])
    replay = ReplayNode(context=context, parameter_overrides=[
        Parameter('bag', value=str(bag)), Parameter('start_delay', value=0.0)])
    assert sorted(replay.topics) == sorted(open_bag(bag).topics)
    assert not replay.set_parameters([Parameter('rate', value=0.0)])[0].successful
    assert replay.set_parameters([Parameter('rate', value=2.0)])[0].successful
    from rclpy.experimental import EventsExecutor
    from rosgraph_msgs.msg import Clock
    clocks = []
    listener = __import__('rclpy').create_node('clock_listener', context=context)
    listener.create_subscription(Clock, '/clock', clocks.append, 10)
    executor = EventsExecutor(context=context)
    executor.add_node(replay)
    executor.add_node(listener)
    began = time.monotonic()
    _spin(executor, 10.0, until=lambda: replay.finished)
    assert replay.finished and replay.counters['published'] == 6 * 200
    assert time.monotonic() - began >= 0.199 / 2.0  # the bag's 0.2 s at twice the speed
    _spin(executor, 0.1)
    stamps = [c.clock.sec * 10 ** 9 + c.clock.nanosec for c in clocks]
    assert len(stamps) >= 3 and stamps == sorted(stamps)  # bag time, for use_sim_time nodes
    assert 0 <= stamps[0] and stamps[-1] <= 0.25e9
    listener.destroy_node()
    executor.shutdown()
    replay.destroy_node()
    with pytest.raises(ConfigError, match='replay.topics'):
        ReplayNode(context=context, parameter_overrides=[
            Parameter('bag', value=str(bag)), Parameter('topics', value=['/not/there'])])
    with pytest.raises(ConfigError, match='replay.bag'):
        ReplayNode(context=context, parameter_overrides=[
            Parameter('bag', value=str(tmp_path / 'none'))])


@pytest.mark.ros
def test_bag_type_hashes_equal_what_rclpy_reports(context):
    """The RIHS01 hash in channel metadata and metadata.yaml is the one rclpy announces."""
    from pneu_teleop.interface.topics import TOPIC_TYPES
    from pneu_teleop.interface.wire import message_class
    node = __import__('rclpy').create_node('hash_probe', context=context)
    try:
        for topic, type_name in TOPIC_TYPES.items():
            node.create_publisher(message_class(type_name), f'/hash_probe{topic}', 10)
            (info,) = node.get_publishers_info_by_topic(f'/hash_probe{topic}')
            assert str(info.topic_type_hash) == bag_format.type_hash(type_name), type_name
    finally:
        node.destroy_node()
