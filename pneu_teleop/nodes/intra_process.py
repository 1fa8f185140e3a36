"""
In-process delivery between the nodes composed in one process (rclcpp's intra-process idea).

A :class:`LocalBus` belongs to one process. A publisher of a node that uses it hands each
message, as the same bytes, to the subscription callbacks of the process's nodes on that
topic; it goes to the middleware only while the publisher's matched-subscription count is
above zero, that is while a subscriber outside the process (recorder, run observer,
``ros2 topic echo``, a live view) is matched. A local subscription has no middleware reader
of its own once the topic has a publisher in the process (else that reader would be matched
and receive every sample a second time), so the matched count is the external one; it is
read at every publication, so a subscriber that matches mid-run gets every sample from the
publisher's view of its match on, and one that leaves stops the middleware copy. A
subscription whose topic has no publisher in the process keeps its middleware reader (a
device, a replay in another process). Nothing crosses processes this way.

QoS semantics are kept: each local subscription queues at most its profile's depth and
drops the oldest beyond it (KEEP_LAST: the newest sample in real time; the lockstep depth,
20 s, holds every sample), in publication order.

Re-entrancy: a publication never calls a callback. It queues the delivery, and the process's
executor runs it as a task, as it would run a middleware delivery: the plant's command
callback publishes the state, whose delivery publishes the command, and so on; called
directly, a lockstep run would nest one level per sample. Each task delivers at most
:data:`BATCH` messages and then hands the executor back (timers, services, /diagnostics go on).
Deliveries and callbacks run on the executor's one thread, so this is only used with a
single-threaded executor (``events`` or ``single_threaded``).
"""

import collections

from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message

# deliveries per executor task: long enough to amortise the task, short enough to let
# timers and services in between (about 8 lockstep samples)
BATCH = 64


class LocalBus:
    """The in-process topics of one process: local publishers, local subscriptions."""

    def __init__(self):
        self.publishers = collections.defaultdict(list)
        self.subscriptions = collections.defaultdict(list)
        self.pending = collections.deque()  # local subscriptions, one entry per message
        self.executor = None
        self.task = None  # the delivery task the executor holds, if any
        self.closed = False
        self.delivered = 0

    def attach(self, executor):
        """
        Run deliveries on this executor (the process's one).

        :param executor: an rclpy executor with ``create_task``
        """
        self.executor = executor
        if self.pending:
            self._schedule()

    def close(self, limit=0.5):
        """
        Stop delivering, and let the executor finish the task it holds (on the way out).

        A task left pending makes this rclpy's EventsExecutor take about a second to shut
        down, which a loaded machine stretches past the process's teardown limit.

        :param limit: seconds to spin for that task at most
        """
        self.closed = True
        self.pending.clear()
        if self.task is not None and not self.task.done() and self.executor is not None:
            self.executor.spin_until_future_complete(self.task, timeout_sec=limit)

    # endpoints ------------------------------------------------------------------------
    def add_publisher(self, node, msg_type, topic, qos, **kwargs):
        """
        Create a node's publisher for in-process delivery.

        Its matched-subscription count is read at each publication (0.65 us): the matched
        event would be cheaper, but it reaches the executor after the count itself changes,
        and the plant starts on the count: under load a run observer missed the first ten
        states that way.

        :param node: the rclpy node that owns it
        :param msg_type: the message type
        :param topic: its resolved topic name
        :param qos: the rclpy QoS profile
        :param kwargs: passed to ``rclpy.node.Node.create_publisher``
        :returns: the :class:`LocalPublisher`
        """
        local = LocalPublisher(self, topic)
        local.bind(Node.create_publisher(node, msg_type, topic, qos, **kwargs))
        self.publishers[topic].append(local)
        for subscription in self.subscriptions[topic]:
            subscription.drop_reader()  # served in-process from now on
        return local

    def add_subscription(self, node, msg_type, topic, callback, qos, raw, make_reader):
        """
        Create a local subscription; it keeps a middleware reader while no local publisher.

        :param node: the rclpy node that owns it
        :param msg_type: the message type
        :param topic: its resolved topic name
        :param callback: the node's callback (bytes when ``raw``, else a message)
        :param qos: the rclpy QoS profile (its depth bounds the local queue)
        :param raw: the callback takes serialized bytes
        :param make_reader: a callable of no arguments creating the middleware reader
        :returns: the :class:`LocalSubscription`
        """
        reader = None if self.publishers[topic] else make_reader()
        local = LocalSubscription(self, node, msg_type, topic, callback, qos.depth, raw, reader)
        self.subscriptions[topic].append(local)
        return local

    def remove_subscription(self, subscription):
        """
        Forget a local subscription (its queued messages are dropped).

        :param subscription: a :class:`LocalSubscription`
        """
        if subscription in self.subscriptions[subscription.topic]:
            self.subscriptions[subscription.topic].remove(subscription)
        subscription.queue.clear()
        subscription.drop_reader()

    # delivery -------------------------------------------------------------------------
    def deliver(self, topic, data):
        """
        Queue a message for each local subscription on a topic.

        :param topic: the topic
        :param data: the serialized message
        """
        for subscription in self.subscriptions[topic]:
            subscription.push(data)
        if self.task is None and self.pending:
            self._schedule()

    def _schedule(self):
        if self.executor is None or self.closed:
            return  # attach() schedules what is queued; close() ends deliveries
        self.task = self.executor.create_task(self._run)

    def _run(self):
        """Deliver up to BATCH queued messages (an executor task), then yield."""
        pending = self.pending
        count = 0
        try:
            while pending and count < BATCH:
                subscription = pending.popleft()
                if subscription.queue:  # empty: its depth dropped the message
                    subscription.call(subscription.queue.popleft())
                    count += 1
        finally:
            self.delivered += count
            self.task = None
            if pending:
                self._schedule()


