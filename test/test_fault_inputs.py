"""
Malformed input, judged where it lands: the stamp rule, the magnitude rule, each node's intake.

- :class:`~pneu_teleop.core.sample_grid.StampGate` and
  :func:`~pneu_teleop.core.sample_grid.physical` against hand-made stamps and values.
- Every message :mod:`pneu_teleop.faults.fuzz` can draw (``hypothesis``), fed as bytes into
  the production callback of the node that subscribes to its topic (a running controller,
  plant, reflector and master): each is counted exactly once, and none changes what the node
  holds or publishes.
"""

import math

from hypothesis import given, HealthCheck, settings
from pneu_teleop.core.sample_grid import MAX_MAGNITUDE, physical, StampGate, window_due
from pneu_teleop.faults.fuzz import (draw_recipes, MIN_PAYLOAD, ODD, PAIRS, recipe_strategy,
                                     render, Renderer, restamp)
from pneu_teleop.interface.wire import PressureCodec, StateCodec, WindowCodec, WrenchCodec
import pytest

T_NS = 1_000_000
BASE_NS = 1_700_000_000 * 10 ** 9  # a wall-clock epoch, as the plant stamps in real time


class FakeClock:
    """Monotonic seconds that move only when told."""

    def __init__(self):
        self.now = 50.0

    def __call__(self):
        return self.now


def test_physical_bounds_finite_values_by_the_magnitude():
    assert physical(0.0, -MAX_MAGNITUDE, MAX_MAGNITUDE)
    assert not physical(1e308) and not physical(-1e7) and not physical(math.nan)
    assert not physical(0.0, math.inf)


def test_stamp_gate_refuses_going_back_and_running_ahead_of_time():
    clock = FakeClock()
    gate = StampGate(clock, strict=True, slack_s=1.0)
    assert gate.admit(BASE_NS) == ''             # the first stamp: nothing to judge it by
    assert gate.admit(BASE_NS) == 'out_of_order'  # strict: a duplicate
    assert gate.admit(BASE_NS - T_NS) == 'out_of_order'
    # 0 s elapsed: 1 s of look-ahead at most (the slack)
    assert gate.admit(BASE_NS + 10 ** 9 + 1) == 'ahead_of_time'
    assert gate.admit(BASE_NS + 10 ** 9) == ''
    clock.now += 2.0  # a stall of the publisher: its stamps jump as the clock did
    assert gate.admit(BASE_NS + 4 * 10 ** 9) == ''
    assert gate.admit(BASE_NS + 4 * 10 ** 9 + T_NS) == ''
    lenient = StampGate(clock, strict=False)
    assert lenient.admit(5) == '' and lenient.admit(5) == '' and lenient.admit(4) != ''


def test_a_master_tick_publishes_each_window_once_and_counts_the_skipped():
    # T = 1 ms; a tick at elapsed e serves k = floor((e + T/4) / T) and publishes window k + 1
    assert window_due(0, T_NS, 0) == (1, 0)            # the first tick after window 0
    assert window_due(1_000_000, T_NS, 1) == (2, 0)    # on time
    # 0.26 T before sample 2 a tick still serves sample 1, whose window (2) is out
    assert window_due(1_740_000, T_NS, 2) == (None, 0)
    # sample 2's tick, 0.8 T late, finds sample 3 due: window 4, and window 3 is skipped;
    # sample 3's own tick, on time, finds window 4 out already
    assert window_due(2_800_000, T_NS, 2) == (4, 1)
    assert window_due(3_000_000, T_NS, 4) == (None, 0)
    assert window_due(4_000_000, T_NS, 4) == (5, 0)
    assert window_due(9_000_000, T_NS, 5) == (10, 4)   # a 5 ms stall: windows 6..9 skipped
    assert window_due(0, T_NS, -1) == (1, 0)           # nothing published yet: nothing skipped


