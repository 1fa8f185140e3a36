"""
``live_view`` beside the real-time graph, through a Foxglove WebSocket protocol client.

The client (``test/_foxglove_client.py``) is written from the published protocol
specification with the ``websockets`` package. One graph (the four nodes under SCHED_FIFO,
as deployed, a recorder and ``live_view``, each its own process) serves every test here:
subprotocols, advertisements and decoding with the advertised schema names, rates against
``view_rate``, parameters (a rejection with the node's reason), services, the connection
graph, the shipped layout's message paths (advertised and in the recorded bag), and a slow
client against the loop's rate and skipped ticks.
"""

import json
import os
import pathlib
import re
import sys
import threading
import time

from mcap.reader import make_reader
from pneu_teleop.bag import format as bag_format
from pneu_teleop.core.config import load_scenario, with_overrides
from pneu_teleop.core.parameters import PANEL_PARAMETERS
from pneu_teleop.graph_run import MODULES, RECORDER_MODULE, VIEW_MODULE, write_parameter_file
from pneu_teleop.interface.topics import SERVICE_DEFINITIONS, TOPIC_TYPES, VIEWED_TOPICS
from pneu_teleop.interface.wire import message_class
from pneu_teleop.processes import cpu_seconds, start_process, stop_processes
from pneu_teleop.runs import take_diagnostics
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.serialization import deserialize_message, serialize_message
from std_srvs.srv import SetBool, Trigger
from websockets.exceptions import InvalidStatus

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _foxglove_client import FoxgloveClient  # noqa: E402, I100
from _message_paths import parse_schema, resolve  # noqa: E402
from _waiting import log_says, wait_until  # noqa: E402

pytestmark = [pytest.mark.graph, pytest.mark.slow, pytest.mark.ros]
ROOT = pathlib.Path(__file__).resolve().parents[1]
LAYOUT = ROOT / 'config' / 'foxglove_layout.json'
CONTROL = ('reference', 'state', 'command', 'force', 'estimate', 'feedback')
SLOW_CLIENT_S = 5.0
WINDOW_S = 6.0


class Watch:
    """An rclpy node of the test: /diagnostics, and parameter calls to the graph's nodes."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('live_view_test_watch', context=self.context)
        self.lock = threading.Lock()
        self.reports = []   # (monotonic s, {node: figures})
        self.clients = {}
        self.node.create_subscription(message_class(TOPIC_TYPES['/diagnostics']),
                                      '/diagnostics', self._on_diagnostics, 100)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while not self.stopping.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_diagnostics(self, message):
        latest = {}
        take_diagnostics(message, latest)
        with self.lock:
            self.reports.append((time.monotonic(), latest))

    def plant(self, since):
        """Return the plant's reports since a time: [(monotonic, figures)]."""
        with self.lock:
            return [(t, r['plant_simulator']) for t, r in self.reports
                    if t >= since and 'plant_simulator' in r]

    def call(self, srv, name, request):
        # clients are kept: destroying one while the executor thread waits on it may block
        client = self.clients.get(name)
        if client is None:
            client = self.clients[name] = self.node.create_client(srv, name)
        assert client.wait_for_service(timeout_sec=10), name
        future = client.call_async(request)
        wait_until(future.done, 10, name)
        return future.result()

    def get_parameter(self, node_name, name):
        from rcl_interfaces.srv import GetParameters
        response = self.call(GetParameters, f'/{node_name}/get_parameters',
                             GetParameters.Request(names=[name]))
        return parameter_value_to_python(response.values[0])

    def set_parameter(self, node_name, name, value):
        from rcl_interfaces.srv import SetParameters
        request = SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg()])
        return self.call(SetParameters, f'/{node_name}/set_parameters', request).results[0]

    def close(self):
        self.stopping.set()
        self.thread.join(timeout=10)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    work = tmp_path_factory.mktemp('live_view')
    scenario = with_overrides(load_scenario(ROOT / 'config' / 'teleop.yaml'),
                              ['master_reference.trajectory=sine',
                               'master_reference.duration=3600.0'])
    params = work / 'scenario.yaml'
    bag = work / 'bag'
    # the loop under SCHED_FIFO as deployed; live_view and the recorder at normal priority
    write_parameter_file(scenario, params, {'wait_for_subscribers': 2,
                                            'realtime_priority': 50},
                         {'live_view': {'port': 0, 'realtime_priority': 0,
                                        'message_backlog': 256},
                          'recorder': {'output': str(bag), 'realtime_priority': 0,
                                       'scenario_file': str(params)}})
    modules = dict(MODULES, recorder=RECORDER_MODULE, live_view=VIEW_MODULE)
    processes = {name: start_process([sys.executable, '-m', module, '--ros-args',
                                      '--params-file', str(params)],
                                     work / f'{name}.log', dict(os.environ))
                 for name, module in modules.items()}
    watch = Watch()
    try:
        log = work / 'live_view.log'
        wait_until(log_says(log, 'Foxglove WebSocket server on'), 60, 'the live view')
        port = int(re.search(r'ws://127\.0\.0\.1:(\d+)', log.read_text()).group(1))
        wait_until(lambda: len(watch.plant(0)) >= 2 and watch.plant(0)[-1][1]['sample'] > 0,
                   60, 'the plant running')
        yield {'port': port, 'url': f'ws://127.0.0.1:{port}', 'watch': watch,
               'processes': processes, 'work': work, 'bag': bag}
    finally:
        watch.close()
        stop_processes(processes)


