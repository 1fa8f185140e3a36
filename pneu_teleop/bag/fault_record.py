"""
A recorded run as the fault campaign judges it: commands, states, sequences, diagnostics.

:func:`read_fault_record` decodes a bag into the streams of
:mod:`pneu_teleop.core.fault_checks`: every command as it arrived (a latched fault re-issues
the safe command at one stamp; each counts), every state, the sequence numbers of each
periodic topic and every ``/diagnostics`` report in receive order. Messages an injector
published (the malformed-input case) are left out by their content: the injector lists the
SHA-1 of every message it sent, and none of the graph's own can have the same bytes.
"""

from dataclasses import dataclass, field
import hashlib

from pneu_teleop.bag import format as bag_format
from pneu_teleop.bag.reader import open_bag
from pneu_teleop.core.fault_checks import Command, State
from pneu_teleop.interface.topics import DIAGNOSTICS, TOPICS
from pneu_teleop.interface.wire import PressureCodec, StateCodec, WrenchCodec

# published once per sample by one node each: their sequence numbers must be consecutive
PERIODIC_TOPICS = tuple(TOPICS.values())


@dataclass
class FaultRecord:
    """A bag's streams, for the campaign's checks."""

    commands: list = field(default_factory=list)     # [Command], in receive order
    states: list = field(default_factory=list)       # [State], in receive order
    feedback: list = field(default_factory=list)     # reflected force x (N), receive order
    sequences: dict = field(default_factory=dict)    # topic -> [sequence], receive order
    diagnostics: list = field(default_factory=list)  # [(receive ns, node, {key: value})]
    injected: int = 0                                # messages left out (an injector's)
    undecodable: dict = field(default_factory=dict)  # topic -> graph messages not decoded
    messages: int = 0

    def last_diagnostics(self, node, before_ns=None):
        """
        Return a node's newest ``/diagnostics`` figures (before a time, if given).

        :param node: the node name (``controller``, ...)
        :param before_ns: only reports received before this time (ns)
        :returns: {key: value}, empty when there is none
        """
        found = {}
        for received, name, values in self.diagnostics:
            if name == node and (before_ns is None or received < before_ns):
                found = values
        return found

    def levels(self, node):
        """
        Return the levels a node reported, in order.

        :param node: the node name
        :returns: [(receive ns, level, message)]
        """
        return [(received, values.get('_level'), values.get('_message'))
                for received, name, values in self.diagnostics if name == node]


def sha1(data):
    """
    Return the hex SHA-1 of a message's bytes (how an injector lists what it sent).

    :param data: the serialized message
    :returns: 40 hex digits
    """
    return hashlib.sha1(bytes(data)).hexdigest()


def read_fault_record(path, injected=frozenset()):
    """
    Decode a bag for the fault campaign.

    :param path: the bag directory (a killed recording must be recovered first)
    :param injected: SHA-1 digests of messages an injector published, left out
    :returns: a :class:`FaultRecord`
    :raises BagError: when the bag cannot be read
    """
    bag = open_bag(path)
    record = FaultRecord()
    pressure, state, wrench = PressureCodec(), StateCodec(), WrenchCodec()
    command_topic, state_topic = TOPICS['command'], TOPICS['state']
    feedback_topic = TOPICS['feedback']
    for message in bag.messages():
        record.messages += 1
        if injected and sha1(message.data) in injected:
            record.injected += 1
            continue
        topic = message.topic
        if topic == DIAGNOSTICS:
            _take_diagnostics(record, message)
            continue
        if topic in PERIODIC_TOPICS and message.sequence:
            record.sequences.setdefault(topic, []).append(message.sequence)
        if topic == command_topic:
            decoded = pressure.decode(message.data)
            if decoded is not None:
                record.commands.append(Command(decoded[0], decoded[1], message.log_time,
                                               message.sequence, message.publish_time))
        elif topic == state_topic:
            decoded = state.decode(message.data)
            if decoded is not None:
                record.states.append(State(decoded[0], decoded[3], message.log_time,
                                           message.sequence))
        elif topic == feedback_topic:
            decoded = wrench.decode(message.data)
            if decoded is not None:
                record.feedback.append(decoded[1])
        else:
            continue
        if decoded is None:
            record.undecodable[topic] = record.undecodable.get(topic, 0) + 1
    return record


def _take_diagnostics(record, message):
    array = bag_format.deserialize(message.data, 'diagnostic_msgs/msg/DiagnosticArray')
    for status in array.status:
        if not status.name.startswith('pneu_teleop/'):
            continue
        values = {item.key: _number(item.value) for item in status.values}
        values['_level'] = int.from_bytes(status.level, 'little') \
            if isinstance(status.level, bytes) else int(status.level)
        values['_message'] = status.message
        record.diagnostics.append((message.log_time, status.name.split('/', 1)[1], values))


def _number(text):
    try:
        return float(text) if any(c in text for c in '.en') else int(text)
    except ValueError:
        return text
