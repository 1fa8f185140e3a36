"""
The ``master_reference`` node: the master unit.

It publishes ``/master/reference`` (``trajectory_msgs/JointTrajectory``, joint
``insertion``): ``points[i]`` is the reference at ``stamp + i T`` with ``time_from_start =
i T``. Scripted trajectories publish ``preview_steps + 1`` points; ``trajectory: device``
publishes one point.

- **Scripted, real time:** a 1 kHz timer on the steady clock. The trajectory starts with the
  slave: the node waits for the plant's first state, takes its stamp as t_0 (then stops
  listening), and stamps its windows on that sample grid. Each tick publishes the window one
  sample ahead (for t_{k+1}), so it is at the controller before the state it belongs to and
  the controller pairs them by stamp.
- **Scripted, lockstep:** driven by the plant's states (no timer, no /clock): on x(t_k) the
  node publishes the window for t_{k+1} (and, at the start, for t_k). A repeated state gets
  the same windows again.
- **Device:** follows a master device's ``sensor_msgs/JointState`` on ``device_topic``
  through :class:`~pneu_teleop.core.reflector.DeviceMapping` (motion scaling, workspace
  limits, velocity limit); a stale, malformed or non-finite device sample is dropped and the
  reference holds.

``/master/force_feedback`` is received (its magnitude is reported on /diagnostics); in
device mode it is forwarded to ``device_force_topic``.
"""

import collections

from geometry_msgs.msg import WrenchStamped
from pneu_teleop.core import parameters as param_table
from pneu_teleop.core.loop_stats import LoopStats
from pneu_teleop.core.node_configs import reference_config
from pneu_teleop.core.reference import Reference
from pneu_teleop.core.reflector import DeviceMapping
from pneu_teleop.core.sample_grid import finite, sample_index, window_due
from pneu_teleop.interface.topics import JOINT, TOPICS
from pneu_teleop.interface.wire import StateCodec, WindowCodec, WrenchCodec
from pneu_teleop.nodes.lifecycle import run_nodes
from pneu_teleop.nodes.qos import CONTROL_QOS, input_qos, PUBLISH_QOS, publish_qos
from pneu_teleop.nodes.teleop_node import TeleopNode
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint


