"""
The live view's Parameters and Services capabilities: requests go to the owning nodes.

A Foxglove parameter is named ``/<node>.<parameter>`` (as ``foxglove_bridge`` names them;
the conversions are :mod:`pneu_teleop.nodes.live_view_values`). Getting and setting call the
node's own parameter services (``rcl_interfaces`` ListParameters, GetParameters,
SetParameters) with rclpy clients, so the node's validation decides: a rejected
set (an unstable gain) answers the client with the value unchanged and a status message with
the node's reason. Parameter changes from anywhere (``/parameter_events``) are pushed to the
clients that subscribed to them. Services (``reset_fault``, ``enable``) are forwarded the same
way. The SDK calls these methods on its own threads, and the thread that asks takes the answer
itself, within ``call_timeout``: the clients are on a node that no executor spins, so an
answer cannot wait behind the forwarding loop, whose thread is in the SDK. Through the
executor, with a client subscribed to every topic at full rate, two tries of 2 s each went
unanswered once (the suspected cause; not established).
"""

import threading
import time

from foxglove import Service
from foxglove.websocket import ServerListener, StatusLevel
from pneu_teleop.interface.topics import NODE_SERVICES
from pneu_teleop.nodes.live_view_values import service_class, service_schema, split_name, \
    to_foxglove, to_ros
from pneu_teleop.nodes.raw_intake import intake_node
from rcl_interfaces.msg import Parameter as RosParameter
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.exceptions import InvalidHandle
from rclpy.serialization import deserialize_message, serialize_message

# a request unanswered within call_timeout is sent again, once: the client sees the server
# before the server's writer has matched the client's reader, and an answer sent before that
# is lost. Every request forwarded is idempotent (parameters got, listed or set to the same
# values; reset_fault; enable with the same value).
CALL_ATTEMPTS = 2
POLL_S = 0.001  # how often a waiting call looks for its answer


class CallError(RuntimeError):
    """A node did not answer a parameter or service request."""


def take_answer(client, sent, deadline):
    """
    Take the answer to one of the requests sent, polling until a deadline.

    An answer to another request (one given up on before) is dropped. Requests are
    idempotent, so the answer to an earlier attempt of this call is as good as the last one's.

    :param client: an rclpy client that no executor spins
    :param sent: the sequence numbers of this call's requests
    :param deadline: ``time.monotonic()`` by which to give up
    :returns: the response, or ``None`` at the deadline
    """
    response_type = client.srv_type.Response
    while True:
        with client.handle:
            header, response = client.handle.take_response(response_type)
        if header is not None:
            if header.request_id.sequence_number in sent:
                return response
            continue
        if time.monotonic() >= deadline:
            return None
        time.sleep(POLL_S)


