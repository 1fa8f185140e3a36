"""
What every pneu_teleop node shares.

Parameters from the table, QoS, timing, diagnostics, and the Jazzy node life cycle.

Nodes only convert messages and call :mod:`pneu_teleop.core`; nothing numerical lives here.

QoS: the profiles of :mod:`pneu_teleop.interface.qos` (DESIGN section 3) as rclpy objects.
"""

import array
import faulthandler
import functools
import math
import os
import signal
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from pneu_teleop.core import parameters as P
from pneu_teleop.core.config import resolve_values
from pneu_teleop.core.errors import ConfigError
# re-exported: the nodes import these from here
from pneu_teleop.core.sample_grid import (  # noqa: F401
    due_sample, finite, sample_index, StampedBuffer)
from pneu_teleop.interface import qos as interface_qos
from pneu_teleop.interface.topics import JOINT, TOPICS  # noqa: F401 re-exported
from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import (
    InvalidParameterTypeException, InvalidParameterValueException,
    ParameterUninitializedException)
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, \
    SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future


@functools.lru_cache(maxsize=None)
def qos_profile(spec):
    """
    Return the rclpy profile of an interface QoS.

    :param spec: a :class:`pneu_teleop.interface.qos.Qos`
    :returns: the :class:`rclpy.qos.QoSProfile`
    """
    reliability = ReliabilityPolicy.RELIABLE if spec.reliable else \
        ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=spec.depth,
                      reliability=reliability)


PUBLISH_QOS = qos_profile(interface_qos.PUBLISH)
CONTROL_QOS = qos_profile(interface_qos.CONTROL)
RECORD_QOS = qos_profile(interface_qos.RECORD)
LOCKSTEP_QOS = qos_profile(interface_qos.LOCKSTEP)


def publish_qos(lockstep):
    """
    Return the profile of a control-topic writer (:func:`interface.qos.publish_qos`).

    :param lockstep: every sample counts
    :returns: the profile
    """
    return qos_profile(interface_qos.publish_qos(lockstep))


def record_qos(lockstep):
    """
    Return the profile of a reader that must see every sample (recorder, run observer).

    :param lockstep: the graph runs in lockstep
    :returns: the profile
    """
    return qos_profile(interface_qos.record_qos(lockstep))


def input_qos(lockstep):
    """
    Return the profile of a control-loop input (:func:`interface.qos.input_qos`).

    :param lockstep: every sample counts, in stamp order (else the newest does)
    :returns: the profile
    """
    return qos_profile(interface_qos.input_qos(lockstep))


# seconds a node's teardown may take after its safe output is published
TEARDOWN_LIMIT = 3.0

_KINDS = {
    P.DOUBLE: ParameterType.PARAMETER_DOUBLE,
    P.INTEGER: ParameterType.PARAMETER_INTEGER,
    P.BOOL: ParameterType.PARAMETER_BOOL,
    P.STRING: ParameterType.PARAMETER_STRING,
    P.DOUBLE_ARRAY: ParameterType.PARAMETER_DOUBLE_ARRAY,
    P.STRING_ARRAY: ParameterType.PARAMETER_STRING_ARRAY,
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
        dynamic_typing=spec.kind in (P.DOUBLE_ARRAY, P.STRING_ARRAY))
    if spec.kind == P.DOUBLE and not (math.isinf(spec.low) and math.isinf(spec.high)):
        result.floating_point_range = [
            FloatingPointRange(from_value=spec.low, to_value=spec.high, step=0.0)]
    elif spec.kind == P.INTEGER and not (math.isinf(spec.low) and math.isinf(spec.high)):
        result.integer_range = [IntegerRange(
            from_value=int(spec.low) if math.isfinite(spec.low) else -2 ** 63,
            to_value=int(spec.high) if math.isfinite(spec.high) else 2 ** 63 - 1, step=1)]
    return result


def stamp_ns(stamp):
    """
    Return a ``builtin_interfaces/Time`` as integer nanoseconds.

    :param stamp: the stamp
    :returns: nanoseconds
    """
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def set_stamp(header, nanoseconds):
    """
    Write integer nanoseconds into a header's stamp.

    :param header: a ``std_msgs/Header``
    :param nanoseconds: the time
    """
    header.stamp.sec, header.stamp.nanosec = divmod(int(nanoseconds), 1_000_000_000)


