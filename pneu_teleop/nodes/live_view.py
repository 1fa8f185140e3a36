"""
The ``live_view`` node: the running graph in Foxglove, through the Foxglove WebSocket protocol.

- Forwarding: the DESIGN topics, ``/diagnostics`` and ``/parameter_events`` are subscribed raw
  (:mod:`pneu_teleop.nodes.raw_intake`, the recorder's intake) and their CDR bytes go out
  unchanged on Foxglove channels with the ``ros2msg`` schema text the bags carry
  (:func:`pneu_teleop.bag.format.message_definition`), so a layout works on a bag and live.
- Decimation: at most ``view_rate.<role>`` messages per second of each topic go out (100 Hz
  for the 1 kHz topics, 0 = all; live-tunable), by receive time
  (:class:`pneu_teleop.core.live_view.Decimator`).
- Never slows the graph: it is its own process; its readers are BEST_EFFORT (a writer never
  waits for them or resends to them), drained every ``drain_period``; a slow client's backlog
  is the SDK's bounded queue (``message_backlog`` per client, the oldest dropped).
- Parameters and Services capabilities (:mod:`pneu_teleop.nodes.live_view_bridge`): requests
  go to the owning nodes' own services; the connection graph (nodes, topics, publishers,
  subscribers, services) every ``graph_period`` while a client follows it.
- Address: 127.0.0.1:8765 by default; another address needs TLS or ``insecure`` (start-up
  fails with one line otherwise).
"""

from diagnostic_msgs.msg import DiagnosticStatus
import foxglove
from foxglove import Channel, ConnectionGraph, Schema
from foxglove.websocket import Capability
from pneu_teleop.bag import format as bag_format
from pneu_teleop.core import parameters as param_table
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.live_view import Decimator
from pneu_teleop.core.node_configs import live_view_config
from pneu_teleop.interface.topics import PARAMETER_EVENTS, VIEWED_TOPICS
from pneu_teleop.nodes.lifecycle import run_nodes
from pneu_teleop.nodes.live_view_bridge import NodeBridge
from pneu_teleop.nodes.raw_intake import intake_node, RawIntake, topic_type
from pneu_teleop.nodes.teleop_node import TeleopNode
from rcl_interfaces.msg import ParameterEvent
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

# a viewer must never burden a writer: BEST_EFFORT (no acknowledgements, no resends); the
# queue holds 0.2 s at 1 kHz, more than a drain period; slow topics are RELIABLE
VIEW_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                      reliability=ReliabilityPolicy.BEST_EFFORT)
SLOW_TOPIC_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                            reliability=ReliabilityPolicy.RELIABLE)
SLOW_ROLES = ('diagnostics', 'parameter_events')
SERVER_NAME = 'pneu_teleop'


class _View:
    """One forwarded topic: its raw intake, its Foxglove channel and its decimator."""

    def __init__(self, role, intake, channel, rate):
        self.role = role
        self.intake = intake
        self.channel = channel
        self.decimator = Decimator(rate)
        self.sent = 0


def _read_pem(path, parameter):
    try:
        with open(path, 'rb') as stream:
            return stream.read()
    except OSError as error:
        raise ConfigError(f'live_view.{parameter}: {path}: {error.strerror}') from None