class MasterReferenceNode(TeleopNode):
    """
    The master: scripted trajectories with preview, or a live device.

    :param kwargs: passed to :class:`rclpy.node.Node`
    """

    NODE = param_table.MASTER
    BUILDER = staticmethod(reference_config)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.lockstep = self.run.lockstep
        self.device = self.config.trajectory == 'device'
        self.loop = LoopStats(self.period, self.run.stats_window)
        self.counters.update(feedback_messages=0)
        self.feedback_gate = self.stamp_gate()
        self.feedback = 0.0
        self.published_up_to = -1
        self.started_ns = None
        self.reference = None if self.device else Reference(self.config)
        points = 1 if self.device else self.config.preview_steps + 1
        if self.device:  # one point, as a message; scripted windows go out as packed CDR
            self.message = JointTrajectory(joint_names=[JOINT], points=[JointTrajectoryPoint(
                positions=[0.0], velocities=[0.0], accelerations=[0.0])])
        self.window_codec = WindowCodec(points, self.period_ns)
        self._forget_window()
        self.reference_pub = self.create_publisher(JointTrajectory, TOPICS['reference'],
                                                   publish_qos(self.lockstep))
        self.state_codec = StateCodec()
        self.wrench_codec = WrenchCodec()
        self.create_subscription(WrenchStamped, TOPICS['feedback'], self.on_feedback_bytes,
                                 input_qos(self.lockstep), raw=True)
        if self.device:
            self.mapping = DeviceMapping(self.config)
            self.device_position = None
            self.device_time = None
            self.device_force_pub = self.create_publisher(
                WrenchStamped, self.config.device.force_topic, PUBLISH_QOS)
            self.create_subscription(JointState, self.config.device.topic, self.on_device,
                                     CONTROL_QOS)
        self.first_state = None
        if self.lockstep and not self.device:
            self.create_subscription(JointState, TOPICS['state'], self.on_state_bytes,
                                     input_qos(True), raw=True)
        else:
            # with a device too (its points need no anchor): the plant's start gate then
            # counts the same readers of the state whatever drives the master
            self.first_state = self.create_subscription(
                JointState, TOPICS['state'], self.on_first_state_bytes, CONTROL_QOS, raw=True)
            self.create_timer(self.period, self.on_tick, clock=self.steady)

    def apply(self, config):
        """
        Take new trajectory or device settings from the next sample on.

        :param config: the new :class:`~pneu_teleop.core.node_configs.ReferenceConfig`
        """
        if self.device:
            self.mapping.configure(config)
        else:
            self.reference = Reference(config)
            self._forget_window()

    def _forget_window(self):
        self.window_columns = (collections.deque(), collections.deque(), collections.deque())
        self.window_first = 0

    def publish_window(self, k, stamp):
        """
        Publish the scripted window for sample k.

        :param k: sample index of the window's first point
        :param stamp: its stamp (ns)
        """
        columns = self._window_points(k)
        self.reference_pub.publish(self.window_codec.encode(stamp, *columns))
        self.published_up_to = k

    def _window_points(self, k):
        """
        Return the columns (x1D, x2D, x3D) of samples k .. k + preview_steps.

        Consecutive windows share all their points but one: the points already computed are
        kept (a sliding window), so each sample's reference is computed once, not
        preview_steps + 1 times. A window that does not follow on starts it afresh.
        """
        columns, first = self.window_columns, self.window_first
        if not first <= k <= first + len(columns[0]):
            for column in columns:
                column.clear()
            first = k
        for _ in range(k - first):
            for column in columns:
                column.popleft()
        at_sample = self.reference.at_sample
        for j in range(k + len(columns[0]), k + self.window_codec.points):
            for column, value in zip(columns, at_sample(j)):
                column.append(value)
        self.window_first = k
        return columns

    # scripted ---------------------------------------------------------------------------
    def on_state_bytes(self, data):
        """
        Lockstep: publish the window for the next sample when x(t_k) arrives.

        :param data: CDR bytes of the plant's ``sensor_msgs/JointState``
        """
        decoded = self.decode(self.state_codec, data)
        if decoded is None:
            return
        k = sample_index(decoded[0], self.period_ns)
        if k < 0:
            self.counters['rejected_inputs'] += 1
            return
        if k == 0 or self.published_up_to < k:
            self.publish_window(k, k * self.period_ns)
        self.publish_window(k + 1, (k + 1) * self.period_ns)
        self.loop.tick(self.monotonic())

    def on_first_state_bytes(self, data):
        """
        Real time: start the trajectory on the slave's sample clock, then stop listening.

        :param data: CDR bytes of the plant's first ``sensor_msgs/JointState``
        """
        decoded = self.state_codec.decode(data)
        if self.started_ns is not None or decoded is None:
            return
        epoch = decoded[0]
        lag = self.get_clock().now().nanoseconds - epoch
        self.epoch_ns = epoch
        self.started_ns = self.steady.now().nanoseconds - lag
        self.publish_window(0, epoch)
        self.destroy_subscription(self.first_state)

    def on_tick(self):
        """Real time: publish the window one sample ahead (scripted) or the device point."""
        if self.device:
            self._device_tick()
            return
        now_ns = self.steady.now().nanoseconds
        if self.started_ns is None:
            return  # waiting for the slave's first sample
        window, skipped = window_due(now_ns - self.started_ns, self.period_ns,
                                     self.published_up_to)
        if window is None:
            return  # a second tick for the same sample: its window is already out
        self.publish_window(window, self.epoch_ns + window * self.period_ns)
        self.loop.tick(now_ns * 1e-9, skipped=skipped)

    # device -----------------------------------------------------------------------------
    def on_device(self, message):
        """
        Take a master device sample.

        :param message: ``sensor_msgs/JointState`` of the device
        """
        joint = self.config.device.joint
        try:
            index = list(message.name).index(joint) if joint else 0
            position = message.position[index]
        except (ValueError, IndexError):
            self.counters['rejected_inputs'] += 1
            return
        if not finite(position):
            self.counters['rejected_inputs'] += 1
            return
        self.device_position = position
        self.device_time = self.monotonic()

    def _device_tick(self):
        fresh = self.device_time is not None and \
            self.monotonic() - self.device_time <= self.config.device.timeout
        if self.device_time is not None and not fresh:
            self.counters['stale_events'] += 1
        x1, x2, x3 = self.mapping.step(self.device_position if fresh else None)
        point = self.message.points[0]
        point.positions[0], point.velocities[0], point.accelerations[0] = x1, x2, x3
        self.message.header.stamp = self.get_clock().now().to_msg()
        self.reference_pub.publish(self.message)
        self.loop.tick(self.monotonic())

    # feedback ---------------------------------------------------------------------------
    def on_feedback_bytes(self, data):
        """
        Receive the serialized force to render; forward it as it is in device mode.

        :param data: CDR bytes of a ``geometry_msgs/WrenchStamped``
        """
        decoded = self.decode(self.wrench_codec, data)
        if decoded is None or not self.admit(self.feedback_gate, decoded[0], *decoded[1:]) \
                or not self._take_feedback(decoded[1]):
            return
        if self.device:
            self.device_force_pub.publish(data)

    def _take_feedback(self, force):
        if not finite(force):
            self.counters['rejected_inputs'] += 1
            return False
        self.feedback = force
        self.counters['feedback_messages'] += 1
        return True

    def diagnostic_values(self):
        """
        Return the master's figures.

        :returns: counters, loop statistics, the last feedback force
        """
        values = dict(self.counters)
        values.update(self.loop.summary())
        values.update(force_feedback_n=self.feedback, trajectory=self.config.trajectory)
        return values


def main(args=None):
    """Run the master reference node (``ros2 run pneu_teleop master_reference``)."""
    return run_nodes([MasterReferenceNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
