"""
The ``recorder`` node: every message of the graph's topics into a rosbag2 bag (DESIGN 8).

- Raw intake: each topic is subscribed without deserialisation (RELIABLE, KEEP_LAST 10,000:
  a recorder whose process falls behind by up to 10 s loses nothing). Every
  ``drain_period`` (5 ms) a timer takes what the middleware holds, in receive order, and
  writes it: ``log_time`` = the middleware's receive time, ``publish_time`` = the
  publisher's source timestamp (as rosbag2 writes them), ``sequence`` = the publisher's
  sequence number (the gap check of ``analyze``).
  Draining in batches costs about 60 % of the CPU of one callback per message, and it is
  the way to get the receive time and sequence number here: this rclpy's EventsExecutor
  fails ("SystemError: null argument") on callbacks that ask for ``MessageInfo``. The
  intake subscriptions therefore belong to a second node, ``<name>_intake``, that no
  executor spins (no parameter services, no rosout); they are ordinary rclpy
  subscriptions, drained with ``Subscription.handle.take_message`` as the executors do.
- Start: ``start_topic`` (the plant's state) is subscribed last, once every other topic
  has a matched publisher, or after ``start_timeout``; the plant waits for its state's
  subscribers, so the bag holds the run from its first sample.
- Crash safety: the open chunk is closed and flushed every ``flush_period`` (50 ms), so a
  killed recorder loses at most that much received data (plus what it had not yet
  drained, at most ``drain_period``); ``pneu-teleop recover`` makes the rest a valid bag.
- Run metadata, written (and flushed) at start: package version, host, start time, the
  scenario's parameter file; parameter changes are recorded as ``/parameter_events``; the
  receive counters go into ``metadata.yaml``'s ``custom_data`` at close.
- It never overwrites a bag (start-up fails). A path that cannot be created, or a write
  that fails (a full disk), stops the recording, not the node: the fault shows on
  ``/diagnostics`` (ERROR) and messages are counted as dropped from then on.
- SIGINT, SIGTERM or shutdown: a last drain, then the bag is closed with its index and
  ``metadata.yaml``.
"""

import datetime
import os
import socket
import sys
import time

from diagnostic_msgs.msg import DiagnosticStatus
from pneu_teleop.bag import format as bag_format
from pneu_teleop.bag.writer import BagWriter
from pneu_teleop.core import parameters as param_table
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.node_configs import recorder_config
from pneu_teleop.interface.qos import MATCH_SETTLE_S
from pneu_teleop.nodes.lifecycle import run_nodes
from pneu_teleop.nodes.qos import record_qos
from pneu_teleop.nodes.raw_intake import intake_node, RawIntake, topic_type
from pneu_teleop.nodes.teleop_node import TeleopNode
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy


_RELIABILITY = {ReliabilityPolicy.RELIABLE: 'reliable',
                ReliabilityPolicy.BEST_EFFORT: 'best_effort'}
_DURABILITY = {DurabilityPolicy.VOLATILE: 'volatile',
               DurabilityPolicy.TRANSIENT_LOCAL: 'transient_local'}
_HISTORY = {HistoryPolicy.KEEP_LAST: 'keep_last', HistoryPolicy.KEEP_ALL: 'keep_all'}


def default_output(now=None):
    """
    Return the bag name used when ``output`` is empty.

    :param now: the time (default: now)
    :returns: ``pneu_teleop_YYYY_MM_DD-HH_MM_SS`` (rosbag2's own pattern)
    """
    now = now or datetime.datetime.now()
    return now.strftime('pneu_teleop_%Y_%m_%d-%H_%M_%S')


def params_files(argv):
    """
    Return the ``--params-file`` arguments of a ROS command line.

    :param argv: the arguments
    :returns: the files, in order
    """
    files = []
    for index, arg in enumerate(argv[:-1]):
        if arg == '--params-file':
            files.append(argv[index + 1])
    return files