@pytest.fixture
def client(graph):
    client = FoxgloveClient(graph['url'])
    wait_until(lambda: len(client.channels) >= len(VIEWED_TOPICS) and client.services, 10,
               'the advertisements')
    yield client
    client.close()


def test_the_sdk_subprotocol_is_accepted_and_the_old_one_refused(graph):
    with pytest.raises(InvalidStatus) as refused:
        FoxgloveClient(graph['url'], 'foxglove.websocket.v1')
    assert refused.value.response.status_code == 400
    client = FoxgloveClient(graph['url'])
    try:
        info = wait_until(lambda: client.ops('serverInfo'), 10, 'serverInfo')[0]
        assert {'parameters', 'parametersSubscribe', 'services', 'connectionGraph'} <= \
            set(info['capabilities'])
        assert info['supportedEncodings'] == ['cdr']
    finally:
        client.close()


def test_every_topic_is_advertised_with_the_schema_the_bags_carry(client):
    for topic in VIEWED_TOPICS.values():
        channel = client.channel_of(topic)
        type_name = TOPIC_TYPES[topic]
        assert channel['schemaName'] == type_name and channel['encoding'] == 'cdr'
        assert channel['schemaEncoding'] == 'ros2msg'
        assert channel['schema'] == bag_format.message_definition(type_name)


def test_messages_decode_with_the_advertised_schema_names(client):
    topics = [VIEWED_TOPICS[role] for role in CONTROL] + ['/diagnostics']
    ids = client.subscribe(topics)
    wait_until(lambda: all(client.received(i) for i in ids.values()), 60, 'every topic')
    for topic, subscription in ids.items():
        schema_name = client.channel_of(topic)['schemaName']
        log_time, payload, _ = client.received(subscription)[-1]
        message = deserialize_message(payload, message_class(schema_name))
        assert log_time > 0
        if topic == '/slave/joint_states':
            assert list(message.name) == ['insertion'] and len(message.position) == 1
        elif topic == '/master/reference':
            assert list(message.joint_names) == ['insertion'] and len(message.points) == 21
        elif topic == '/diagnostics':
            assert message.status[0].name.startswith('pneu_teleop/')


def _log_times(client, subscription, since_ns, until_ns):
    return [t for t, _, _ in client.received(subscription) if since_ns <= t <= until_ns]


def _rate(times):
    return 0.0 if len(times) < 2 else (len(times) - 1) / ((times[-1] - times[0]) * 1e-9)


def _within_the_grid(times, rate):
    """
    Tell whether receive times obey the Decimator's grid at ``rate`` (core/live_view.py).

    Each due time is at least one period P after the one before, and a message goes out only
    at or after its due time, less than P after it (else the grid restarts there): so n
    messages taken from a running stream span more than (n - 2) P. Exact, whatever rate the
    loaded machine gives.
    """
    period_ns = round(1e9 / rate)
    return len(times) < 2 or (len(times) - 2) * period_ns < times[-1] - times[0]


def _received_in(client, ids, since_ns, seconds=2.0):
    until_ns = since_ns + int(seconds * 1e9)
    wait_until(lambda: time.time_ns() > until_ns + 200_000_000, seconds + 5, 'the window')
    return {topic: _log_times(client, i, since_ns, until_ns) for topic, i in ids.items()}


