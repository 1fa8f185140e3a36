"""
In-process delivery (:mod:`pneu_teleop.nodes.intra_process`).

- KEEP_LAST depth and order are kept; deliveries never nest and let the executor's timers
  run in between;
- nothing goes to the middleware on a topic without an external subscriber; one that joins
  mid-run gets every sample from its match on, and one that leaves stops the copies;
- a composed lockstep run publishes to the middleware only the topics the observer takes.

The bit-for-bit lockstep comparison with and without it is in test_graph.py.
"""

import pathlib
import sys
import threading

from pneu_teleop.core.config import load_scenario
from pneu_teleop.graph_run import run_graph
from pneu_teleop.interface.topics import TOPICS
from pneu_teleop.interface.wire import StateCodec
from pneu_teleop.nodes.intra_process import BATCH, LocalBus
from pneu_teleop.nodes.qos import record_qos
import pytest
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _waiting import wait_until  # noqa: E402, I100

ROOT = pathlib.Path(__file__).resolve().parents[1]
T_NS = 1_000_000
CODEC = StateCodec()


def sample(k):
    """Return the serialized state of sample k (its stamp tells the sample)."""
    return CODEC.encode(k * T_NS, 0.001 * k, 0.0, 0.0)


def stamp_of(data):
    """Return the sample index of a serialized state."""
    return CODEC.decode(data)[0] // T_NS


class Bus:
    """A LocalBus on one node of a private context, run by an EventsExecutor."""

    def __init__(self, context):
        self.node = rclpy.create_node('intra_test', context=context)
        self.bus = LocalBus()
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.node)

    def publisher(self, topic):
        return self.bus.add_publisher(self.node, JointState, topic, record_qos(True))

    def subscription(self, topic, callback, depth):
        def make_reader():
            return self.node.create_subscription(JointState, topic, callback, depth, raw=True)
        return self.bus.add_subscription(self.node, JointState, topic, callback,
                                         QoSProfile(depth=depth), True, make_reader)

    def spin_until(self, condition, what, timeout=10.0):
        wait_until(lambda: self.executor.spin_once(timeout_sec=0.01) or condition(), timeout,
                   what)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def bus(context):
    made = Bus(context)
    yield made
    made.close()


@pytest.mark.ros
def test_depth_and_order_are_kept(bus):
    shallow, deep = [], []
    bus.subscription('/t', lambda data: shallow.append(stamp_of(data)), 3)
    first = bus.subscription('/t', lambda data: deep.append(stamp_of(data)), 20_000)
    assert first.reader is not None  # no publisher in the process yet: the middleware's
    publisher = bus.publisher('/t')
    assert first.reader is None  # served in-process now, never twice
    for k in range(5):  # before the executor runs: the shallow queue keeps the newest 3
        publisher.publish(sample(k))
    bus.bus.attach(bus.executor)
    bus.spin_until(lambda: len(deep) == 5, 'the deep subscription')
    assert deep == [0, 1, 2, 3, 4]
    assert shallow == [2, 3, 4]


@pytest.mark.ros
def test_deliveries_never_nest_and_timers_run_between_them(bus):
    rounds = 20 * BATCH * 10
    nesting = {'now': 0, 'deepest': 0, 'timer_during_chain': 0, 'done': 0}
    ping, pong = bus.publisher('/ping'), bus.publisher('/pong')

    def answer(publisher):
        def callback(data):
            nesting['now'] += 1
            nesting['deepest'] = max(nesting['deepest'], nesting['now'])
            k = stamp_of(data)
            if k < rounds:
                publisher.publish(sample(k + 1))
            else:
                nesting['done'] = 1
            nesting['now'] -= 1
        return callback

    bus.subscription('/ping', answer(pong), 10)
    bus.subscription('/pong', answer(ping), 10)

    def tick():
        if not nesting['done']:
            nesting['timer_during_chain'] += 1
    bus.node.create_timer(0.001, tick)
    bus.bus.attach(bus.executor)
    ping.publish(sample(0))
    bus.spin_until(lambda: nesting['done'], 'the end of the chain', timeout=60.0)
    assert nesting['deepest'] == 1  # a publication in a callback never calls a callback
    assert nesting['timer_during_chain'] > 0  # the executor got the thread back in between
    assert bus.bus.delivered == rounds + 1


@pytest.mark.ros
def test_middleware_only_for_external_subscribers_who_get_every_sample_from_their_match(bus):
    topic = TOPICS['state']
    local = []
    publisher = bus.publisher(topic)  # first: the subscription never has a reader of its own
    bus.subscription(topic, lambda data: local.append(stamp_of(data)), 20_000)
    assert bus.bus.subscriptions[topic][0].reader is None
    bus.bus.attach(bus.executor)
    k = 0

    def publish(count):
        nonlocal k
        for _ in range(count):
            publisher.publish(sample(k))
            k += 1
            bus.executor.spin_once(timeout_sec=0.0)

    publish(200)
    bus.spin_until(lambda: len(local) == 200, 'the local deliveries')
    assert publisher.middleware_publications == 0  # no one outside: nothing published

    outside = rclpy.Context()  # another participant: as another process sees the topic
    rclpy.init(context=outside)
    try:
        external = ExternalReader(outside, topic)
        first = None
        while first is None:  # publish on until the publisher is matched to it
            before = publisher.middleware_publications
            publish(1)
            if publisher.middleware_publications > before:
                first = k - 1
            if k > 20_000:
                pytest.fail('the external reader never matched')
        publish(500)
        last = k - 1
        wait_until(lambda: external.received and external.received[-1] == last, 10.0,
                   'every sample outside')
        assert external.received == list(range(first, last + 1))  # every one from its match
        external.leave()
        bus.spin_until(lambda: publisher.publisher.get_subscription_count() == 0,
                       'the external reader to leave')
        published = publisher.middleware_publications
        publish(100)
        assert publisher.middleware_publications == published  # it left: no more copies
    finally:
        rclpy.try_shutdown(context=outside)
    bus.spin_until(lambda: len(local) == k, 'the local deliveries')
    assert local == list(range(k))  # the local subscriber: every sample, in order


class ExternalReader:
    """A raw reader in its own context, spun in a thread of its own."""

    def __init__(self, context, topic):
        self.received = []
        self.node = rclpy.create_node('intra_test_outside', context=context)
        self.subscription = self.node.create_subscription(
            JointState, topic, lambda data: self.received.append(stamp_of(data)),
            record_qos(True), raw=True)
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.node)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while not self.stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def leave(self):
        self.stop.set()
        self.thread.join(timeout=5.0)
        self.node.destroy_subscription(self.subscription)
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.mark.graph
@pytest.mark.slow
def test_composed_lockstep_publishes_only_what_is_subscribed_outside(tmp_path):
    scenario = load_scenario(ROOT / 'config' / 'paper' / 'adaptive_predictive_ramp.yaml')
    run = run_graph(scenario, lockstep=True, composed=True, log_dir=tmp_path)
    samples = round(scenario.reference.duration / scenario.sample_period)
    plant, reflector = run.timing['plant_simulator'], run.timing['force_reflector']
    # the observer takes the state, command, estimate and reference, not the forces
    assert plant[f'middleware_publications {TOPICS["force"]}'] == 0
    assert reflector[f'middleware_publications {TOPICS["feedback"]}'] == 0
    assert plant[f'middleware_publications {TOPICS["state"]}'] >= samples
    assert run.timing['controller'][f'middleware_publications {TOPICS["command"]}'] >= samples
    assert run.missing == {}
