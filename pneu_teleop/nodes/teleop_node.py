"""
The base of every pneu_teleop node.

Parameters from the table, validated at start-up and at every set, applied between cycles,
and the node's figures on ``/diagnostics``.

Nodes only convert messages and call :mod:`pneu_teleop.core`; nothing numerical lives here.
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from pneu_teleop.core import parameters as param_table
from pneu_teleop.core.config import resolve_values
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.node_configs import run_settings
from pneu_teleop.core.sample_grid import physical, StampGate
from pneu_teleop.interface.stamps import to_ns
from pneu_teleop.interface.topics import TOPICS
from pneu_teleop.nodes.intra_process import LocalSubscription
from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import (
    InvalidParameterTypeException, InvalidParameterValueException,
    ParameterUninitializedException)
from rclpy.node import Node

_KINDS = {
    param_table.DOUBLE: ParameterType.PARAMETER_DOUBLE,
    param_table.INTEGER: ParameterType.PARAMETER_INTEGER,
    param_table.BOOL: ParameterType.PARAMETER_BOOL,
    param_table.STRING: ParameterType.PARAMETER_STRING,
    param_table.DOUBLE_ARRAY: ParameterType.PARAMETER_DOUBLE_ARRAY,
    param_table.STRING_ARRAY: ParameterType.PARAMETER_STRING_ARRAY,
}


def descriptor(spec):
    """
    Build the ROS parameter descriptor of a table entry.

    :param spec: a :class:`~pneu_teleop.core.parameters.ParamSpec`
    :returns: the :class:`rcl_interfaces.msg.ParameterDescriptor`
    """
    unit = f' [{spec.unit}]' if spec.unit else ''
    rule = spec.range_text()
    result = ParameterDescriptor(
        name=spec.name, type=_KINDS[spec.kind], description=spec.description + unit,
        additional_constraints=rule, read_only=spec.read_only,
        # an empty list would be typed BYTE_ARRAY; the callback enforces the element type
        dynamic_typing=spec.kind in (param_table.DOUBLE_ARRAY, param_table.STRING_ARRAY))
    if spec.kind == param_table.DOUBLE and not (math.isinf(spec.low) and math.isinf(spec.high)):
        result.floating_point_range = [
            FloatingPointRange(from_value=spec.low, to_value=spec.high, step=0.0)]
    elif spec.kind == param_table.INTEGER and not (math.isinf(spec.low) and math.isinf(spec.high)):
        result.integer_range = [IntegerRange(
            from_value=int(spec.low) if math.isfinite(spec.low) else -2 ** 63,
            to_value=int(spec.high) if math.isfinite(spec.high) else 2 ** 63 - 1, step=1)]
    return result


class TeleopNode(Node):
    """
    A node whose parameters come from the table, validated at start-up and at every set.

    Subclasses set :attr:`NODE` and :attr:`BUILDER` (the core function that turns resolved
    values into the node's configuration, raising :class:`ConfigError`), and implement
    :meth:`apply` (take a new configuration, between cycles).

    The control topics (DESIGN 3) go through ``local_bus`` when one is given and
    ``intra_process`` is true (composed, single-threaded executor): see
    :mod:`pneu_teleop.nodes.intra_process`.

    :param local_bus: the process's :class:`~pneu_teleop.nodes.intra_process.LocalBus`, or
        ``None`` (one node per process)
    :param kwargs: passed to :class:`rclpy.node.Node` (context, parameter_overrides, ...)
    """

    NODE = ''
    BUILDER = None

    def __init__(self, local_bus=None, **kwargs):
        self.bus = None  # until the parameters say whether it is used
        self.local_publishers = []
        super().__init__(self.NODE, **kwargs)
        self.specs = param_table.node_specs(self.NODE)
        self._declare()
        self.values = self._read_values()
        self.config = self.build(self.values)
        self.run = run_settings(self.values)
        self.period = self.run.sample_period
        self.period_ns = to_ns(self.period)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.run.intra_process and self.run.executor != 'multi_threaded':
            self.bus = local_bus
        self.counters = {'rejected_inputs': 0, 'stale_events': 0, 'out_of_order_stamps': 0,
                         'ahead_of_time_stamps': 0}
        self.stop_request = None  # a Future that ends the process's spin, set by run_nodes
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._accepted)
        self.diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0, self._publish_diagnostics, clock=self.steady)

    # endpoints: in-process for the control topics when the process has a bus ----------
    def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
        """
        Create a publisher; on a control topic with a bus, a :class:`LocalPublisher`.

        :returns: the publisher (rclpy's, or the local wrapper around it)
        """
        name = self.resolve_topic_name(topic)
        if self.bus is None or name not in _CONTROL_TOPICS:
            return super().create_publisher(msg_type, topic, qos_profile, **kwargs)
        local = self.bus.add_publisher(self, msg_type, name, qos_profile, **kwargs)
        self.local_publishers.append(local)
        return local

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        """
        Create a subscription; on a control topic with a bus, a :class:`LocalSubscription`.

        :returns: the subscription (rclpy's, or the local one)
        """
        name = self.resolve_topic_name(topic)
        if self.bus is None or name not in _CONTROL_TOPICS:
            return super().create_subscription(msg_type, topic, callback, qos_profile, **kwargs)

        def make_reader():
            return super(TeleopNode, self).create_subscription(
                msg_type, topic, callback, qos_profile, **kwargs)
        return self.bus.add_subscription(self, msg_type, name, callback, qos_profile,
                                         kwargs.get('raw', False), make_reader)

    def destroy_subscription(self, subscription):
        """
        Destroy a subscription, local or not.

        :param subscription: as returned by :meth:`create_subscription`
        :returns: True when it existed
        """
        if isinstance(subscription, LocalSubscription):
            self.bus.remove_subscription(subscription)
            return True
        return super().destroy_subscription(subscription)

    # parameters -----------------------------------------------------------------------
    def _declare(self):
        ordered = sorted(self.specs.values(), key=lambda spec: bool(spec.default_from))
        for spec in ordered:
            default = spec.default
            if spec.default_from:
                default = self.get_parameter(spec.default_from).value
            try:
                self.declare_parameter(spec.name, default, descriptor(spec))
            except (InvalidParameterTypeException, InvalidParameterValueException) as error:
                raise ConfigError(f'{self.NODE}.{spec.name}: {_one_line(error)}') from None

    def _read_values(self):
        given = {}
        for name in self.specs:
            try:
                given[name] = self.get_parameter(name).value
            except ParameterUninitializedException:
                given[name] = []
        return self._resolve(given)

    def _resolve(self, given):
        values = resolve_values({self.NODE: given}, 'parameters')[self.NODE]
        return values

    def _validate(self, parameters):
        changes = {}
        for parameter in parameters:
            spec = self.specs.get(parameter.name)
            if spec is None:
                continue  # not ours (use_sim_time, qos overrides, ...): never rejected here
            value = parameter.value
            if spec.kind == param_table.DOUBLE_ARRAY and isinstance(value, (list, tuple)):
                value = list(value)
            try:
                changes[parameter.name] = spec.check(value)
            except ConfigError as error:
                return SetParametersResult(successful=False, reason=f'{parameter.name}: {error}')
        if changes:
            candidate = dict(self.values)
            candidate.update(changes)
            try:
                self.build(candidate)
            except ConfigError as error:
                return SetParametersResult(successful=False, reason=_strip_source(str(error)))
        return SetParametersResult(successful=True)

    def _accepted(self, parameters):
        changes = {p.name: p.value for p in parameters if p.name in self.specs}
        if not changes:
            return
        for name, value in changes.items():
            if self.specs[name].kind == param_table.DOUBLE_ARRAY:
                changes[name] = [float(v) for v in value]
        self.values = {**self.values, **changes}
        self.config = self.build(self.values)
        self.run = run_settings(self.values)
        self.apply(self.config)
        self.get_logger().info(
            'parameters changed: ' + ', '.join(f'{k}={v!r}' for k, v in changes.items()))

    def decode(self, codec, data):
        """
        Decode a serialized input; one that cannot be read is dropped and counted.

        :param codec: a codec of :mod:`pneu_teleop.interface.wire`
        :param data: the CDR bytes
        :returns: the decoded tuple, or ``None``
        """
        decoded = codec.decode(data)
        if decoded is None:
            self.counters['rejected_inputs'] += 1
        return decoded

    def stamp_gate(self, strict=True):
        """
        Return the stamp rule of one real-time input stream (``None`` in lockstep).

        :param strict: refuse a stamp equal to the newest too
        :returns: a :class:`~pneu_teleop.core.sample_grid.StampGate` on the steady clock
        """
        return None if self.run.lockstep else StampGate(self.monotonic, strict)

    def admit(self, gate, stamp, *values):
        """
        Tell whether a decoded input may be used; one that may not is counted.

        Its values must be physical (finite, within ``MAX_MAGNITUDE``), and then its stamp
        must pass the stream's gate (judged only on inputs whose values are sound, so a
        malformed message never moves the gate).

        :param gate: the stream's :class:`StampGate`, or ``None`` (lockstep: no stamp rule)
        :param stamp: the input's stamp (ns)
        :param values: its values
        :returns: True to use it
        """
        if not physical(*values):
            self.counters['rejected_inputs'] += 1
            return False
        rule = gate.admit(stamp) if gate is not None else ''
        if rule:
            self.counters['rejected_inputs'] += 1
            self.counters[f'{rule}_stamps'] += 1
            return False
        return True

    def build(self, values):
        """
        Turn resolved values into the node's configuration, with :attr:`BUILDER`.

        :param values: {name: value}
        :returns: the configuration
        :raises ConfigError: when a rule is broken
        """
        return type(self).BUILDER(values, 'parameters')

    def apply(self, config):
        """
        Take a new configuration; called after a successful parameter set.

        :param config: as from :meth:`build`
        """

    # diagnostics ----------------------------------------------------------------------
    def diagnostic_values(self):
        """
        Return the figures to publish on /diagnostics (subclasses extend).

        :returns: a dict of name -> value
        """
        return dict(self.counters)

    def diagnostic_level(self):
        """
        Return the diagnostic level and message.

        :returns: (level byte, message)
        """
        return DiagnosticStatus.OK, 'running'

    def middleware_values(self):
        """
        Return what the middleware does with the node's outputs, per topic.

        ``middleware_publications``: what a local publisher sent to subscribers outside the
        process. ``matched_subscribers``: the readers the writer has matched. A reader can
        match a writer on its own side first, and nothing is sent to it before the writer's
        side matches too.

        :returns: a dict of name -> value
        """
        values = {}
        for local in self.local_publishers:
            values[f'middleware_publications {local.topic}'] = local.middleware_publications
        for publisher in self.publishers:
            if publisher.topic_name not in _INFRASTRUCTURE_TOPICS:
                values[f'matched_subscribers {publisher.topic_name}'] = \
                    publisher.get_subscription_count()
        return values

    def _publish_diagnostics(self):
        level, message = self.diagnostic_level()
        status = DiagnosticStatus(level=level, name=f'pneu_teleop/{self.get_name()}',
                                  message=message, hardware_id='pneu_teleop')
        values = self.diagnostic_values()
        values.update(self.middleware_values())
        status.values = [KeyValue(key=key, value=_format(value)) for key, value in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics.publish(array)

    def monotonic(self):
        """
        Return the steady clock in seconds.

        :returns: seconds
        """
        return time.monotonic()

    def on_shutdown(self):
        """Publish whatever leaves the actuator safe (subclasses that command pressure)."""


_CONTROL_TOPICS = frozenset(TOPICS.values())
_INFRASTRUCTURE_TOPICS = frozenset(('/rosout', '/parameter_events', '/diagnostics'))


def _format(value):
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def _one_line(error):
    return ' '.join(str(error).split())


def _strip_source(message):
    prefix = 'parameters: '
    return message[len(prefix):] if message.startswith(prefix) else message
