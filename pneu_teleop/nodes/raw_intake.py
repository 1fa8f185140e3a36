"""
Raw intake of the graph's topics, shared by the ``recorder`` and ``live_view`` nodes.

Each topic is subscribed without deserialisation on a node that no executor spins; a timer
of the owner drains every subscription with ``Subscription.handle.take_message``, as rclpy's
executors take messages (public API), which gives the receive time and the publisher's
sequence number (this rclpy's EventsExecutor fails on callbacks that ask for
``MessageInfo``) and costs about 60 % of the CPU of one callback per message. The type of a
DESIGN topic is known from :mod:`pneu_teleop.interface.topics`; another topic's comes from
discovery. The schema text that goes with the bytes is :func:`pneu_teleop.bag.format.
message_definition` (one source for bags and the live view).
"""

from pneu_teleop.interface.topics import TOPIC_TYPES
from pneu_teleop.interface.wire import message_class
from rclpy.node import Node


def _never_called(data):
    """Do nothing: the intake node is never spun; its subscriptions are drained instead."""


def intake_node(owner, suffix='intake'):
    """
    Create a second node of an owner that no executor spins (raw subscriptions, clients).

    :param owner: the owning node (its context, name and namespace are used)
    :param suffix: appended to the owner's name
    :returns: the :class:`rclpy.node.Node` (no parameter services, no rosout)
    """
    return Node(f'{owner.get_name()}_{suffix}', namespace=owner.get_namespace(),
                context=owner.context, start_parameter_services=False, enable_rosout=False)


def topic_type(node, topic):
    """
    Return a topic's type: DESIGN's, else the first one discovery reports.

    :param node: a node to ask the graph with
    :param topic: the topic name
    :returns: e.g. ``sensor_msgs/msg/JointState``, or ``None`` while unknown
    """
    if topic in TOPIC_TYPES:
        return TOPIC_TYPES[topic]
    for name, types in node.get_topic_names_and_types():
        if name == topic and types:
            return types[0]
    return None


class RawIntake:
    """
    A raw subscription of an intake node, drained by its owner's timer.

    :param node: the intake node (see :func:`intake_node`)
    :param topic: the topic name
    :param type_name: its type
    :param qos: the rclpy QoS profile
    """

    def __init__(self, node, topic, type_name, qos):
        self.topic = topic
        self.type_name = type_name
        self.subscription = node.create_subscription(
            message_class(type_name), topic, _never_called, qos, raw=True)
        self.channel_registered = False

    def take_all(self, batch):
        """
        Append every message the middleware holds for this topic to a batch.

        :param batch: a list; gets (receive time ns, self, CDR bytes, source time ns,
            sequence number) tuples, in the order the middleware gives them
        """
        subscription = self.subscription
        take = subscription.handle.take_message  # what the executors call: public API
        message_type = subscription.msg_type
        while True:
            taken = take(message_type, True)
            if taken is None:
                return
            info = taken[1]
            batch.append((info['received_timestamp'], self, taken[0],
                          info['source_timestamp'], info['publication_sequence_number'] or 0))

    def publisher_count(self):
        """
        Return the number of matched publishers.

        :returns: the count
        """
        return self.subscription.get_publisher_count()
