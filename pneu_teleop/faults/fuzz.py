"""
Malformed input for the fault campaign: messages drawn by ``hypothesis``, and their publisher.

Every message here is one no node may use. ``hypothesis`` draws *recipes* (a topic, a
category and its numbers); :func:`render` turns one into bytes at the moment it is sent, so
stamps can be placed relative to the live graph (the newest state seen). The categories:

- ``random_bytes``, ``truncated`` (a well-formed message cut short);
- ``non_finite`` (NaN, +-Inf) and ``huge`` (+-1e308) in a value a node reads, the stamp
  current: the fast CDR layout, as the graph's own messages;
- ``empty_arrays``, ``mismatched_arrays``, ``wrong_joint`` (states and windows), and
  windows of ``no_points`` and ``too_many_points`` (10,000);
- ``far_past``, ``far_future`` (10 s to 11 days away), ``duplicate`` (the stamp of a sample
  2 to 50 periods old, already delivered, in random order): with *large but physical*
  values (0.5 to 100 m, 100 to 1e5 N or Pa), outside what the campaign's graph ever
  commands or measures, so a message that was used shows (a command at its limit, an
  effort outside the limits, a force at the reflector's limit).

``python -m pneu_teleop.faults.fuzz --rate 2000 --duration 10 --out sent.json`` publishes
them (round robin over the topics the nodes subscribe to, ``rate`` messages per second in
all) and writes what it sent: counts per topic and category, and the SHA-1 of every message
(so the campaign leaves them out of the bag's checks).
"""

import argparse
import hashlib
import json
import math
import os
import random
import struct
import sys
import time

from hypothesis import given, HealthCheck, Phase, settings, strategies as st
from pneu_teleop.interface.topics import TOPICS
from pneu_teleop.interface.wire import PressureCodec, StateCodec, WindowCodec, WrenchCodec

T_NS = 1_000_000
# The shortest message sent is one byte: a Fast DDS writer that publishes an empty payload
# delivers none of its later samples (seen here: a fresh publisher on the topic still
# delivers), so every message after it would be counted as sent and never arrive.
MIN_PAYLOAD = 1
POINTS = 21
# the topics some node subscribes to (controller, plant, reflector, master)
FUZZED = {'state': TOPICS['state'], 'reference': TOPICS['reference'],
          'command': TOPICS['command'], 'force': TOPICS['force'],
          'feedback': TOPICS['feedback']}
COMMON = ('random_bytes', 'truncated', 'non_finite', 'huge', 'far_past', 'far_future',
          'duplicate')
ARRAYS = ('empty_arrays', 'mismatched_arrays', 'wrong_joint')
CATEGORIES = {'state': COMMON + ARRAYS,
              'reference': COMMON + ARRAYS + ('no_points', 'too_many_points'),
              'command': COMMON, 'force': COMMON, 'feedback': COMMON}
POISON = (math.nan, math.inf, -math.inf)
PAIRS = tuple((topic, category) for topic in sorted(CATEGORIES)
              for category in CATEGORIES[topic])


def recipe_strategy(pair):
    """
    Return the ``hypothesis`` strategy of the recipes of one (topic, category).

    :param pair: an entry of :data:`PAIRS`
    :returns: a strategy of dicts of plain numbers
    """
    return st.fixed_dictionaries({
        'topic': st.just(pair[0]),
        'category': st.just(pair[1]),
        'data': st.binary(max_size=300),
        'cut': st.floats(0.0, 1.0, exclude_max=True),
        'index': st.integers(0, 3 * POINTS - 1),
        'large': st.floats(0.5, 100.0) | st.floats(100.0, 1e5),
        'sign': st.sampled_from((1.0, -1.0)),
        'away_s': st.floats(10.0, 1e6),
        'back': st.integers(2, 50),
    })