class Histogram:
    """
    Counts of durations in fixed bins: O(1) to add, percentiles in microseconds to compute.

    Bins are 1 us wide up to 10 ms, then 100 us wide up to 1 s (larger values land in the
    last bin; the maximum is kept exactly). A percentile is the centre of the bin that holds
    it, so it is exact to half a bin (0.5 us below 10 ms). Unlike sorting the samples, the
    cost of a summary does not grow with the run: a loop's statistics never stall the loop.
    """

    FINE = 10_000         # 1 us bins: [0, 10 ms)
    COARSE = 9_900        # 100 us bins: [10 ms, 1 s)

    def __init__(self):
        self.counts = array.array('q', bytes(8 * (self.FINE + self.COARSE)))
        self.count = 0
        self.maximum = 0.0

    def add(self, seconds):
        """
        Count one value.

        :param seconds: the value (s); negative values count as 0
        """
        micros = seconds * 1e6
        if 0.0 < micros < self.FINE:
            self.counts[int(micros)] += 1
        elif micros <= 0.0:
            self.counts[0] += 1
        else:
            self.counts[min(self.FINE + int((micros - self.FINE) * 0.01),
                            self.FINE + self.COARSE - 1)] += 1
        self.count += 1
        if seconds > self.maximum:
            self.maximum = seconds

    def merged(self, other):
        """
        Return the counts of this and another histogram, as a numpy array.

        :param other: a :class:`Histogram` or ``None``
        :returns: the counts
        """
        counts = np.frombuffer(self.counts, dtype=np.int64)
        if other is not None:
            counts = counts + np.frombuffer(other.counts, dtype=np.int64)
        return counts

    @classmethod
    def centre(cls, index):
        """
        Return the centre of a bin (s).

        :param index: the bin
        :returns: seconds
        """
        if index < cls.FINE:
            return (index + 0.5) * 1e-6
        return (cls.FINE + (index - cls.FINE + 0.5) * 100.0) * 1e-6


def _histogram_percentiles(counts, percents, maximum):
    total = int(counts.sum())
    if total == 0:
        return [None] * len(percents)
    cumulative = np.cumsum(counts)
    values = []
    for percent in percents:
        rank = max(1, math.ceil(percent / 100.0 * total))
        index = int(np.searchsorted(cumulative, rank))
        values.append(min(Histogram.centre(index), maximum))
    return values


class LoopStats:
    """
    Period, duration and latency statistics of a node's main loop, over a sliding window.

    The window holds the last ``window`` to ``2 window`` samples (two histograms: the current
    one and the one before). Adding a sample and summarising cost the same whatever the
    window, so a long window (the benchmark covers whole runs) never stalls the loop.

    :param period: the nominal period T (s)
    :param window: how many samples the percentiles cover (at least)
    """

    def __init__(self, period, window=2000):
        self.period = period
        self.window = window
        self.reset()

    def reset(self):
        """Forget everything."""
        self._current = {name: Histogram() for name in ('error', 'duration', 'latency')}
        self._previous = dict.fromkeys(self._current)
        self._period_sum = 0.0
        self._period_count = 0
        self._previous_period = (0.0, 0)
        self.count = 0
        self.overruns = 0
        self.skipped = 0
        self._last = None

    def add_latency(self, seconds):
        """
        Record a latency measured apart from a loop iteration.

        :param seconds: input-to-output latency (s)
        """
        self._add('latency', seconds)

    def _add(self, name, value):
        histogram = self._current[name]
        if histogram.count >= self.window:
            histogram = self._rotate(name)
        histogram.add(value)

    def tick(self, now, duration=None, latency=None, skipped=0):
        """
        Record one loop iteration.

        :param now: monotonic time of the iteration (s)
        :param duration: how long the iteration's work took (s)
        :param latency: input-to-output latency (s), when it applies
        :param skipped: samples the loop had to catch up on
        """
        last = self._last
        self._last = now
        self.count += 1
        if skipped:
            self.skipped += skipped
        if last is not None:
            period = now - last
            errors = self._current['error']
            if errors.count >= self.window:
                errors = self._rotate('error')
            errors.add(period - self.period if period > self.period else self.period - period)
            self._period_sum += period
            self._period_count += 1
            if period > 1.5 * self.period:
                self.overruns += 1
        if duration is not None:
            self._add('duration', duration)
        if latency is not None:
            self._add('latency', latency)

    def _rotate(self, name):
        self._previous[name] = self._current[name]
        histogram = self._current[name] = Histogram()
        if name == 'error':
            self._previous_period = (self._period_sum, self._period_count)
            self._period_sum, self._period_count = 0.0, 0
        return histogram

    def _figures(self, name, percents):
        current, previous = self._current[name], self._previous[name]
        if current.count == 0 and previous is None:
            return [None] * len(percents), 0.0, 0
        counts = current.merged(previous)
        maximum = max(current.maximum, previous.maximum if previous else 0.0)
        return _histogram_percentiles(counts, percents, maximum), maximum, int(counts.sum())

    def summary(self):
        """
        Summarise the window.

        :returns: a dict of figures (rates in Hz, times in ms)
        """
        figures = {'samples': self.count, 'overruns': self.overruns,
                   'ticks_skipped': self.skipped}
        (p50, p99), maximum, count = self._figures('error', (50, 99))
        if count:
            total = self._period_sum + self._previous_period[0]
            periods = self._period_count + self._previous_period[1]
            mean = total / periods
            figures.update(rate_hz=1.0 / mean if mean > 0 else 0.0,
                           period_error_p50_ms=1e3 * p50, period_error_p99_ms=1e3 * p99,
                           period_error_max_ms=1e3 * maximum)
        (p50, p99), _, count = self._figures('duration', (50, 99))
        if count:
            figures.update(work_p50_ms=1e3 * p50, work_p99_ms=1e3 * p99)
        (p50, p99, p999), _, count = self._figures('latency', (50, 99, 99.9))
        if count:
            figures.update(latency_p50_ms=1e3 * p50, latency_p99_ms=1e3 * p99,
                           latency_p999_ms=1e3 * p999)
        return figures


