"""
A Foxglove WebSocket protocol client for the tests, written from the published specification.

JSON text frames carry the control plane (``serverInfo``, ``advertise``, ``status``,
``parameterValues``, ``advertiseServices``, ``connectionGraphUpdate``, ``serviceCallFailure``
from the server; ``subscribe``, ``getParameters``, ``setParameters``,
``subscribeParameterUpdates``, ``subscribeConnectionGraph`` from the client). Binary frames,
little-endian: server ``0x01`` message data (uint32 subscription id, uint64 log time, payload)
and ``0x03`` service call response (uint32 service id, uint32 call id, uint32 encoding
length, encoding, payload); client ``0x02`` service call request (the same layout).
"""

import json
import struct
import threading
import time

from websockets.sync.client import connect

SUBPROTOCOL = 'foxglove.sdk.v1'
MESSAGE_DATA = 0x01
SERVICE_CALL_REQUEST = 0x02
SERVICE_CALL_RESPONSE = 0x03


class FoxgloveClient:
    """
    One connection; a reader thread files every frame (it can be paused to be slow).

    :param url: ``ws://127.0.0.1:PORT``
    :param subprotocol: the WebSocket subprotocol to ask for
    """

    def __init__(self, url, subprotocol=SUBPROTOCOL):
        self.socket = connect(url, subprotocols=[subprotocol], max_size=None,
                              open_timeout=10, legacy=True)
        self.lock = threading.Lock()
        self.json = []                # every JSON message, in order
        self.channels = {}            # channel id -> advertisement
        self.services = {}            # service name -> advertisement
        self.messages = {}            # subscription id -> [(log time, payload, arrival)]
        self.responses = {}           # call id -> payload
        self.reading = threading.Event()
        self.reading.set()
        self.closed = None
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self):
        try:
            while True:
                self.reading.wait()
                frame = self.socket.recv()
                arrival = time.monotonic()
                if isinstance(frame, str):
                    self._on_json(json.loads(frame))
                elif frame[0] == MESSAGE_DATA:
                    subscription, log_time = struct.unpack_from('<IQ', frame, 1)
                    with self.lock:
                        self.messages.setdefault(subscription, []).append(
                            (log_time, bytes(frame[13:]), arrival))
                elif frame[0] == SERVICE_CALL_RESPONSE:
                    _, call, length = struct.unpack_from('<III', frame, 1)
                    with self.lock:
                        self.responses[call] = bytes(frame[13 + length:])
        except Exception as error:  # noqa: B902 - the reader ends with the connection
            self.closed = error

    def _on_json(self, message):
        with self.lock:
            self.json.append(message)
            if message['op'] == 'advertise':
                for channel in message['channels']:
                    self.channels[channel['id']] = channel
            elif message['op'] == 'advertiseServices':
                for service in message['services']:
                    self.services[service['name']] = service

    def send(self, message):
        """
        Send a JSON control message.

        :param message: the dict
        """
        self.socket.send(json.dumps(message))

    def ops(self, op):
        """
        Return the JSON messages of one kind received so far.

        :param op: e.g. ``status``
        :returns: the list
        """
        with self.lock:
            return [m for m in self.json if m['op'] == op]

    def channel_of(self, topic):
        """
        Return the advertisement of a topic.

        :param topic: the topic name
        :returns: the channel dict, or ``None``
        """
        with self.lock:
            return next((c for c in self.channels.values() if c['topic'] == topic), None)

    def subscribe(self, topics):
        """
        Subscribe to topics; subscription id i + 1 for the i-th topic.

        :param topics: topic names (advertised)
        :returns: {topic: subscription id}
        """
        ids = {topic: index + 1 for index, topic in enumerate(topics)}
        self.send({'op': 'subscribe', 'subscriptions': [
            {'id': ids[topic], 'channelId': self.channel_of(topic)['id']} for topic in topics]})
        return ids

    def received(self, subscription):
        """
        Return the messages of a subscription received so far.

        :param subscription: its id
        :returns: [(log time ns, payload, arrival monotonic s)]
        """
        with self.lock:
            return list(self.messages.get(subscription, ()))

    def call_service(self, name, call_id, payload, encoding='cdr'):
        """
        Send a service call request.

        :param name: the advertised service name
        :param call_id: an id for the answer
        :param payload: the request bytes
        :param encoding: the request encoding
        """
        service = self.services[name]
        encoded = encoding.encode()
        self.socket.send(struct.pack('<BIII', SERVICE_CALL_REQUEST, service['id'], call_id,
                                     len(encoded)) + encoded + payload)

    def close(self):
        """Close the connection."""
        self.reading.set()
        self.socket.close()
        self.thread.join(timeout=5)