@pytest.fixture(scope='module')
def running_nodes():
    """Yield a controller, plant, reflector and master in one context, past start-up."""
    import rclpy
    from pneu_teleop.nodes.controller import ControllerNode
    from pneu_teleop.nodes.force_reflector import ForceReflectorNode
    from pneu_teleop.nodes.master_reference import MasterReferenceNode
    from pneu_teleop.nodes.plant_simulator import PlantSimulatorNode
    from rclpy.parameter import Parameter
    context = rclpy.Context()
    rclpy.init(context=context)
    limits = [Parameter('pressure_min', value=-50.0), Parameter('pressure_max', value=50.0)]
    nodes = {'controller': ControllerNode(context=context, parameter_overrides=limits),
             'plant': PlantSimulatorNode(context=context),
             'reflector': ForceReflectorNode(context=context),
             'master': MasterReferenceNode(context=context)}
    newest = BASE_NS + 100 * T_NS
    controller = nodes['controller']
    # the stamp gates on a frozen clock: "ahead of time" must not depend on how long a
    # loaded machine takes to run these tests
    for gate in (controller.state_gate, controller.window_gate, nodes['reflector'].input_gate,
                 nodes['master'].feedback_gate):
        gate.clock = FakeClock()
    windows, states = WindowCodec(21, T_NS), StateCodec()
    for k in range(101):
        stamp = BASE_NS + k * T_NS
        controller.on_reference_bytes(windows.encode(stamp, [0.01] * 21, [0.0] * 21,
                                                     [0.0] * 21))
        controller.on_state_bytes(states.encode(stamp, 0.0, 0.0, 0.0))
        nodes['reflector'].on_input_bytes(WrenchCodec().encode(stamp, 2.0, 0, 0, 0, 0, 0))
        nodes['master'].on_feedback_bytes(WrenchCodec().encode(stamp, 2.0, 0, 0, 0, 0, 0))
    plant = nodes['plant']
    plant.started, plant.epoch_ns, plant.k = True, BASE_NS, 100
    for k in range(101):
        plant.on_command_bytes(PressureCodec().encode(BASE_NS + k * T_NS, 1.0, 0.0))
    assert controller.supervisor.last_answer[0] == newest
    yield nodes, newest
    for node in nodes.values():
        node.destroy_node()
    rclpy.try_shutdown(context=context)


REJECTIONS = {
    'controller': ('rejected_inputs',),  # the node's decoding and gate, and the supervisor's
    'plant': ('rejected_inputs', 'unmatched_commands', 'duplicate_commands',
              'overridden_commands'),
    'reflector': ('rejected_inputs',),
    'master': ('rejected_inputs',),
}
SUBSCRIBER = {'state': 'controller', 'reference': 'controller', 'command': 'plant',
              'force': 'reflector', 'feedback': 'master'}


def _rejections(nodes, name):
    node = nodes[name]
    values = node.diagnostic_values()
    return sum(values[key] for key in REJECTIONS[name])


def _held(nodes):
    """Return what the nodes hold: a fuzz message that was used would change it."""
    controller, plant = nodes['controller'], nodes['plant']
    supervisor = controller.supervisor
    return (supervisor.last_answer, supervisor.references.newest()[0],
            supervisor.controller.d_hat, supervisor.pending_state,
            tuple(plant.line.get(k) for k in range(101)), plant.watchdog.last_command_time,
            nodes['reflector'].reflector.output, nodes['master'].feedback)


def test_the_campaign_draws_every_category_alike():
    recipes = draw_recipes(3)
    assert sorted((r['topic'], r['category']) for r in recipes) == sorted(PAIRS * 3)


def test_no_message_of_the_campaign_is_empty():
    # an empty payload stops the fuzzer's DDS writer for good: its later messages never arrive
    recipes = draw_recipes(40)
    assert any(not r['data'] for r in recipes if r['category'] == 'random_bytes')
    assert any(r['cut'] < 0.01 for r in recipes if r['category'] == 'truncated')
    assert min(len(render(r, BASE_NS, BASE_NS)) for r in recipes) == MIN_PAYLOAD


@pytest.mark.ros
@pytest.mark.parametrize('pair', PAIRS, ids='/'.join)
def test_every_malformed_message_is_counted_once_and_never_used(running_nodes, pair):
    @settings(max_examples=15, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(recipe=recipe_strategy(pair))
    def check(recipe):
        _feed_one(running_nodes, recipe)
    check()


def _feed_one(running_nodes, recipe):
    nodes, newest = running_nodes
    name = SUBSCRIBER[recipe['topic']]
    published = []
    controller = nodes['controller']
    controller._publish = lambda *args: published.append(args)
    nodes['reflector']._publish = lambda *args: published.append(args)
    before, held = _rejections(nodes, name), _held(nodes)
    data = render(recipe, newest, newest)
    callback = {'state': controller.on_state_bytes,
                'reference': controller.on_reference_bytes,
                'command': nodes['plant'].on_command_bytes,
                'force': nodes['reflector'].on_input_bytes,
                'feedback': nodes['master'].on_feedback_bytes}[recipe['topic']]
    callback(data)
    assert _rejections(nodes, name) == before + 1, recipe['category']
    assert _held(nodes) == held, recipe['category']
    assert published == [], recipe['category']


@pytest.mark.parametrize('category', ODD)
def test_a_restamped_message_is_the_message_rendered_at_that_stamp(category):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory
    topic = 'reference' if category in ('no_points', 'too_many_points') else 'state'
    kind = JointTrajectory if topic == 'reference' else JointState
    recipe = next(r for r in draw_recipes(1) if r['category'] == category and r['topic'] == topic)
    stamp = BASE_NS + 123_456_789
    # compared decoded: rclpy leaves the CDR alignment padding of long messages uninitialized
    expected = deserialize_message(render(recipe, BASE_NS, stamp), kind)
    assert expected.header.stamp.nanosec == 123_456_789
    assert deserialize_message(restamp(render(recipe, 0, 0), stamp), kind) == expected
    assert deserialize_message(Renderer()(0, recipe, BASE_NS, stamp), kind) == expected
