"""The hand-packed CDR of the control messages agrees with rclpy's serializer both ways."""

import math

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import WrenchStamped
from pneu_teleop.interface.wire import PressureCodec, StateCodec, WindowCodec, WrenchCodec
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import FluidPressure, JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

T_NS = 1_000_000


def window_message(points, stamp=(12, 345)):
    message = JointTrajectory(joint_names=['insertion'])
    message.header.stamp.sec, message.header.stamp.nanosec = stamp
    message.points = [JointTrajectoryPoint(positions=[0.001 * i], velocities=[0.5 + i],
                                           accelerations=[-1.0 * i],
                                           time_from_start=Duration(nanosec=i * T_NS))
                      for i in range(points)]
    return message


@pytest.mark.parametrize('points', [1, 2, 21, 101])
def test_window_encodes_what_rclpy_decodes_and_decodes_what_rclpy_encodes(points):
    codec = WindowCodec(points, T_NS)
    expected = window_message(points)
    data = codec.encode(12 * 10 ** 9 + 345, [p.positions[0] for p in expected.points],
                        [p.velocities[0] for p in expected.points],
                        [p.accelerations[0] for p in expected.points])
    assert deserialize_message(data, JointTrajectory) == expected
    stamp, x1, x2, x3 = WindowCodec(1, T_NS).decode(serialize_message(expected))
    assert stamp == 12 * 10 ** 9 + 345
    assert list(x1) == [p.positions[0] for p in expected.points]
    assert list(x3) == [p.accelerations[0] for p in expected.points]


def test_window_of_another_layout_or_garbage():
    message = window_message(3)
    message.points[1].velocities = []  # another layout: decoded by rclpy, x2D = 0
    assert WindowCodec(3, T_NS).decode(serialize_message(message))[2][1] == 0.0
    message.joint_names = ['elbow']
    assert WindowCodec(3, T_NS).decode(serialize_message(message)) is None
    assert WindowCodec(3, T_NS).decode(b'\x00\x01\x00\x00\x07') is None


def test_state_pressure_and_wrench_round_trips():
    state = JointState(name=['insertion'], position=[0.25], velocity=[-0.5], effort=[3.0])
    state.header.stamp.sec, state.header.stamp.nanosec = 5, 7
    data = StateCodec().encode(5 * 10 ** 9 + 7, 0.25, -0.5, 3.0)
    assert deserialize_message(data, JointState) == state
    assert StateCodec().decode(serialize_message(state)) == (5 * 10 ** 9 + 7, 0.25, -0.5, 3.0)
    pressure = FluidPressure(fluid_pressure=7.5)
    assert deserialize_message(PressureCodec().encode(0, 7.5, 0.0), FluidPressure) == pressure
    wrench = WrenchStamped()
    wrench.wrench.force.x = 1.5
    assert deserialize_message(WrenchCodec().encode(0, 1.5, 0, 0, 0, 0, 0),
                               WrenchStamped) == wrench
    assert WrenchCodec().decode(serialize_message(wrench)) == (0, 1.5, 0, 0, 0, 0, 0)


def test_state_with_other_joints_and_non_finite_values_pass_through_for_checking():
    state = JointState(name=['a', 'insertion'], position=[1.0, 2.0], velocity=[0.0, math.nan])
    decoded = StateCodec().decode(serialize_message(state))
    assert decoded[1] == 2.0 and math.isnan(decoded[2])  # the node rejects the nan
    assert StateCodec().decode(serialize_message(JointState(name=['other'], position=[1.0],
                                                            velocity=[0.0]))) is None


def test_the_standard_layouts_never_take_the_slow_path(monkeypatch):
    from pneu_teleop.interface import wire

    def slow_path(data, type_name):
        raise AssertionError(f'{type_name} decoded by rclpy')
    monkeypatch.setattr(wire, 'deserialize', slow_path)
    for points in (1, 2, 21, 1001):
        x1 = [0.5 * i for i in range(points)]
        decoded = WindowCodec(3, T_NS).decode(WindowCodec(points, T_NS).encode(7, x1, x1, x1))
        assert decoded[0] == 7 and list(decoded[1]) == x1
    assert StateCodec().decode(StateCodec().encode(9, 1.0, 2.0, 3.0)) == (9, 1.0, 2.0, 3.0)
    assert PressureCodec().decode(PressureCodec().encode(9, 4.0, 0.0)) == (9, 4.0, 0.0)
    assert WrenchCodec().decode(WrenchCodec().encode(9, 1, 2, 3, 4, 5, 6)) == \
        (9, 1, 2, 3, 4, 5, 6)


def test_window_layouts_are_derived_and_few_are_kept():
    from pneu_teleop.interface import wire
    # header 12 + frame_id 1, pad 3, names 4 + 4 + 10, pad 2, count 4: points start at 40
    assert wire._COUNT_OFFSET == 4 + 36
    # point 1 at 40: count 40-44, pad, x1D 48-56; 56-60, pad, 64-72; 72-76, pad, 80-88;
    # effort count 88-92, time_from_start 92-100. Point 2 at 100: count 100-104, x1D 104-112,
    # ..., time_from_start 148-156 (no padding needed before its doubles)
    assert wire.window_layout(1).size == 4 + 100
    assert wire.window_layout(2).size == 4 + 156
    assert wire.window_layout.cache_info().maxsize == 8
    too_long = WindowCodec(1, T_NS).decode(WindowCodec(wire.MAX_WINDOW_POINTS + 1, T_NS).encode(
        0, *[[0.0] * (wire.MAX_WINDOW_POINTS + 1)] * 3))
    assert too_long is None  # more points than any window has: not a window, on either path
    # the largest window, with one effort per point and 1 KiB of names, is read on the slow
    # path; one byte more is refused unread: 104 + 1000 * 56 + 1001 * 16 + 1024 bytes
    assert wire.MAX_WINDOW_BYTES == 104 + 1000 * 56 + 1001 * 16 + 1024
    largest = WindowCodec(wire.MAX_WINDOW_POINTS, T_NS)
    assert largest.decode(largest.encode(0, *[[0.0] * wire.MAX_WINDOW_POINTS] * 3)) is not None
    padded = largest.encode(0, *[[0.0] * wire.MAX_WINDOW_POINTS] * 3)
    assert WindowCodec(1, T_NS).decode(padded + bytes(wire.MAX_WINDOW_BYTES - len(padded))) \
        is not None
    assert WindowCodec(1, T_NS).decode(padded + bytes(wire.MAX_WINDOW_BYTES - len(padded) + 1)) \
        is None
