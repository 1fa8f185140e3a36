"""
The ``force_reflector`` node: haptic feedback for the operator.

It takes the measured interaction force (``/slave/force``, ``source: sensor``) or the
controller's disturbance estimate (``/controller/disturbance_estimate``, ``source:
estimate``: sensorless feedback), passes each sample through
:class:`~pneu_teleop.core.reflector.ForceReflector` (scaling, first-order low-pass,
saturation, rate limit) and publishes ``/master/force_feedback`` with the input's stamp.

A watchdog at 100 Hz (steady clock) fades the output to zero through the same filter and rate
limit when the input is older than ``timeout``. Malformed or non-finite inputs are dropped
and counted. On shutdown it publishes zero force.
"""

from geometry_msgs.msg import WrenchStamped
from pneu_teleop.core import parameters as param_table
from pneu_teleop.core.loop_stats import LoopStats
from pneu_teleop.core.node_configs import reflector_config
from pneu_teleop.core.reflector import ForceReflector
from pneu_teleop.core.sample_grid import finite
from pneu_teleop.interface.topics import TOPICS
from pneu_teleop.interface.wire import WrenchCodec
from pneu_teleop.nodes.lifecycle import run_nodes
from pneu_teleop.nodes.qos import input_qos, publish_qos
from pneu_teleop.nodes.teleop_node import TeleopNode

WATCHDOG_PERIOD = 0.01


class ForceReflectorNode(TeleopNode):
    """
    Scale, filter and limit the interaction force for the master.

    :param kwargs: passed to :class:`rclpy.node.Node`
    """

    NODE = param_table.REFLECTOR
    BUILDER = staticmethod(reflector_config)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.reflector = ForceReflector(self.config)
        self.loop = LoopStats(self.period, self.run.stats_window)
        self.last_input_time = None
        self.fading = False
        self.wrench_codec = WrenchCodec()
        self.feedback_pub = self.create_publisher(WrenchStamped, TOPICS['feedback'],
                                                  publish_qos(self.run.lockstep))
        self.input = None
        self.input_gate = None
        self._subscribe(self.config.source)
        self.create_timer(WATCHDOG_PERIOD, self.on_watchdog, clock=self.steady)

    def _subscribe(self, source):
        # only the selected source: deserialising both topics would double the cost
        if self.input is not None:
            self.destroy_subscription(self.input)
        self.input_gate = self.stamp_gate()  # a new stream: its stamps start afresh
        topic = TOPICS['force'] if source == 'sensor' else TOPICS['estimate']
        self.input = self.create_subscription(WrenchStamped, topic, self.on_input_bytes,
                                              input_qos(self.run.lockstep), raw=True)

    def apply(self, config):
        """
        Take new settings; the filter state carries over, a new source is subscribed.

        :param config: the new configuration
        """
        if config.source != self.reflector.config.source:
            self._subscribe(config.source)
        self.reflector.configure(config)

    def on_input_bytes(self, data):
        """
        Reflect one serialized sample of the subscribed source.

        :param data: CDR bytes of a ``geometry_msgs/WrenchStamped``
        """
        decoded = self.decode(self.wrench_codec, data)
        if decoded is not None and self.admit(self.input_gate, decoded[0], *decoded[1:]):
            self.reflect(decoded[0], decoded[1])

    def reflect(self, stamp, force):
        """
        Reflect one sample.

        :param stamp: the input's stamp (ns), given to the output
        :param force: the input force (N)
        """
        if not finite(force):
            self.counters['rejected_inputs'] += 1
            return
        self.last_input_time = self.monotonic()
        self.fading = False
        self._publish(stamp, self.reflector.step(force, self.period))
        self.loop.tick(self.last_input_time)

    def on_watchdog(self):
        """Fade to zero while the input is stale."""
        if self.last_input_time is None:
            return
        if self.monotonic() - self.last_input_time <= self.config.timeout:
            return
        if not self.fading:
            self.fading = True
            self.counters['stale_events'] += 1
        if self.reflector.output != 0.0 or self.reflector.filtered != 0.0:
            self._publish(self.get_clock().now().nanoseconds,
                          self.reflector.step(None, WATCHDOG_PERIOD))
            if abs(self.reflector.output) < 1e-9:
                self.reflector.reset()

    def _publish(self, stamp, force):
        self.feedback_pub.publish(self.wrench_codec.encode(stamp, force, 0.0, 0.0, 0.0, 0.0, 0.0))

    def on_shutdown(self):
        """Leave the operator with zero force."""
        self._publish(self.get_clock().now().nanoseconds, 0.0)

    def diagnostic_values(self):
        """
        Return the reflector's figures.

        :returns: counters, loop statistics and the output
        """
        values = dict(self.counters)
        values.update(self.loop.summary())
        values.update(output_n=self.reflector.output, fading=self.fading,
                      source=self.config.source)
        return values


def main(args=None):
    """Run the force reflector node (``ros2 run pneu_teleop force_reflector``)."""
    return run_nodes([ForceReflectorNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