def draw_recipes(per_pair, seed=0):
    """
    Draw recipes with ``hypothesis``, the same number of every (topic, category), interleaved.

    Generation only (nothing to shrink, no database), derandomized: a campaign is repeatable.

    :param per_pair: how many of each
    :param seed: unused by hypothesis's derandomized draw; shuffles the interleaving
    :returns: a list of recipes
    """
    drawn = {pair: [] for pair in PAIRS}
    for pair in PAIRS:
        @settings(max_examples=per_pair, database=None, phases=[Phase.generate],
                  deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
        @given(recipe_strategy(pair))
        def collect(recipe):
            drawn[recipe['topic'], recipe['category']].append(recipe)
        collect()
    ordered = [recipes[i] for i in range(per_pair) for recipes in drawn.values()
               if i < len(recipes)]
    random.Random(seed).shuffle(ordered)
    return ordered


def render(recipe, now_ns, newest_ns):
    """
    Turn a recipe into the bytes to publish.

    :param recipe: from :func:`draw_recipes`
    :param now_ns: this machine's clock (ns)
    :param newest_ns: the stamp of the newest state seen (ns; ``now_ns`` before one)
    :returns: the serialized message
    """
    topic, category = recipe['topic'], recipe['category']
    if category == 'random_bytes':
        return bytes(recipe['data']) or bytes(MIN_PAYLOAD)
    large = recipe['large'] * recipe['sign']
    stamp = {'far_past': now_ns - round(recipe['away_s'] * 1e9),
             'far_future': now_ns + round(recipe['away_s'] * 1e9),
             'duplicate': newest_ns - recipe['back'] * T_NS}.get(category, newest_ns)
    if category in ARRAYS or category in ('no_points', 'too_many_points'):
        return _odd_message(topic, category, stamp, large)
    values = _values(topic, large)
    if category in ('non_finite', 'huge'):
        poison = POISON[recipe['index'] % len(POISON)] if category == 'non_finite' else \
            math.copysign(1e308, recipe['sign'])
        used = _used_values(topic, values)
        used[recipe['index'] % len(used)] = poison
        values = _with_used(topic, values, used)
    data = _encode(topic, stamp, values)
    if category == 'truncated':
        return data[:max(MIN_PAYLOAD, int(len(data) * recipe['cut']))]
    return data


def _values(topic, large):
    if topic == 'reference':
        return ([large] * POINTS, [0.0] * POINTS, [0.0] * POINTS)
    if topic == 'state':
        return (large, 0.0, 0.0)
    if topic == 'command':
        return (large, 0.0)
    return (large, 0.0, 0.0, 0.0, 0.0, 0.0)


def _used_values(topic, values):
    """Return the values a node reads (a poison elsewhere would test nothing)."""
    if topic == 'reference':
        return list(values[0]) + list(values[1]) + list(values[2])
    if topic == 'state':
        return list(values[:2])
    return [values[0]]


def _with_used(topic, values, used):
    if topic == 'reference':
        return (used[:POINTS], used[POINTS:2 * POINTS], used[2 * POINTS:])
    return tuple(used) + tuple(values[len(used):])


def _encode(topic, stamp, values):
    if topic == 'reference':
        return WindowCodec(POINTS, T_NS).encode(stamp, *values)
    codec = {'state': StateCodec, 'command': PressureCodec}.get(topic, WrenchCodec)()
    return codec.encode(stamp, *values)


def _odd_message(topic, category, stamp, large):
    """Serialise a well-formed message of the wrong shape (rclpy: the slow path)."""
    from pneu_teleop.interface.stamps import set_stamp
    from rclpy.serialization import serialize_message
    if topic == 'state':
        from sensor_msgs.msg import JointState
        shapes = {'empty_arrays': {'name': ['insertion']},
                  'mismatched_arrays': {'name': ['insertion'], 'position': [large, large],
                                        'velocity': [0.0]},
                  'wrong_joint': {'name': ['elbow'], 'position': [large], 'velocity': [0.0],
                                  'effort': [0.0]}}
        message = JointState(**shapes[category])
    else:
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
        point = JointTrajectoryPoint(positions=[large], velocities=[0.0],
                                     accelerations=[0.0])
        names, points = ['insertion'], [point] * POINTS
        if category == 'empty_arrays':
            points = [JointTrajectoryPoint()] * POINTS
        elif category == 'mismatched_arrays':
            points = [JointTrajectoryPoint(positions=[large, large], velocities=[0.0])] * POINTS
        elif category == 'wrong_joint':
            names = ['elbow']
        elif category == 'no_points':
            points = []
        elif category == 'too_many_points':
            points = [point] * 10_000
        message = JointTrajectory(joint_names=names, points=points)
    set_stamp(message.header, stamp)
    return serialize_message(message)


MATCH_TIMEOUT_S = 20.0
SPIN_EVERY_S = 0.005
ODD = ARRAYS + ('no_points', 'too_many_points')


def restamp(data, stamp_ns):
    """
    Return a little-endian CDR message with another header stamp.

    Every fuzzed type starts with a ``std_msgs/Header``, whose ``builtin_interfaces/Time``
    follows the 4-byte encapsulation header: ``int32 sec``, ``uint32 nanosec``.

    :param data: the serialized message
    :param stamp_ns: the new stamp (ns)
    :returns: the bytes with the stamp replaced
    """
    sec, nanosec = divmod(stamp_ns, 10 ** 9)
    return bytes(data[:4]) + struct.pack('<iI', sec, nanosec) + bytes(data[12:])


class Renderer:
    """
    :func:`render`, with the slowly serialized messages of the wrong shape made once.

    A 10,000-point window takes rclpy milliseconds to serialize (tens under load): made
    once, before the timed run, and restamped, it costs what the other messages do.

    :param recipes: the recipes to make ahead, by index
    """

    def __init__(self, recipes=()):
        self.made = {index: render(recipe, 0, 0) for index, recipe in enumerate(recipes)
                     if recipe['category'] in ODD}

    def __call__(self, index, recipe, now_ns, newest_ns):
        """Render recipe number ``index`` as :func:`render` does."""
        if recipe['category'] not in ODD:
            return render(recipe, now_ns, newest_ns)
        if index not in self.made:
            self.made[index] = render(recipe, 0, 0)
        return restamp(self.made[index], newest_ns)


def publish(rate, duration, out, seed=0):
    """
    Publish rendered recipes round robin at ``rate`` messages/s for ``duration`` s.

    It starts once every topic's subscribers are matched and a state has been seen, so
    every message counted as sent can reach a node (a message published before the match
    is lost, and would be counted as sent but never rejected).

    :param rate: messages per second, all topics together
    :param duration: seconds
    :param out: where to write what was sent (JSON)
    :param seed: the recipes' seed
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from pneu_teleop.nodes.qos import publish_qos
    from pneu_teleop.interface.wire import message_class
    from pneu_teleop.interface.topics import TOPIC_TYPES
    recipes = draw_recipes(40, seed)
    rclpy.init()
    node = rclpy.create_node('pneu_teleop_fuzzer')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    publishers = {key: node.create_publisher(message_class(TOPIC_TYPES[topic]), topic,
                                             publish_qos(False))
                  for key, topic in FUZZED.items()}
    newest = [None]
    state_codec = StateCodec()

    def on_state(data):
        decoded = state_codec.decode(data)
        if decoded is not None and (newest[0] is None or decoded[0] > newest[0]):
            newest[0] = decoded[0]
    node.create_subscription(message_class(TOPIC_TYPES[TOPICS['state']]), TOPICS['state'],
                             on_state, 10, raw=True)
    counts, digests = {}, set()
    renderer = Renderer(recipes)
    try:
        _wait_matched(executor, publishers, newest)
        start = time.monotonic()
        sent = 0
        spun = start
        while time.monotonic() - start < duration:
            due, now = start + sent / rate, time.monotonic()
            if now < due or now - spun > SPIN_EVERY_S:
                # take the states that came (the newest stamp), waiting out the time to the
                # next message; behind time, only every SPIN_EVERY_S (a spin costs ms here)
                executor.spin_once(timeout_sec=max(0.0, due - now))
                spun = time.monotonic()
                continue
            recipe = recipes[sent % len(recipes)]
            data = renderer(sent % len(recipes), recipe, time.time_ns(), newest[0])
            publishers[recipe['topic']].publish(data)
            # Fast DDS pads a serialized payload to a multiple of 4 bytes on the way: the
            # recorder stores the padded bytes
            digests.add(hashlib.sha1(data).hexdigest())
            digests.add(hashlib.sha1(bytes(data) + bytes(-len(data) % 4)).hexdigest())
            key = f"{recipe['topic']}/{recipe['category']}"
            counts[key] = counts.get(key, 0) + 1
            sent += 1
        elapsed = time.monotonic() - start
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    with open(out, 'w', encoding='utf-8') as stream:
        json.dump({'counts': counts, 'sent': sum(counts.values()), 'elapsed_s': elapsed,
                   'sha1': sorted(digests)}, stream)


def _wait_matched(executor, publishers, newest):
    """Spin until every publisher has a subscriber and a state arrived, or fail."""
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while not (newest[0] is not None and
               all(p.get_subscription_count() > 0 for p in publishers.values())):
        if time.monotonic() > deadline:
            unmatched = [p.topic_name for p in publishers.values()
                         if p.get_subscription_count() == 0]
            raise TimeoutError(f'fuzz: after {MATCH_TIMEOUT_S:.0f} s, no subscriber on '
                               f'{unmatched or "none"}, state seen: {newest[0] is not None}')
        executor.spin_once(timeout_sec=0.01)


def main(argv=None):
    """Run the fuzzer (``python -m pneu_teleop.faults.fuzz``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--rate', type=float, default=2000.0)
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--out', required=True)
    parser.add_argument('--priority', type=int, default=0,
                        help='SCHED_FIFO priority (0: normal scheduling), below the nodes, '
                        'so that the rate holds on a graph that keeps the cores busy')
    args = parser.parse_args(argv)
    if args.priority:
        try:  # before rclpy starts its threads: they inherit the policy
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
        except PermissionError:
            print(f'fuzz: SCHED_FIFO {args.priority} not permitted; normal scheduling',
                  file=sys.stderr)
    publish(args.rate, args.duration, args.out, args.seed)
    return 0


if __name__ == '__main__':
    sys.exit(main())