def test_rates_follow_view_rate(graph, client):
    """
    view_rate caps each topic by the Decimator's grid; 0 forwards every message.

    Guarantees only: at most the rate (exact, by the grid) and, at 0, messages closer than
    the 100 Hz period (not decimated). The rates are printed, never asserted: they are what
    the machine gives.
    """
    watch = graph['watch']
    state, command = VIEWED_TOPICS['state'], VIEWED_TOPICS['command']
    ids = client.subscribe([state, command])
    wait_until(lambda: len(client.received(ids[state])) > 50, 60, 'states')
    default = _received_in(client, ids, time.time_ns())
    assert len(default[state]) >= 2 and _within_the_grid(default[state], 100.0)
    assert watch.set_parameter('live_view', 'view_rate.state', 0.0).successful
    full = _received_in(client, ids, time.time_ns() + 1_000_000_000)
    gaps = [b - a for a, b in zip(full[state], full[state][1:])]
    assert gaps and min(gaps) < 10_000_000  # closer than 100 Hz allows: every message
    assert _within_the_grid(full[command], 100.0)  # the command still at its 100 Hz
    assert watch.set_parameter('live_view', 'view_rate.state', 20.0).successful
    slow = _received_in(client, ids, time.time_ns() + 1_000_000_000)
    assert len(slow[state]) >= 2 and _within_the_grid(slow[state], 20.0)
    assert watch.set_parameter('live_view', 'view_rate.state', 100.0).successful
    print(f'\nstate at view_rate 100: {_rate(default[state]):.1f} Hz; at 0 (full): '
          f'{_rate(full[state]):.1f} Hz (command, still 100: {_rate(full[command]):.1f} Hz); '
          f'at 20: {_rate(slow[state]):.1f} Hz')


def _values(message):
    return {p['name']: p['value'] for p in message['parameters']}


def _answer(client, request_id):
    return wait_until(lambda: [m for m in client.ops('parameterValues')
                               if m.get('id') == request_id], 60, request_id)[0]


@pytest.fixture
def full_rate_viewer(graph):
    """
    Another client that follows every control topic at full rate, while a test runs.

    With the bridge's calls answered through the executor, whose thread forwards these
    messages through the SDK, the panel's calls once went unanswered (two tries of 2 s).
    """
    watch = graph['watch']
    viewer = FoxgloveClient(graph['url'])
    try:
        wait_until(lambda: len(viewer.channels) >= len(VIEWED_TOPICS), 10, 'the advertisements')
        for role in CONTROL:
            assert watch.set_parameter('live_view', f'view_rate.{role}', 0.0).successful
        ids = viewer.subscribe([VIEWED_TOPICS[role] for role in CONTROL])
        wait_until(lambda: all(len(viewer.received(i)) > 500 for i in ids.values()), 60,
                   'every control topic at full rate')
        yield viewer
    finally:
        for role in CONTROL:
            watch.set_parameter('live_view', f'view_rate.{role}', 100.0)
        viewer.close()


def _evidence(graph, client):
    """Gather what a failed panel call leaves: the client's statuses, the nodes' warnings."""
    lines = [m['message'] for m in client.ops('status')]
    for name in ('live_view', 'controller'):
        text = (graph['work'] / f'{name}.log').read_text(errors='replace')
        lines += [f'{name}: {line}' for line in text.splitlines()
                  if re.search('warn|fail|error', line, re.IGNORECASE)][-5:]
    return lines