class LiveViewNode(TeleopNode):
    """
    Serve the graph to Foxglove.

    :param kwargs: passed to :class:`rclpy.node.Node`
    """

    NODE = param_table.LIVE_VIEW
    BUILDER = staticmethod(live_view_config)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        config = self.config
        self.counters.update(received=0, forwarded=0)
        self.intake_node = intake_node(self)
        self.sdk_context = foxglove.Context()
        self.views = {}
        self.bridge = NodeBridge(self, config)
        self.server = self._start_server(config)
        self.bridge.server = self.server
        self._subscribe_all()
        self.create_timer(config.drain_period, self.on_drain, clock=self.steady)
        self.graph_timer = self.create_timer(config.graph_period, self.on_graph,
                                             clock=self.steady)
        scheme = 'wss' if config.tls_cert else 'ws'
        self.get_logger().info(f'Foxglove WebSocket server on {scheme}://{config.host}:'
                               f'{self.server.port} ({len(self.views)} topics)')

    def _start_server(self, config):
        tls = {}
        if config.tls_cert:
            tls = {'tls_cert': _read_pem(config.tls_cert, 'tls_cert'),
                   'tls_key': _read_pem(config.tls_key, 'tls_key')}
        try:
            return foxglove.start_server(
                name=SERVER_NAME, host=config.host, port=config.port,
                capabilities=[Capability.Parameters, Capability.Services,
                              Capability.ConnectionGraph],
                server_listener=self.bridge, supported_encodings=['cdr'],
                services=self.bridge.services(), context=self.sdk_context,
                message_backlog_size=config.message_backlog, **tls)
        except RuntimeError as error:
            raise ConfigError(f'live_view.port: cannot serve on {config.host}:{config.port}: '
                              f'{error}') from None

    def _subscribe_all(self):
        for role, topic in VIEWED_TOPICS.items():
            type_name = topic_type(self, topic)
            qos = SLOW_TOPIC_QOS if role in SLOW_ROLES else VIEW_QOS
            intake = RawIntake(self.intake_node, topic, type_name, qos)
            schema = Schema(name=type_name, encoding=bag_format.SCHEMA_ENCODING,
                            data=bag_format.message_definition(type_name).encode())
            channel = Channel(topic, schema=schema,
                              message_encoding=bag_format.MESSAGE_ENCODING,
                              context=self.sdk_context)
            self.views[topic] = _View(role, intake, channel, self.config.view_rates[role])

    # the loop ---------------------------------------------------------------------------
    def on_drain(self):
        """Take what the middleware holds and forward what each topic's rate lets through."""
        for view in self.views.values():
            batch = []
            view.intake.take_all(batch)
            if not batch:
                continue
            self.counters['received'] += len(batch)
            if view.intake.topic == PARAMETER_EVENTS:
                self._parameter_events(batch)
            has_sinks = view.channel.has_sinks()
            for receive_ns, _, data, _, _ in batch:
                if view.decimator.accept(receive_ns) and has_sinks:
                    view.channel.log(bytes(data), log_time=receive_ns)
                    view.sent += 1
                    self.counters['forwarded'] += 1

    def _parameter_events(self, batch):
        for item in batch:
            self.bridge.on_parameter_event(deserialize_message(item[2], ParameterEvent))

    def apply(self, config):
        """
        Take new rates (and graph period) between drains.

        :param config: the new :class:`~pneu_teleop.core.node_configs.LiveViewConfig`
        """
        for view in self.views.values():
            rate = config.view_rates[view.role]
            if view.decimator.period_ns != (round(1e9 / rate) if rate > 0 else 0):
                view.decimator.set_rate(rate)
        self.bridge.config = config
        # the period changed in place: a timer made anew at every change, the old one only
        # cancelled, stayed with the executor (eight of them, and rclpy warned)
        self.graph_timer.timer_period_ns = round(config.graph_period * 1e9)

    # the connection graph ---------------------------------------------------------------
    def on_graph(self):
        """Publish nodes, topics, publishers, subscribers and services while followed."""
        if self.bridge.graph_subscribed:
            self.server.publish_connection_graph(self.connection_graph())

    def connection_graph(self):
        """
        Build the connection graph of the ROS graph as discovery sees it.

        :returns: the :class:`foxglove.ConnectionGraph`
        """
        graph = ConnectionGraph()
        for topic, _ in self.get_topic_names_and_types():
            graph.set_published_topic(topic, sorted(
                _full_name(i) for i in self.get_publishers_info_by_topic(topic)))
            graph.set_subscribed_topic(topic, sorted(
                _full_name(i) for i in self.get_subscriptions_info_by_topic(topic)))
        providers = {}
        for name, namespace in self.get_node_names_and_namespaces():
            full = _join(namespace, name)
            try:
                services = self.get_service_names_and_types_by_node(name, namespace)
            except RuntimeError:
                continue  # a node that left since it was listed
            for service, _ in services:
                providers.setdefault(service, []).append(full)
        for service, nodes in providers.items():
            graph.set_advertised_service(service, sorted(nodes))
        return graph

    # diagnostics and shutdown -----------------------------------------------------------
    def diagnostic_values(self):
        """
        Return the forwarding counters, per topic and in total.

        :returns: a dict of name -> value
        """
        values = dict(self.counters)
        values['port'] = self.server.port
        for topic, view in self.views.items():
            values[f'sent {topic}'] = view.sent
        return values

    def diagnostic_level(self):
        """
        Return OK with the address served.

        :returns: (level byte, message)
        """
        return DiagnosticStatus.OK, f'serving {self.config.host}:{self.server.port}'

    def on_shutdown(self):
        """Stop the server (clients see the connection close)."""
        self.server.stop()

    def destroy_node(self):
        """Destroy the intake and calls nodes (no executor knows them), then this one."""
        self.views.clear()
        self.intake_node.destroy_node()
        self.bridge.destroy()
        return super().destroy_node()


def _join(namespace, name):
    return f'{namespace.rstrip("/")}/{name}'


def _full_name(info):
    return _join(info.node_namespace, info.node_name)


def main(args=None):
    """
    Run the live view: ``ros2 run pneu_teleop live_view``.

    :param args: command-line arguments
    :returns: the exit code
    """
    return run_nodes([LiveViewNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