class RecorderNode(TeleopNode):
    """
    Record the graph's topics to a bag.

    :param argv: the process's command line (for ``--params-file``), default ``sys.argv``
    :param kwargs: passed to :class:`rclpy.node.Node`
    """

    NODE = param_table.RECORDER
    BUILDER = staticmethod(recorder_config)

    def __init__(self, argv=None, **kwargs):
        super().__init__(**kwargs)
        config = self.config
        self.counters.update(received=0, written=0, dropped=0, flushes=0)
        self.received = dict.fromkeys(config.topics, 0)
        self.intakes = {}
        self.intake_qos = record_qos(self.run.lockstep)
        # a second node that no executor spins: its subscriptions are drained by on_drain
        self.intake_node = intake_node(self)
        self.fault = ''
        self.closed = False
        self.ready_since = None
        self.started_at = self.monotonic()
        self.first_message_after = None
        self.output = os.path.abspath(config.output or default_output())
        self.writer = None
        try:
            self.writer = BagWriter(self.output, config.chunk_size, config.compression)
        except bag_format.BagExistsError as error:
            raise ConfigError(f'recorder.output: {error}') from None
        except bag_format.BagError as error:
            self._fail(str(error))
        if self.writer is not None:
            self._write_run_metadata(argv if argv is not None else sys.argv)
        self.create_timer(config.drain_period, self.on_drain, clock=self.steady)
        self.create_timer(config.flush_period, self.on_flush, clock=self.steady)
        self.create_timer(0.05, self.on_discover, clock=self.steady)
        self.on_discover()
        self.get_logger().info(f'recording {len(config.topics)} topics to {self.output}')

    # start-up ---------------------------------------------------------------------------
    def _write_run_metadata(self, argv):
        now = datetime.datetime.now(datetime.timezone.utc)
        files = [self.config.scenario_file] if self.config.scenario_file else \
            params_files(list(argv))
        texts = []
        for path in files:
            try:
                with open(path, encoding='utf-8') as stream:
                    texts.append(stream.read())
            except OSError as error:
                self.get_logger().warning(f'cannot store parameter file {path}: '
                                          f'{error.strerror}')
        run = {'package': 'pneu_teleop', 'package_version': bag_format.package_version(),
               'host': socket.gethostname(), 'start_time': now.isoformat(),
               'start_time_ns': str(time.time_ns()),
               'mode': 'lockstep' if self.run.lockstep else 'realtime',
               'ros_distro': os.environ.get('ROS_DISTRO', 'jazzy'),
               'python': sys.version.split()[0], 'command_line': ' '.join(argv),
               'parameter_files': ' '.join(files)}
        self._guard(self.writer.add_metadata, bag_format.RUN_RECORD, run)
        if texts and self.writer is not None:
            self._guard(self.writer.add_metadata, bag_format.SCENARIO_RECORD,
                        {'parameters.yaml': '\n'.join(texts), 'path': ' '.join(files)})

    def on_discover(self):
        """Subscribe to topics as their types become known; ``start_topic`` last."""
        start = self.config.start_topic
        for topic in self.config.topics:
            if topic != start and topic not in self.intakes:
                self._subscribe(topic)
        if start and start not in self.intakes and self._start_gate_open():
            self._subscribe(start)

    def _subscribe(self, topic):
        type_name = topic_type(self, topic)
        if type_name is not None:
            self.intakes[topic] = RawIntake(self.intake_node, topic, type_name, self.intake_qos)

    def _start_gate_open(self):
        """
        Tell whether to subscribe to ``start_topic`` now.

        Once every other topic has had a matched publisher for ``MATCH_SETTLE_S``, or after
        ``start_timeout`` (with a warning naming the topics still without a publisher).
        """
        others = [t for t in self.config.topics if t != self.config.start_topic]
        missing = [t for t in others
                   if t not in self.intakes or self.intakes[t].publisher_count() == 0]
        now = self.monotonic()
        self.ready_since = None if missing else (self.ready_since or now)
        if not missing:
            return now - self.ready_since >= MATCH_SETTLE_S
        if now - self.started_at < self.config.start_timeout:
            return False
        self.get_logger().warning(f'start_timeout: recording {self.config.start_topic} '
                                  f'although {missing} have no publisher yet',
                                  throttle_duration_sec=5.0)
        return True

    # the loop ---------------------------------------------------------------------------
    def on_drain(self):
        """Take every received message from the middleware and write it, in receive order."""
        batch = []
        for intake in list(self.intakes.values()):
            intake.take_all(batch)
        if batch:
            self.record(batch)

    def record(self, batch):
        """
        Count and write a batch of taken messages; once the recording stopped, drop them.

        :param batch: (receive time, intake, data, source time, sequence) tuples
        """
        batch.sort(key=lambda item: item[0])
        if not self.counters['received']:
            self._first_message(batch[0])
        self.counters['received'] += len(batch)
        received = self.received
        for item in batch:
            received[item[1].topic] += 1
        if self.writer is None:
            self.counters['dropped'] += len(batch)
            return
        self._guard(self._write_batch, batch)

    def _first_message(self, item):
        # start-up is measurable: after a peer was SIGKILLed, DDS discovery may take seconds
        self.first_message_after = self.monotonic() - self.started_at
        self.get_logger().info(f'first message after {self.first_message_after:.2f} s '
                               f'(on {item[1].topic})')

    def _write_batch(self, batch):
        writer = self.writer
        written = 0
        try:
            for log_time, intake, data, source_time, sequence in batch:
                if not intake.channel_registered:
                    writer.add_topic(intake.topic, intake.type_name, self._offered_qos(intake))
                    intake.channel_registered = True
                writer.write(intake.topic, data, log_time, source_time, sequence)
                written += 1
        finally:
            self.counters['written'] += written
            self.counters['dropped'] += len(batch) - written

    def _offered_qos(self, intake):
        profiles = []
        for info in self.get_publishers_info_by_topic(intake.topic):
            qos = info.qos_profile
            profiles.append(bag_format.qos_profile(
                reliability=_RELIABILITY.get(qos.reliability, 'reliable'),
                durability=_DURABILITY.get(qos.durability, 'volatile'),
                history=_HISTORY.get(qos.history, 'unknown'), depth=qos.depth))
        return profiles

    def on_flush(self):
        """Close the open chunk and flush: the bound on what a kill loses."""
        if self.writer is not None and self._guard(self.writer.flush):
            self.counters['flushes'] += 1

    def _guard(self, action, *args):
        """Run a write; a failure (full disk, I/O error) stops the recording, not the node."""
        try:
            action(*args)
            return True
        except OSError as error:
            self._fail(f'write failed: {error.strerror or error}')
            return False

    def _fail(self, reason):
        if self.fault:
            return
        self.fault = reason
        self.get_logger().error(f'recording stopped: {reason}; the graph runs on, messages '
                                f'are counted as dropped')
        if self.writer is not None:
            self.writer.abandon()
            self.writer = None

    # diagnostics and shutdown -----------------------------------------------------------
    def diagnostic_values(self):
        """
        Return the receive counters, per topic and in total.

        :returns: a dict of name -> value
        """
        values = dict(self.counters)
        values['bag'] = self.output
        values['subscribed'] = len(self.intakes)
        if self.first_message_after is not None:
            values['first_message_after_s'] = self.first_message_after
        for topic, count in self.received.items():
            values[f'received {topic}'] = count
        if self.fault:
            values['fault'] = self.fault
        return values

    def diagnostic_level(self):
        """
        Return ERROR once the recording has stopped.

        :returns: (level byte, message)
        """
        if self.fault:
            return DiagnosticStatus.ERROR, f'not recording: {self.fault}'
        return DiagnosticStatus.OK, f'recording to {self.output}'

    def on_shutdown(self):
        """Take what is left and close the bag with its index and ``metadata.yaml``."""
        if self.closed:
            return
        self.closed = True
        self.on_drain()
        if self.writer is None:
            return
        custom = {f'received {topic}': str(count) for topic, count in self.received.items()}
        custom.update({name: str(value) for name, value in self.counters.items()})
        custom['bag'] = self.output
        writer = self.writer
        if self._guard(writer.add_metadata, bag_format.RECORDER_RECORD, custom) and \
                self._guard(writer.close, custom):
            self.get_logger().info(
                f'closed {self.output}: {self.counters["written"]} messages '
                f'({self.counters["dropped"]} dropped)')

    def destroy_node(self):
        """Destroy the intake node (no executor knows it), then this one."""
        self.intakes.clear()
        self.intake_node.destroy_node()
        return super().destroy_node()


def main(args=None):
    """
    Run the recorder: ``ros2 run pneu_teleop recorder``.

    :param args: command-line arguments
    :returns: the exit code
    """
    return run_nodes([RecorderNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