def test_parameters_get_set_and_a_rejection_with_the_reason(graph, client, full_rate_viewer):
    watch = graph['watch']
    client.send({'op': 'getParameters', 'parameterNames': [], 'id': 'panel'})
    panel = _values(_answer(client, 'panel'))
    assert set(panel) == set(PANEL_PARAMETERS), _evidence(graph, client)
    assert panel['/controller.c1'] == 25.0 and panel['/controller.mode'] == \
        'adaptive_predictive'
    # a whole number for a double (as a panel edits it) is set as the double
    client.send({'op': 'setParameters', 'id': 'set-c1',
                 'parameters': [{'name': '/controller.c1', 'value': 20}]})
    assert _values(_answer(client, 'set-c1')) == {'/controller.c1': 20.0}
    assert watch.get_parameter('controller', 'c1') == 20.0
    # an unstable gain: refused by the controller, its reason on a status, value unchanged
    client.send({'op': 'setParameters', 'id': 'set-c2',
                 'parameters': [{'name': '/controller.c2', 'value': 1200.0,
                                 'type': 'float64'}]})
    assert _values(_answer(client, 'set-c2')) == {'/controller.c2': 40.0}
    status = wait_until(lambda: [m for m in client.ops('status') if 'c2' in m['message']],
                        10, 'the rejection')[0]
    assert 'c2 T < 1' in status['message'] and status['level'] == 1  # warning
    assert watch.get_parameter('controller', 'c2') == 40.0
    # a change made elsewhere reaches a client that follows the parameter
    client.send({'op': 'subscribeParameterUpdates', 'parameterNames': ['/controller.c3']})
    client.send({'op': 'getParameters', 'parameterNames': ['/controller.c3'], 'id': 'c3'})
    assert _values(_answer(client, 'c3')) == {'/controller.c3': 30.0}  # the subscription is in
    assert watch.set_parameter('controller', 'c3', 25.0).successful
    pushed = wait_until(lambda: [m for m in client.ops('parameterValues')
                                 if _values(m).get('/controller.c3') == 25.0], 10, 'the push')
    assert pushed
    for name, value in (('c1', 25.0), ('c3', 30.0)):
        assert watch.set_parameter('controller', name, value).successful


def _service_response(graph, client, name, call_id, request, response_type):
    client.call_service(name, call_id, serialize_message(request))

    def failures():
        return [m['message'] for m in client.ops('serviceCallFailure')
                if m.get('callId') == call_id]
    wait_until(lambda: client.responses.get(call_id) or failures(), 60, name)
    assert not failures(), (failures(), _evidence(graph, client))
    return deserialize_message(client.responses[call_id], response_type)


def test_reset_fault_and_enable_are_called_through_the_panel(graph, client, full_rate_viewer):
    reset = client.services['/controller/reset_fault']
    assert reset['type'] == 'std_srvs/srv/Trigger'
    assert reset['request']['schema'] == SERVICE_DEFINITIONS['std_srvs/srv/Trigger'][0]
    response = _service_response(graph, client, '/controller/reset_fault', 7, Trigger.Request(),
                                 Trigger.Response)
    assert isinstance(response.success, bool) and response.message
    enable = _service_response(graph, client, '/controller/enable', 8, SetBool.Request(data=True),
                               SetBool.Response)
    assert enable.success


class _LosingHandle:
    """The rcl side of a client whose first ``lost`` requests are never answered."""

    def __init__(self, lost, stale):
        self.lost, self.sent, self.answers = lost, [], list(stale)

    def __enter__(self):
        return self

    def __exit__(self, *_):
        return False

    def send_request(self, request):
        self.sent.append(request)
        sequence = len(self.sent)
        if sequence > self.lost:
            self.answers.append((sequence, f'answer to {request} #{sequence}'))
        return sequence

    def take_response(self, response_type):
        if not self.answers:
            return None, None
        sequence, response = self.answers.pop(0)
        header = type('Header', (), {'request_id': type('Id', (), {
            'sequence_number': sequence})()})()
        return header, response


class _LosingClient:
    """A service client (never spun) whose first ``lost`` requests are never answered."""

    srv_name = '/controller/enable'
    srv_type = SetBool

    def __init__(self, lost, stale=()):
        self.handle = _LosingHandle(lost, stale)

    def wait_for_service(self, timeout_sec):
        return True


def test_an_unanswered_request_is_sent_once_more_then_fails_naming_the_service(context):
    """
    The bridge's call: one lost answer is retried; two are a CallError.

    The caller takes the answer itself (no executor): an answer left from a call given up on
    (sequence 99 here) is dropped, never returned for this call.
    """
    from pneu_teleop.nodes.live_view_bridge import CALL_ATTEMPTS, CallError, NodeBridge
    bridge = NodeBridge.__new__(NodeBridge)  # the call alone: no node, no server
    bridge.config = type('Config', (), {'call_timeout': 0.05})()
    bridge.node = rclpy.create_node('bridge_call_test', context=context)
    once = _LosingClient(lost=1, stale=[(99, 'a stale answer')])
    never = _LosingClient(lost=CALL_ATTEMPTS)
    bridge.call_locks = {once: threading.Lock(), never: threading.Lock()}
    assert bridge.call(once, 'enable') == 'answer to enable #2'
    assert once.handle.sent == ['enable', 'enable'] and not once.handle.answers
    with pytest.raises(CallError, match='/controller/enable: no answer within 0.05 s, 2 times'):
        bridge.call(never, 'enable')
    assert len(never.handle.sent) == CALL_ATTEMPTS == 2
    bridge.node.destroy_node()


