"""
The ``controller`` node: the slave controller of DESIGN section 1 around the core.

It computes when a state arrives (the lowest latency). What answers which state, the
staleness rules, the fault latch, enable and the safe command are
:class:`pneu_teleop.core.supervisor.Supervisor`'s (its docstring has the rules); this node
decodes the raw inputs (a malformed one, or one whose stamp goes back or runs ahead of time,
is dropped and counted as ``rejected_inputs``), hands
them to it, publishes the commands it returns (each with its state's stamp), times the loop,
logs a newly latched fault at ERROR and serves ``~/reset_fault`` (``std_srvs/Trigger``) and
``~/enable`` (``std_srvs/SetBool``). With ``delay_adaptation`` on, every computed command is
followed by the delay estimate on ``/controller/delay_estimate`` (``Vector3Stamped``: x the
estimate, y its confidence, z the N in use, with the state's stamp); changes of N are logged
(INFO), mismatches and stability advisories for a new N warned (WARN, also on
``/diagnostics``). The safe command also goes out at 200 Hz while a fault is
latched and no state arrives, and on shutdown. No command is ever non-finite or outside
``[pressure_min, pressure_max]``.
"""

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from pneu_teleop.core import parameters as param_table
from pneu_teleop.core.loop_stats import LoopStats
from pneu_teleop.core.node_configs import controller_config
from pneu_teleop.core.supervisor import (
    CONTROL, LATCHED, LOOP_REASONS, Supervisor, SupervisorSettings, WATCHDOG_PERIOD)
from pneu_teleop.interface.topics import DELAY_ESTIMATE, TOPICS
from pneu_teleop.interface.wire import (
    PressureCodec, StateCodec, Vector3Codec, WindowCodec, WrenchCodec)
from pneu_teleop.nodes.lifecycle import run_nodes
from pneu_teleop.nodes.qos import input_qos, publish_qos
from pneu_teleop.nodes.teleop_node import TeleopNode
from sensor_msgs.msg import FluidPressure, JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory


