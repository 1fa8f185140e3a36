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
