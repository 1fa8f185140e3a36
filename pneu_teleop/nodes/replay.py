"""
The ``replay`` node: republish a recorded bag on its topics, with its original timing.

Messages go out in receive (``log_time``) order, each when ``(log_time - first) / rate``
of steady time has passed since the start, as the serialized bytes that were recorded
(RELIABLE, VOLATILE, KEEP_LAST 3000, as the graph's writers). With ``clock: true`` it
publishes ``/clock`` every ``clock_period`` with the bag time (``first log_time`` plus the
elapsed replay time times ``rate``) for ``use_sim_time`` consumers. It starts once every
replayed topic has ``wait_for_subscribers`` matched subscribers and ``start_delay`` has
passed, and ends the process at the end of the bag (unless ``loop``).

Replaying ``/master/reference`` and ``/slave/joint_states`` of a lockstep bag into a
``controller`` with ``lockstep: true`` re-runs the controller against the recorded states;
it answers each with the same command as in the run, bit for bit (``test_bag.py``).
"""

from pneu_teleop.bag import format as bag_format
from pneu_teleop.bag.reader import open_bag
from pneu_teleop.core import parameters as param_table
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.node_configs import replay_config
from pneu_teleop.interface.stamps import NS_PER_S
from pneu_teleop.interface.wire import message_class
from pneu_teleop.nodes.lifecycle import run_nodes
from pneu_teleop.nodes.qos import LOCKSTEP_QOS
from pneu_teleop.nodes.teleop_node import TeleopNode
from rosgraph_msgs.msg import Clock

TICK = 0.001
SKIPPED = ('/parameter_events', '/clock')


class ReplayNode(TeleopNode):
    """
    Republish a bag.

    :param kwargs: passed to :class:`rclpy.node.Node`
    """

    NODE = param_table.REPLAY
    BUILDER = staticmethod(replay_config)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        config = self.config
        try:
            self.bag = open_bag(config.bag)
        except bag_format.BagError as error:
            raise ConfigError(f'replay.bag: {error}') from None
        topics = list(config.topics) or [t for t in self.bag.topics if t not in SKIPPED]
        unknown = [t for t in topics if t not in self.bag.topics]
        if unknown:
            raise ConfigError(f'replay.topics: {unknown} are not in {config.bag} (it has '
                              f'{sorted(self.bag.topics)})')
        self.topics = topics
        self.publishers_by_topic = {
            topic: self.create_publisher(message_class(self.bag.topics[topic]), topic,
                                         LOCKSTEP_QOS)
            for topic in topics}
        self.clock_pub = self.create_publisher(Clock, '/clock', 10) if config.clock else None
        self.counters.update(published=0, loops=0)
        self.started = None
        self.ready_since = None
        self.finished = False
        self.first_log_time = None
        self.bag_time = None
        self.anchor = None  # (bag time, steady time) the replay clock runs from
        self._restart()
        self.create_timer(TICK, self.on_tick, clock=self.steady)
        if self.clock_pub is not None:
            self.create_timer(config.clock_period, self.on_clock, clock=self.steady)
        self.get_logger().info(f'replaying {len(topics)} topics of {config.bag} at '
                               f'{config.rate:g}x')

    def _restart(self):
        self.messages = self.bag.messages(self.topics)
        self.pending = next(self.messages, None)
        if self.pending is not None and self.first_log_time is None:
            self.first_log_time = self.pending.log_time
        self.started = None

    def apply(self, config):
        """
        Take a new rate at once: the replay clock continues from where it is.

        :param config: the new configuration
        """
        if self.bag_time is not None:
            self.anchor = (self.bag_time, self.monotonic())
        self.config = config

    def _ready(self):
        wanted = self.config.wait_for_subscribers
        matched = all(pub.get_subscription_count() >= wanted
                      for pub in self.publishers_by_topic.values())
        now = self.monotonic()
        self.ready_since = (self.ready_since or now) if matched else None
        return matched and now - self.ready_since >= self.config.start_delay

    def on_tick(self):
        """Publish every message that is due."""
        if self.finished:
            return
        if self.started is None:
            if not self._ready():
                return
            self.started = self.monotonic()
        if self.anchor is None:
            self.anchor = (self.first_log_time, self.started)
        due = self.anchor[0] + (self.monotonic() - self.anchor[1]) * self.config.rate * 1e9
        self.bag_time = int(due)
        while self.pending is not None and self.pending.log_time <= due:
            self.publishers_by_topic[self.pending.topic].publish(self.pending.data)
            self.counters['published'] += 1
            self.pending = next(self.messages, None)
        if self.pending is None:
            if self.config.loop:
                self.counters['loops'] += 1
                self._restart()
                self.started = self.monotonic()
                self.anchor = None
            else:
                self.finished = True
                self.get_logger().info(f'replay finished: {self.counters["published"]} '
                                       f'messages')
                if self.stop_request is not None and not self.stop_request.done():
                    self.stop_request.set_result('finished')

    def on_clock(self):
        """Publish the bag time on /clock."""
        if self.bag_time is None:
            return
        message = Clock()
        message.clock.sec, message.clock.nanosec = divmod(self.bag_time, NS_PER_S)
        self.clock_pub.publish(message)

    def diagnostic_values(self):
        """
        Return what has been replayed.

        :returns: a dict of name -> value
        """
        values = dict(self.counters)
        values['bag'] = self.config.bag
        values['finished'] = self.finished
        return values


def main(args=None):
    """
    Run the replay node: ``ros2 run pneu_teleop replay --ros-args -p bag:=DIR``.

    :param args: command-line arguments
    :returns: the exit code
    """
    return run_nodes([ReplayNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