class TeleopNode(Node):
    """
    A node whose parameters come from the table, validated at start-up and at every set.

    Subclasses set :attr:`NODE` and :attr:`BUILDER` (the core function that turns resolved
    values into the node's configuration, raising :class:`ConfigError`), and implement
    :meth:`apply` (take a new configuration, between cycles).

    :param kwargs: passed to :class:`rclpy.node.Node` (context, parameter_overrides, ...)
    """

    NODE = ''
    BUILDER = None

    def __init__(self, **kwargs):
        super().__init__(self.NODE, **kwargs)
        self.specs = P.node_specs(self.NODE)
        self._declare()
        self.values = self._read_values()
        self.config = self.build(self.values)
        self.period = self.values['sample_period']
        self.period_ns = round(self.period * 1e9)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.counters = {'rejected_inputs': 0, 'stale_events': 0}
        self.stop_request = None  # a Future that ends the process's spin, set by run_nodes
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._accepted)
        self.diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0, self._publish_diagnostics, clock=self.steady)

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
            if spec.kind == P.DOUBLE_ARRAY and isinstance(value, (list, tuple)):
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
            if self.specs[name].kind == P.DOUBLE_ARRAY:
                changes[name] = [float(v) for v in value]
        self.values = {**self.values, **changes}
        self.config = self.build(self.values)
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

    def _publish_diagnostics(self):
        level, message = self.diagnostic_level()
        status = DiagnosticStatus(level=level, name=f'pneu_teleop/{self.get_name()}',
                                  message=message, hardware_id='pneu_teleop')
        status.values = [KeyValue(key=key, value=_format(value))
                         for key, value in self.diagnostic_values().items()]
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


def _format(value):
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def _one_line(error):
    return ' '.join(str(error).split())


def _strip_source(message):
    prefix = 'parameters: '
    return message[len(prefix):] if message.startswith(prefix) else message


def make_executor(kind, context=None):
    """
    Create the process's executor.

    :param kind: ``events``, ``single_threaded`` or ``multi_threaded``
    :param context: the rclpy context
    :returns: the executor
    """
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'multi_threaded':
        return MultiThreadedExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def apply_realtime_priority(priority, logger):
    """
    Put the process under SCHED_FIFO at a priority, before the executor starts its threads.

    :param priority: 1-99, or 0 to leave scheduling alone
    :param logger: where to warn when it is not permitted
    :returns: True when applied
    """
    if priority <= 0:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as error:
        logger.warning(f'realtime_priority {priority}: not permitted ({error.strerror}); '
                       f'running with normal scheduling')
        return False
    logger.info(f'running under SCHED_FIFO priority {priority}')
    return True


def run_nodes(factories, args=None):
    """
    Run nodes in this process with one executor: the Jazzy life cycle.

    ``rclpy.init``, create, spin; SIGINT or SIGTERM (or an external shutdown) ends the spin;
    then each node's :meth:`TeleopNode.on_shutdown` publishes its safe output, the nodes are
    destroyed and ``rclpy.try_shutdown`` runs. rclpy's own signal handlers are not installed,
    so the context is still valid for that last publication; the signals complete a future
    the executor spins on (an exception raised inside a callback of the EventsExecutor would
    not unwind cleanly).

    :param factories: callables that create the nodes (each given no arguments)
    :param args: command-line arguments (``--ros-args ...``); default ``sys.argv``
    :returns: the exit code (1 when a node's parameters are invalid)
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = Future()

    def request_stop(signum, frame):
        if not stop.done():
            stop.set_result(signum)

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    nodes = []
    executor = None
    code = 0
    try:
        for factory in factories:
            nodes.append(factory())
            nodes[-1].stop_request = stop  # a node that is done (replay) completes it
        first = nodes[0]
        apply_realtime_priority(first.values['realtime_priority'], first.get_logger())
        executor = make_executor(first.values['executor'])
        for node in nodes:
            executor.add_node(node)
        while not stop.done():
            # with no timeout, this rclpy's EventsExecutor blocks and runs no callback
            executor.spin_until_future_complete(stop, timeout_sec=1.0)
    except ConfigError as error:
        sys.stderr.write(f'pneu_teleop: error: {error}\n')
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # the safe outputs first; then a bounded teardown: should rclpy hang while tearing
        # down (seen once under heavy load), dump every thread's stack to the log and exit
        for node in nodes:
            node.on_shutdown()
        faulthandler.dump_traceback_later(TEARDOWN_LIMIT, exit=True)
        for node in nodes:
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
        faulthandler.cancel_dump_traceback_later()
    return code