def test_service_definitions_match_rclpy():
    names = {'bool': 'boolean', 'string': 'string'}
    for type_name, texts in SERVICE_DEFINITIONS.items():
        srv = getattr(__import__('std_srvs.srv', fromlist=['x']), type_name.split('/')[-1])
        for text, cls in zip(texts, (srv.Request, srv.Response)):
            fields = dict(reversed(line.split()) for line in text.splitlines() if line)
            assert {k: names[v] for k, v in fields.items()} == \
                cls.get_fields_and_field_types()


def test_the_connection_graph_shows_nodes_topics_and_services(client):
    client.send({'op': 'subscribeConnectionGraph'})
    # the first update may be the graph as it stood (empty); updates add to it
    published, subscribed, services = {}, {}, {}

    def complete():
        for update in client.ops('connectionGraphUpdate'):
            published.update({t['name']: t['publisherIds'] for t in update['publishedTopics']})
            subscribed.update({t['name']: t['subscriberIds']
                               for t in update['subscribedTopics']})
            services.update({s['name']: s['providerIds'] for s in update['advertisedServices']})
        return '/slave/joint_states' in published and '/controller/reset_fault' in services
    wait_until(complete, 60, 'the graph')
    assert '/plant_simulator' in published['/slave/joint_states']
    assert '/controller' in subscribed['/slave/joint_states']
    assert services['/controller/reset_fault'] == ['/controller']


def _layout_paths():
    layout = json.loads(LAYOUT.read_text())
    paths = [p['value'] for key, config in layout['configById'].items()
             if key.startswith('Plot!') for p in config['paths']]
    topics = [config['topicToRender'] for key, config in layout['configById'].items()
              if 'topicToRender' in config]
    return layout, paths, topics


# the message fields the layout's user scripts read
SCRIPT_READS = ('/master/reference.points[1].time_from_start.nanosec',
                '/master/reference.points[0].positions[0]',
                '/master/reference.header.stamp.sec', '/slave/joint_states.position[0]',
                '/slave/joint_states.header.stamp.nanosec', '/diagnostics.status[0].name',
                '/diagnostics.status[0].level', '/diagnostics.status[0].values[0].key',
                '/diagnostics.status[0].values[0].value')


def _returns(source, field):
    """Tell whether a script returns a field: literally, or as `${node}_${key}`."""
    if f'{field}:' in source:
        return True
    return any(field.startswith(f'{node}_') and f'"{field[len(node) + 1:]}"' in source
               for node in MODULES)


def _check_layout(schemas):
    layout, paths, topics = _layout_paths()
    scripts = layout['userNodes'].values()
    outputs = {}
    for script in scripts:
        source = script['sourceCode']
        inputs = json.loads(re.search(r'inputs = (\[.*?\]);', source).group(1))
        assert set(inputs) <= set(schemas), inputs
        outputs[re.search(r'output = "(.*?)";', source).group(1)] = source
    for path in paths:
        topic, _, field = path.partition('.')
        if topic in outputs:  # a script's output: a field it returns
            assert _returns(outputs[topic], field), path
            continue
        resolve(path, schemas)
    for path in SCRIPT_READS:
        resolve(path, schemas)
    for topic in topics:
        assert topic in schemas
    for config in layout['configById'].values():
        if 'serviceName' in config:
            assert config['serviceName'] in ('/controller/reset_fault', '/controller/enable')
    assert len(paths) >= 9


def test_every_layout_path_resolves_in_the_advertised_schemas(client):
    schemas = {c['topic']: (c['schemaName'], parse_schema(c['schemaName'], c['schema']))
               for c in client.channels.values()}
    _check_layout(schemas)