class LocalPublisher:
    """
    A publisher that delivers in-process, and to the middleware only for external readers.

    Anything else (``wait_for_all_acked``, ``topic_name``, ...) is the rclpy publisher's.

    :param bus: the process's :class:`LocalBus`
    :param topic: the resolved topic name
    """

    def __init__(self, bus, topic):
        self.bus = bus
        self.topic = topic
        self.publisher = None
        self.middleware_publications = 0

    def bind(self, publisher):
        """
        Take the rclpy publisher.

        :param publisher: the rclpy publisher
        """
        self.publisher = publisher

    def publish(self, message):
        """
        Deliver a message (serialized bytes or a message object) in-process and outside.

        :param message: the message
        """
        if self.bus.subscriptions[self.topic]:
            data = message if isinstance(message, (bytes, bytearray, memoryview)) \
                else serialize_message(message)
            self.bus.deliver(self.topic, bytes(data))
        if self.publisher.get_subscription_count() > 0:  # matched: all outside the process
            self.publisher.publish(message)
            self.middleware_publications += 1

    def get_subscription_count(self):
        """
        Return the subscriptions that receive this publisher's messages.

        :returns: the local ones plus the matched (external) ones
        """
        return len(self.bus.subscriptions[self.topic]) + self.publisher.get_subscription_count()

    def __getattr__(self, name):
        return getattr(self.publisher, name)


class LocalSubscription:
    """
    A subscription served in-process; its middleware reader only while the topic has none.

    :param bus: the process's :class:`LocalBus`
    :param node: the owning rclpy node
    :param msg_type: the message type
    :param topic: the resolved topic name
    :param callback: the node's callback
    :param depth: KEEP_LAST depth of the local queue
    :param raw: the callback takes serialized bytes
    :param reader: the middleware subscription, or ``None``
    """

    def __init__(self, bus, node, msg_type, topic, callback, depth, raw, reader):
        self.bus = bus
        self.node = node
        self.msg_type = msg_type
        self.topic = topic
        self.callback = callback
        self.raw = raw
        self.reader = reader
        self.queue = collections.deque(maxlen=max(1, depth))

    def push(self, data):
        """
        Queue one message (the oldest drops beyond the depth, as KEEP_LAST does).

        :param data: the serialized message
        """
        self.queue.append(data)
        self.bus.pending.append(self)

    def call(self, data):
        """
        Run the node's callback on one message.

        :param data: the serialized message
        """
        self.callback(data if self.raw else deserialize_message(data, self.msg_type))

    def drop_reader(self):
        """Destroy the middleware reader (the topic is served in-process now)."""
        if self.reader is not None:
            self.node.destroy_subscription(self.reader)
            self.reader = None

    def get_publisher_count(self):
        """
        Return the publishers this subscription receives from.

        :returns: the local ones plus the middleware reader's matched ones
        """
        local = len(self.bus.publishers[self.topic])
        return local + (self.reader.get_publisher_count() if self.reader is not None else 0)