class NodeBridge(ServerListener):
    """
    The server listener: parameters and services of the graph's nodes, and the graph.

    :param node: the live view node (creates the clients; its executor delivers answers)
    :param config: the :class:`~pneu_teleop.core.node_configs.LiveViewConfig`
    """

    def __init__(self, node, config):
        self.node = node
        self.config = config
        self.server = None  # set once the server runs
        self.subscribed = set()
        self.graph_subscribed = False
        self.lock = threading.Lock()
        self.calls_node = intake_node(node, 'calls')  # never spun: callers take answers
        self.call_locks = {}
        self.clients = {}
        for name in config.nodes:
            self.clients[name] = {
                'list': self._client(ListParameters, f'/{name}/list_parameters'),
                'get': self._client(GetParameters, f'/{name}/get_parameters'),
                'set': self._client(SetParameters, f'/{name}/set_parameters')}

    def _client(self, srv, name):
        client = self.calls_node.create_client(srv, name)
        self.call_locks[client] = threading.Lock()  # one call at a time takes its answers
        return client

    # calls ------------------------------------------------------------------------------
    def call(self, client, request):
        """
        Send a request and take its answer (from a thread of the SDK).

        :param client: an rclpy client of :attr:`calls_node`
        :param request: the request
        :returns: the response
        :raises CallError: no server, or no answer within ``call_timeout``, twice
        """
        if not client.wait_for_service(timeout_sec=self.config.call_timeout):
            raise CallError(f'{client.srv_name}: no such service (is the node running?)')
        with self.call_locks[client]:
            sent = set()
            for _ in range(CALL_ATTEMPTS):
                try:
                    with client.handle:
                        sent.add(client.handle.send_request(request))
                    response = take_answer(client, sent,
                                           time.monotonic() + self.config.call_timeout)
                except InvalidHandle:
                    raise CallError(f'{client.srv_name}: the live view is shutting down') \
                        from None
                if response is not None:
                    return response
                self.node.get_logger().warning(
                    f'{client.srv_name}: no answer within {self.config.call_timeout} s',
                    throttle_duration_sec=1.0)
        raise CallError(f'{client.srv_name}: no answer within {self.config.call_timeout} s, '
                        f'{CALL_ATTEMPTS} times')

    def destroy(self):
        """Destroy the clients' node (no executor knows it)."""
        self.calls_node.destroy_node()

    def _clients_of(self, node_name):
        clients = self.clients.get(node_name)
        if clients is None:
            raise CallError(f'/{node_name}: not one of live_view.nodes {list(self.clients)}')
        return clients

    def get_values(self, node_name, names):
        """
        Get parameters of one node.

        :param node_name: e.g. ``controller``
        :param names: parameter names of that node
        :returns: {name: rcl ParameterValue}
        """
        response = self.call(self._clients_of(node_name)['get'],
                             GetParameters.Request(names=list(names)))
        return dict(zip(names, response.values))

    def list_names(self, node_name):
        """
        List every parameter of a node.

        :param node_name: e.g. ``controller``
        :returns: the names
        """
        response = self.call(self._clients_of(node_name)['list'], ListParameters.Request())
        return list(response.result.names)

    # ServerListener: parameters -----------------------------------------------------------
    def _requested(self, full_names):
        """Group requested names by node; none means the panel's list (or everything)."""
        by_node = {}
        if not full_names:
            full_names = list(self.config.panel_parameters)
            if not full_names:
                for node_name in self.clients:
                    try:
                        by_node[node_name] = self.list_names(node_name)
                    except CallError as error:
                        self._status(str(error), StatusLevel.Warning)
                return by_node
        for full_name in full_names:
            node_name, name = split_name(full_name)
            by_node.setdefault(node_name, []).append(name)
        return by_node

    def on_get_parameters(self, client, param_names, request_id=None):
        """
        Answer a client's getParameters from the owning nodes.

        :param client: the client
        :param param_names: ``/node.name`` names (none: the panel's list)
        :param request_id: echoed by the SDK
        :returns: the parameters that exist
        """
        result = []
        try:
            requested = self._requested(param_names)
        except ValueError as error:
            self._status(str(error), StatusLevel.Warning)
            return result
        for node_name, names in requested.items():
            try:
                values = self.get_values(node_name, names)
            except CallError as error:
                self._status(str(error), StatusLevel.Warning)
                continue
            for name, value in values.items():
                parameter = to_foxglove(f'/{node_name}.{name}', value)
                if parameter is not None:
                    result.append(parameter)
        return result

    def on_set_parameters(self, client, parameters, request_id=None):
        """
        Set parameters through the owning nodes; return what each node holds afterwards.

        A rejected change keeps the node's value, and its reason goes to the clients as a
        warning status.

        :param client: the client
        :param parameters: :class:`foxglove.Parameter` with their new values
        :param request_id: echoed by the SDK
        :returns: the parameters as the nodes hold them now
        """
        by_node = {}
        for parameter in parameters:
            try:
                node_name, name = split_name(parameter.name)
            except ValueError as error:
                self._status(str(error), StatusLevel.Warning)
                continue
            by_node.setdefault(node_name, []).append((name, parameter.get_value()))
        result = []
        for node_name, changes in by_node.items():
            try:
                result.extend(self._set_on(node_name, changes))
            except CallError as error:
                self._status(str(error), StatusLevel.Error)
        return result

    def _set_on(self, node_name, changes):
        names = [name for name, _ in changes]
        current = self.get_values(node_name, names)
        request = SetParameters.Request(parameters=[
            RosParameter(name=name, value=to_ros(value, current[name].type))
            for name, value in changes])
        response = self.call(self._clients_of(node_name)['set'], request)
        for (name, _), outcome in zip(changes, response.results):
            if not outcome.successful:
                message = f'/{node_name}.{name} not set: {outcome.reason}'
                self.node.get_logger().warning(message)
                self._status(message, StatusLevel.Warning)
        after = self.get_values(node_name, names)
        return [p for p in (to_foxglove(f'/{node_name}.{name}', value)
                            for name, value in after.items()) if p is not None]

    def on_parameters_subscribe(self, param_names):
        """
        Remember the names clients follow (``/parameter_events`` pushes them).

        :param param_names: ``/node.name`` names
        """
        with self.lock:
            self.subscribed.update(param_names)

    def on_parameters_unsubscribe(self, param_names):
        """
        Forget names no client follows any more.

        :param param_names: ``/node.name`` names
        """
        with self.lock:
            self.subscribed.difference_update(param_names)

    def on_parameter_event(self, event):
        """
        Push changed values of followed parameters to the clients.

        :param event: a :class:`rcl_interfaces.msg.ParameterEvent`
        """
        node_name = event.node.lstrip('/')
        with self.lock:
            followed = set(self.subscribed)
        changed = [to_foxglove(f'/{node_name}.{p.name}', p.value)
                   for p in list(event.new_parameters) + list(event.changed_parameters)
                   if f'/{node_name}.{p.name}' in followed]
        changed = [p for p in changed if p is not None]
        if changed and self.server is not None:
            self.server.publish_parameter_values(changed)

    # ServerListener: the connection graph ------------------------------------------------
    def on_connection_graph_subscribe(self):
        """Start publishing the connection graph (the node's timer does it)."""
        self.graph_subscribed = True

    def on_connection_graph_unsubscribe(self):
        """Stop publishing the connection graph."""
        self.graph_subscribed = False

    # services ---------------------------------------------------------------------------
    def services(self):
        """
        Return the Foxglove services: each managed node's services of ``NODE_SERVICES``.

        :returns: a list of :class:`foxglove.Service`
        """
        result = []
        for node_name in self.config.nodes:
            for service, type_name in NODE_SERVICES.get(node_name, ()):
                full_name = f'/{node_name}/{service}'
                srv = service_class(type_name)
                client = self._client(srv, full_name)
                result.append(Service(full_name, schema=service_schema(type_name),
                                      handler=self._handler(client, srv)))
        return result

    def _handler(self, client, srv):
        def handle(request):
            if srv.Request.get_fields_and_field_types():
                message = deserialize_message(bytes(request.payload), srv.Request)
            else:
                message = srv.Request()  # an empty request: its CDR has no member to read
            response = self.call(client, message)
            self.node.get_logger().info(f'{client.srv_name} called from the live view')
            return serialize_message(response)
        return handle

    def _status(self, message, level):
        self.node.get_logger().warning(message, throttle_duration_sec=1.0)
        if self.server is not None:
            self.server.publish_status(message, level)