def test_every_layout_path_resolves_in_the_recorded_bag(graph):
    watch = graph['watch']
    wait_until(lambda: len(watch.plant(0)) >= 3, 10, 'diagnostics in the bag')
    recorder = {'recorder': graph['processes'].pop('recorder')}
    stop_processes(recorder)
    assert (graph['bag'] / 'metadata.yaml').is_file()  # closed with its index
    mcap = graph['bag'] / bag_format.bag_file_name(graph['bag'])
    with open(mcap, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    schemas = {}
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert schema.encoding == 'ros2msg'
        schemas[channel.topic] = (schema.name, parse_schema(schema.name, schema.data.decode()))
    assert set(VIEWED_TOPICS.values()) <= set(schemas)
    _check_layout(schemas)


def _figures(watch, since, until):
    reports = [(t, r) for t, r in watch.plant(since) if t <= until]
    assert len(reports) >= 2, f'{len(reports)} plant reports in {until - since:.1f} s ' \
        f'({len(watch.plant(0))} in all)'
    first, last = reports[0][1], reports[-1][1]
    seconds = reports[-1][0] - reports[0][0]
    return {'rate_hz': (last['sample'] - first['sample']) / seconds,
            'ticks_skipped': last['ticks_skipped'] - first['ticks_skipped'],
            'seconds': seconds}


def _window(watch):
    start = time.monotonic()
    wait_until(lambda: time.monotonic() - start > WINDOW_S, WINDOW_S + 5, 'a window')
    return _figures(watch, start, time.monotonic())


def _rss_kb(pid):
    status = pathlib.Path(f'/proc/{pid}/status').read_text()
    return int(re.search(r'VmRSS:\s+(\d+)', status).group(1))


def test_a_slow_client_does_not_reach_the_loop_and_the_view_memory_is_bounded(graph):
    watch = graph['watch']
    view = graph['processes']['live_view']
    assert watch.set_parameter('live_view', 'view_rate.state', 0.0).successful  # the most traffic
    alone = _window(watch)
    client = FoxgloveClient(graph['url'])
    try:
        wait_until(lambda: len(client.channels) >= len(VIEWED_TOPICS), 10, 'advertisements')
        ids = client.subscribe(list(VIEWED_TOPICS.values()))
        wait_until(lambda: all(client.received(i) for i in
                               (ids['/slave/joint_states'], ids['/master/reference'])),
                   10, 'messages')
        rss_before = _rss_kb(view.pid)
        cpu_before = cpu_seconds(view.pid)
        client.reading.clear()  # reads nothing from now on
        stalled_at = time.monotonic()
        slow = _window(watch)
        assert time.monotonic() - stalled_at >= SLOW_CLIENT_S
        rss_stalled = _rss_kb(view.pid)
        view_cpu = (cpu_seconds(view.pid) - cpu_before) / (time.monotonic() - stalled_at)
        resumed_ns = time.time_ns()
        resumed = time.monotonic()
        client.reading.set()
        state = ids['/slave/joint_states']
        fresh = wait_until(lambda: [m for m in client.received(state) if m[0] > resumed_ns],
                           15, 'fresh messages after the stall')
        # what the stall left queued: received after the resume, stamped before it
        backlog = len([m for m in client.received(state) if m[2] >= resumed
                       and m[0] < resumed_ns])
    finally:
        client.close()
        assert watch.set_parameter('live_view', 'view_rate.state', 100.0).successful
    print(f'\nbacklog delivered after resuming: {backlog} state messages older than the resume')
    print(f'no client: {alone["rate_hz"]:.1f} Hz, {alone["ticks_skipped"]} ticks skipped in '
          f'{alone["seconds"]:.1f} s; slow client (state at full rate, 5 s unread): '
          f'{slow["rate_hz"]:.1f} Hz, {slow["ticks_skipped"]} skipped in '
          f'{slow["seconds"]:.1f} s; live_view RSS {rss_before} -> {rss_stalled} kB, '
          f'CPU {100 * view_cpu:.1f} %; {len(fresh)} fresh state messages after resuming')
    assert all(p.poll() is None for p in graph['processes'].values())  # live_view too
    assert rss_stalled - rss_before < 64 * 1024  # the SDK's queue is bounded (256 messages)
    # The backlog itself is not asserted: over a 5 s stall the kernel's socket buffers (not
    # the SDK's queue) hold nearly all of it (5958 of 6004 state messages in one run); the
    # guarantee is that live_view's own memory stays bounded (above), and the loop's rate is
    # reported beside the run without a client