class ControllerNode(TeleopNode):
    """
    The adaptive-predictive slave controller.

    :param kwargs: passed to :class:`rclpy.node.Node`
    """

    NODE = param_table.CONTROLLER
    BUILDER = staticmethod(controller_config)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.lockstep = self.run.lockstep
        self.supervisor = Supervisor(self.config, self._settings(), self.monotonic,
                                     enabled=self.config.start_enabled)
        self.loop = LoopStats(self.period, self.run.stats_window)
        self.state_codec = StateCodec()
        # raw: decoded by WindowCodec, ten times faster than rclpy message objects
        self.window_codec = WindowCodec(max(self.config.delay_steps, self.config.delay_max)
                                        + 1, self.period_ns)
        self.pressure_codec = PressureCodec()
        self.wrench_codec = WrenchCodec()
        # real time: stamps move forward with time (a re-sent state gets its answer again)
        self.state_gate = self.stamp_gate(strict=False)
        self.window_gate = self.stamp_gate()
        self.delay_codec = Vector3Codec()
        writers = publish_qos(self.lockstep)
        self.command_pub = self.create_publisher(FluidPressure, TOPICS['command'], writers)
        self.estimate_pub = self.create_publisher(WrenchStamped, TOPICS['estimate'], writers)
        # always there (a recorder waits for a publisher on each of its topics); it carries
        # messages only while delay_adaptation is on
        self.delay_pub = self.create_publisher(Vector3Stamped, DELAY_ESTIMATE, writers)
        inputs = input_qos(self.lockstep)
        self.create_subscription(JointState, TOPICS['state'], self.on_state_bytes, inputs,
                                 raw=True)
        self.create_subscription(JointTrajectory, TOPICS['reference'], self.on_reference_bytes,
                                 inputs, raw=True)
        self.create_service(Trigger, '~/reset_fault', self.on_reset)
        self.create_service(SetBool, '~/enable', self.on_enable)
        self.create_timer(WATCHDOG_PERIOD, self.on_watchdog, clock=self.steady)

    def _settings(self):
        return SupervisorSettings.from_config(self.config, self.run, self.period_ns)

    def apply(self, config):
        """
        Hand a new configuration to the supervisor; the law's changes apply bumplessly.

        :param config: the new configuration
        """
        self.supervisor.configure(config, self._settings())

    # inputs -----------------------------------------------------------------------------
    def on_state_bytes(self, data):
        """
        Take a serialized state and publish the commands it brings.

        :param data: CDR bytes of a ``sensor_msgs/JointState``
        """
        decoded = self.decode(self.state_codec, data)
        if decoded is not None and self.admit(self.state_gate, decoded[0], *decoded[1:3]):
            started = self.monotonic()
            self._send(self.supervisor.on_state(decoded[0], decoded[1], decoded[2],
                                                decoded[3]), started)

    def on_reference_bytes(self, data):
        """
        Take a serialized reference window and publish the commands it brings.

        :param data: CDR bytes of a ``trajectory_msgs/JointTrajectory``
        """
        decoded = self.decode(self.window_codec, data)
        if decoded is not None and self.admit(self.window_gate, decoded[0], *decoded[1],
                                              *decoded[2], *decoded[3]):
            started = self.monotonic()
            self._send(self.supervisor.on_window(decoded[0], decoded[1:]), started)

    def on_watchdog(self):
        """Let the supervisor check input freshness; publish the safe command it returns."""
        self._send(self.supervisor.on_watchdog(), self.monotonic())

    def _send(self, commands, started):
        for answer in commands:
            if answer.reason == LATCHED:
                self.get_logger().error(
                    f'fault latched: {self.supervisor.fault}; commanding '
                    f'{self.supervisor.settings.safe_mode} until ~/reset_fault')
            self._publish(answer.stamp, answer.command, answer.estimate)
            if answer.reason == CONTROL:
                self._publish_delay(answer.stamp)
            if answer.reason in LOOP_REASONS:
                now = self.monotonic()
                # sim time has no latency to speak of (and reading the clock costs)
                latency = None if self.lockstep else \
                    (self.get_clock().now().nanoseconds - answer.stamp) * 1e-9
                self.loop.tick(now, duration=now - started, latency=latency)
                started = now  # the next answer's work starts here

    def _publish(self, stamp, command, estimate):
        self.command_pub.publish(self.pressure_codec.encode(stamp, command, 0.0))
        self.estimate_pub.publish(self.wrench_codec.encode(stamp, estimate, 0.0, 0.0, 0.0, 0.0,
                                                           0.0))

    def _publish_delay(self, stamp):
        controller = self.supervisor.controller
        adaptation = controller.adaptation
        if adaptation is None:
            return
        estimator = adaptation.estimator
        self.delay_pub.publish(self.delay_codec.encode(
            stamp, estimator.estimate, estimator.confidence, float(controller.delay_in_use)))
        if adaptation.events:
            # one call site per severity: rclpy refuses a severity change at one site
            for kind, message in adaptation.drain_events():
                if kind == 'change':
                    self.get_logger().info(message, throttle_duration_sec=1.0)
                else:
                    self.get_logger().warning(message, throttle_duration_sec=1.0)

    # safety -----------------------------------------------------------------------------
    def on_reset(self, request, response):
        """
        Clear a latched fault, if the inputs are fresh again.

        :param request: ``std_srvs/Trigger`` request
        :param response: ``std_srvs/Trigger`` response
        :returns: the response
        """
        was = self.supervisor.fault
        response.success, response.message = self.supervisor.reset()
        if was and response.success:
            self.get_logger().info(f'fault reset (was: {was})')
        return response

    def on_enable(self, request, response):
        """
        Enable motion (``data: true``) or command the safe pressure (``data: false``).

        :param request: ``std_srvs/SetBool`` request
        :param response: ``std_srvs/SetBool`` response
        :returns: the response
        """
        response.success, response.message = self.supervisor.set_enabled(request.data)
        self.get_logger().info(f'~/enable {request.data}: {response.message}')
        return response

    def on_shutdown(self):
        """Publish the safe command on the way out (``run_nodes`` waits for its delivery)."""
        answer = self.supervisor.shutdown_command()
        self._publish(answer.stamp, answer.command, answer.estimate)

    # diagnostics ------------------------------------------------------------------------
    def diagnostic_values(self):
        """
        Return the controller's figures.

        :returns: counters (the node's decoding and the supervisor's), loop statistics,
            mode and fault
        """
        values = dict(self.counters)
        for name, count in self.supervisor.counters.items():
            values[name] = values.get(name, 0) + count
        values.update(self.loop.summary())
        controller = self.supervisor.controller
        values.update(mode=self.config.mode, fault=self.supervisor.fault or 'none',
                      enabled=self.supervisor.enabled, d_hat=controller.d_hat,
                      delay_in_use=controller.delay_in_use,
                      delay_adaptation=self.config.delay_adaptation)
        adaptation = controller.adaptation
        if adaptation is not None:
            estimator = adaptation.estimator
            values.update(delay_estimate=estimator.estimate,
                          delay_confidence=estimator.confidence,
                          delay_holding=estimator.holding or 'tracking',
                          delay_changes=adaptation.changes,
                          delay_mismatch=adaptation.mismatch)
        return values

    def diagnostic_level(self):
        """
        Return ERROR while a fault is latched.

        :returns: (level, message)
        """
        if self.supervisor.fault:
            return DiagnosticStatus.ERROR, f'fault: {self.supervisor.fault}'
        if not self.supervisor.enabled:
            return DiagnosticStatus.OK, 'disabled: the safe pressure until ~/enable'
        adaptation = self.supervisor.controller.adaptation
        if adaptation is not None and adaptation.mismatch:
            return DiagnosticStatus.WARN, (
                f'delay estimate {adaptation.estimator.estimate:.1f} differs from N = '
                f'{self.supervisor.controller.delay_in_use} for more than '
                f'{self.config.delay_mismatch_time:g} s')
        return DiagnosticStatus.OK, f'{self.config.mode} running'


def main(args=None):
    """Run the controller node (``ros2 run pneu_teleop controller``)."""
    return run_nodes([ControllerNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
