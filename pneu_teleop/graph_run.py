"""
``pneu-teleop run``: start the ROS 2 graph of a scenario, observe it, stop it, score it.

The scenario file plus ``--set`` overrides is written to one ROS 2 parameter file, which
every node reads (``--ros-args --params-file``), so the graph is configured exactly as the
offline simulator. The nodes run one process each (as ``ros2 run`` would) or composed in one
process (:mod:`pneu_teleop.nodes.graph`). An observer node in this process subscribes to the
control topics and ``/diagnostics``; the plant starts once every reader of its state has
subscribed (:func:`state_readers`). The run ends after the scenario's samples
(lockstep) or its duration of wall-clock time (real time); then every process gets SIGINT
(each publishes its safe output), and any that has not exited after a grace period is
killed and its Fast DDS shared-memory files are cleaned.
"""

import functools
import os
import pathlib
import sys
import tempfile
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from pneu_teleop.core.config import parameter_file_text
from pneu_teleop.core.parameters import NODES
from pneu_teleop.interface.qos import MATCH_SETTLE_S
from pneu_teleop.interface.stamps import to_ns
from pneu_teleop.interface.topics import TOPICS
from pneu_teleop.interface.wire import PressureCodec, StateCodec, WindowCodec, WrenchCodec
from pneu_teleop.interrupt import INTERRUPT
from pneu_teleop.nodes.qos import record_qos
from pneu_teleop.processes import cpu_seconds, kill_processes, stop_processes
from pneu_teleop.runs import (  # noqa: F401 GraphRun re-exported
    assemble, GraphRun, RunSamples, take_diagnostics)
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.task import Future
from sensor_msgs.msg import FluidPressure, JointState
from trajectory_msgs.msg import JointTrajectory

MODULES = {name: f'pneu_teleop.nodes.{name}' for name in NODES}
_NEVER = Future()
RECORDER_MODULE = 'pneu_teleop.nodes.recorder'
VIEW_MODULE = 'pneu_teleop.nodes.live_view'


# a lockstep run may take this many times its simulated duration (a loaded machine)
LOCKSTEP_SLOWDOWN = 20
# after the run, wait past one /diagnostics period (1 s), so every node's last figures arrive
LAST_DIAGNOSTICS_S = 1.2
# lockstep: seconds for the streams to complete after the last command (a lost sample is
# repaired on the writer's next heartbeat, every 3 s by Fast DDS's default)
REPAIR_S = 10.0


class GraphError(RuntimeError):
    """The graph did not start, did not finish, or left something behind."""


def write_parameter_file(scenario, path, extra, node_extra=None):
    """
    Write a scenario (file and overrides as given) as one ROS 2 parameter file.

    :param scenario: the :class:`~pneu_teleop.core.config.Scenario`
    :param path: where to write
    :param extra: {parameter: value} for every node (run settings such as lockstep)
    :param node_extra: {node: {parameter: value}} for single nodes
    """
    pathlib.Path(path).write_text(parameter_file_text(scenario, extra, node_extra),
                                  encoding='utf-8')


class Observer:
    """
    Subscribe to the graph's topics and keep every sample.

    :param context: the rclpy context
    :param lean: subscribe only to the state and the command (a recorded run is scored from
        its bag; the observer then only gates the start and sees the end)
    :param lockstep: the graph runs in lockstep (readers keep 20 s of samples)
    :param forces: also the measured and the reflected force (for plots): every topic the
        observer takes costs the graph a delivery to another process per sample, a third of
        the lockstep speed for all six
    """

    def __init__(self, context, lean=False, forces=True, lockstep=False):
        self.node = rclpy.create_node('pneu_teleop_run_observer', context=context)
        self.samples = RunSamples()
        self.states = self.samples.states
        self.commands = self.samples.commands
        self.estimates = self.samples.estimates
        self.references = self.samples.references
        self.forces = self.samples.forces
        self.command_log = []
        self.diagnostics = {}
        self.lean = lean
        node = self.node
        self.state_subscription = None
        self.ready_since = None
        self.state_codec, self.pressure_codec = StateCodec(), PressureCodec()
        self.wrench_codec = WrenchCodec()
        self.window_codec = WindowCodec(1, 1)
        self.qos = qos = record_qos(lockstep)
        self.recorded = [
            node.create_subscription(FluidPressure, TOPICS['command'], self._on_command,
                                     qos, raw=True)]
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        if lean:
            return
        self.recorded.append(node.create_subscription(
            WrenchStamped, TOPICS['estimate'], self._wrench_into(self.estimates), qos, raw=True))
        self.recorded.append(node.create_subscription(
            JointTrajectory, TOPICS['reference'], self._on_reference, qos, raw=True))
        if not forces:
            return
        self.recorded.append(node.create_subscription(
            WrenchStamped, TOPICS['feedback'], self._wrench_into(self.samples.feedback), qos,
            raw=True))
        self.recorded.append(node.create_subscription(
            WrenchStamped, TOPICS['force'], self._wrench_into(self.forces), qos, raw=True))

    def poll_ready(self):
        """
        Subscribe to the state once every other recorded subscription is matched.

        The plant starts when its state has enough matched subscribers, this one included;
        holding this subscription back until the observer's other subscriptions are matched
        to the controller's, master's and reflector's publishers (plus a settling time) means
        no sample is published before the observer can receive it. Discovery between two
        processes can otherwise lag by one announcement period (about 3 s here), and a
        discovered endpoint is not yet a matched one.

        :returns: True once subscribed
        """
        if self.state_subscription is not None:
            return True
        if all(subscription.get_publisher_count() >= 1 for subscription in self.recorded):
            now = time.monotonic()
            self.ready_since = self.ready_since or now
            if now - self.ready_since >= MATCH_SETTLE_S:
                self.state_subscription = self.node.create_subscription(
                    JointState, TOPICS['state'], self._on_state, self.qos, raw=True)
        else:
            self.ready_since = None
        return False

    def reached(self, last_stamp):
        """
        Tell whether every stream the run is scored on has its sample at ``last_stamp``.

        Reliable readers deliver in order: a sample lost on the way holds the later ones back
        until the writer repairs it, on its next heartbeat (seconds, at the end of a run). So
        the last command alone does not mean the estimates and windows before it are here.

        :param last_stamp: the stamp of the run's last sample (ns)
        :returns: True when the state, the command and (unless lean) the estimate and the
            reference window have reached it
        """
        streams = [self.states, self.commands]
        if not self.lean:
            streams.append(self.estimates)
            if not self.references or max(r[0] for r in self.references[-2:]) < last_stamp:
                return False
        return all(stream and max(stream) >= last_stamp for stream in streams)

    def _on_state(self, data):
        decoded = self.state_codec.decode(data)
        if decoded is not None:
            self.states[decoded[0]] = decoded[1:]

    def _wrench_into(self, target):
        # a closure of one argument: rclpy reads a callback's arity (no default arguments)
        def take(data):
            decoded = self.wrench_codec.decode(data)
            if decoded is not None:
                target[decoded[0]] = decoded[1]
        return take

    def _on_command(self, data):
        decoded = self.pressure_codec.decode(data)
        if decoded is not None:
            self.commands[decoded[0]] = decoded[1]
            self.command_log.append((time.monotonic(), decoded[1], decoded[0]))

    def _on_reference(self, data):
        decoded = self.window_codec.decode(data)
        if decoded is not None:
            self.references.append((decoded[0], list(decoded[1])))

    def _on_diagnostics(self, message):
        take_diagnostics(message, self.diagnostics)


def run_graph(scenario, lockstep=False, composed=False, duration=None, log_dir=None,
              startup_timeout=60.0, extra_parameters=None, node_parameters=None,
              progress=None, record=None, observe_forces=False, started=None, hosts=None,
              params_files=(), view=None):
    """
    Run a scenario's ROS 2 graph and observe it.

    :param scenario: the :class:`~pneu_teleop.core.config.Scenario`
    :param lockstep: deterministic sim-time run (else real time at 1 kHz)
    :param composed: all nodes in one process (else one process per node)
    :param duration: seconds to run (default: the scenario's duration)
    :param log_dir: where the parameter file and the nodes' logs go (default: a temp dir)
    :param startup_timeout: seconds allowed until the first state arrives
    :param extra_parameters: {name: value} added for every node
    :param node_parameters: {node: {name: value}} added for single nodes
    :param progress: ``None`` or a function ``progress(done, total)`` in samples
    :param record: a bag directory: run the ``recorder`` too (its own process) and score
        the run from the bag
    :param observe_forces: without ``record``, also observe the measured and reflected
        forces (``GraphRun.force``, ``feedback``; NaN otherwise), as plots need
    :param started: ``None`` or a function called once the first state has arrived
    :param hosts: ``None`` (one host) or a :class:`~pneu_teleop.graph_hosts.HostsLayout`:
        the nodes on two hosts joined by an emulated link (``GraphRun.link``: its figures)
    :param params_files: the user's parameter files, given to every node in order before
        the run's own file (which holds the same values merged, plus the run settings)
    :param view: ``None``, or the ``live_view`` parameters ({name: value}): run it too (its
        own process), serving the graph to Foxglove
    :returns: a :class:`GraphRun`
    :raises GraphError: when the graph does not start or does not finish in time
    """
    from pneu_teleop.graph_hosts import open_layout
    # the observer (this thread, and the DDS threads its participant starts) is on the
    # slave's host for the whole run: it takes the state and the command where the plant is
    with open_layout(hosts) as layout, layout.observer_host():
        run = _run_graph(scenario, lockstep, composed, duration, log_dir, startup_timeout,
                         extra_parameters, node_parameters, progress, record, observe_forces,
                         started, layout, params_files, view)
    run.link = layout.report()
    return run


def _run_graph(scenario, lockstep, composed, duration, log_dir, startup_timeout,
               extra_parameters, node_parameters, progress, record, observe_forces, started,
               layout, params_files, view):
    """Run the graph on the layout's hosts (see :func:`run_graph`)."""
    duration = scenario.reference.duration if duration is None else duration
    work = pathlib.Path(log_dir or tempfile.mkdtemp(prefix='pneu_teleop_run_'))
    work.mkdir(parents=True, exist_ok=True)
    if view is not None:
        node_parameters = {**(node_parameters or {}), 'live_view': dict(view)}
    params_file, record = _write_parameters(scenario, work, lockstep, record, extra_parameters,
                                            node_parameters, view is not None)
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ros_args = ['--ros-args']
    for path in list(params_files) + [params_file]:
        ros_args += ['--params-file', str(pathlib.Path(path).absolute())]
    groups = {'graph': 'pneu_teleop.nodes.graph'} if composed else dict(MODULES)
    if record:
        groups['recorder'] = RECORDER_MODULE  # its own process: it never blocks the loop
    if view is not None:
        groups['live_view'] = VIEW_MODULE  # its own process: a slow browser never reaches it
    context = rclpy.Context()
    rclpy.init(context=context)
    observer = Observer(context, lean=bool(record), forces=observe_forces, lockstep=lockstep)
    executor = EventsExecutor(context=context)
    executor.add_node(observer.node)
    processes = {}
    deaths = {}  # real time: nodes that died during the run (the others went on)
    INTERRUPT.install()
    # a second Ctrl-C kills the nodes, through the orderly stop below too
    with INTERRUPT.cleanup(functools.partial(kill_processes, processes)):
        try:
            for name, module in groups.items():
                processes[name] = layout.start(name, [sys.executable, '-m', module] + ros_args,
                                               work / f'{name}.log', env)
            wait_for(executor, processes, work,
                     lambda: layout.check() or observer.poll_ready() and observer.states,
                     startup_timeout, 'the first state')
            layout.started()
            if started is not None:
                started()
            speed, cpu = _observe(executor, processes, work, observer, scenario, lockstep,
                                  duration, startup_timeout, progress, deaths, layout)
        finally:
            codes = stop_processes(processes)
            executor.shutdown()
            observer.node.destroy_node()
            rclpy.try_shutdown(context=context)
            INTERRUPT.restore()
    run = assemble(scenario, observer.samples, lockstep, duration)
    run.metrics_source = 'the run observer'
    if record:
        run = _from_bag(record, duration, run, work)
    run.timing = dict(observer.diagnostics)
    run.exit_codes = codes
    run.deaths = deaths
    run.cpu_percent = cpu
    run.speed = speed
    return run


def state_readers(record, view):
    """
    Count the readers of the plant's state that must be matched before its sample 0.

    The controller, the master (in lockstep for every state, in real time for its first one,
    with a device too) and the run observer; the recorder and the live view when they run. A
    count one short let the plant start before the recorder, which subscribes to the state
    last, and the bag missed the first samples.

    :param record: the run is recorded
    :param view: the live view runs
    :returns: the plant's ``wait_for_subscribers``
    """
    return 3 + int(bool(record)) + int(bool(view))


def _write_parameters(scenario, work, lockstep, record, extra_parameters, node_parameters,
                      view):
    """Write the run's one parameter file; return it and the bag directory (absolute)."""
    params_file = work / 'scenario.yaml'
    extra = {'lockstep': lockstep, 'use_sim_time': lockstep,
             'wait_for_subscribers': state_readers(record, view)}
    extra.update(extra_parameters or {})
    node_parameters = {name: dict(values) for name, values in (node_parameters or {}).items()}
    if record:
        record = pathlib.Path(record).absolute()
        node_parameters.setdefault('recorder', {}).update(
            output=str(record), scenario_file=str(params_file))
    write_parameter_file(scenario, params_file, extra, node_parameters)
    return params_file, record


def _observe(executor, processes, work, observer, scenario, lockstep, duration,
             startup_timeout, progress, deaths, layout):
    """Observe the running graph to its end; return (lockstep speed or None, CPU %)."""
    samples = round(duration / scenario.sample_period)
    cpu_start = {name: cpu_seconds(p.pid) for name, p in processes.items()}
    own_start = time.process_time()
    wall_start = time.monotonic()
    if lockstep:
        period_ns = to_ns(scenario.sample_period)

        def finished():
            if progress is not None:
                progress(len(observer.commands), samples)
            return bool(observer.commands) and \
                max(observer.commands) >= (samples - 1) * period_ns
        wait_for(executor, processes, work, finished,
                 startup_timeout + LOCKSTEP_SLOWDOWN * duration, f'{samples} lockstep samples')
        wait_for(executor, processes, work, lambda: observer.reached((samples - 1) * period_ns),
                 REPAIR_S, 'the last sample of every stream')
    else:
        end = time.monotonic() + duration
        wait_for(executor, processes, work, lambda: layout.check() or time.monotonic() >= end,
                 duration + 10.0, 'the end of the run', deaths=deaths)
    elapsed = time.monotonic() - wall_start
    speed = samples * scenario.sample_period / elapsed if lockstep else None
    cpu = {name: 100.0 * (cpu_seconds(p.pid) - cpu_start[name]) / elapsed
           for name, p in processes.items()
           if cpu_start[name] is not None and cpu_seconds(p.pid) is not None}
    cpu['observer'] = 100.0 * (time.process_time() - own_start) / elapsed
    last_diagnostics = time.monotonic() + LAST_DIAGNOSTICS_S
    wait_for(executor, processes, work, lambda: time.monotonic() >= last_diagnostics,
             5.0, 'diagnostics', deaths=None if lockstep else deaths)
    return speed, cpu


def wait_for(executor, processes, work, done, timeout, what, deaths=None):
    """
    Spin the observer until ``done()``; a node that exits meanwhile is an error.

    :param deaths: when given (a real-time run under way), a node that exits is reported
        at once on stderr and noted here ({name: exit code}) instead, and the others keep
        running: on hardware the valve driver goes on when the controller dies
    :raises GraphError: a node exited (without ``deaths``), or the timeout passed
    """
    deadline = time.monotonic() + timeout
    while not done():
        INTERRUPT.check()
        for name, process in processes.items():
            if process.poll() is None or (deaths is not None and name in deaths):
                continue
            log = (work / f'{name}.log').read_text(encoding='utf-8', errors='replace')
            tail = ' | '.join(log.strip().splitlines()[-3:])
            if deaths is None:
                raise GraphError(f'{name} exited with code {process.returncode} while waiting '
                                 f'for {what}: {tail}')
            deaths[name] = process.returncode
            sys.stderr.write(f'pneu-teleop: {name} exited with code {process.returncode}; '
                             f'the other nodes keep running ({tail})\n')
        if time.monotonic() > deadline:
            raise GraphError(f'timed out after {timeout:.0f} s waiting for {what} '
                             f'(logs in {work})')
        # with a timeout: this rclpy's EventsExecutor would block for good without one
        executor.spin_until_future_complete(_NEVER, timeout_sec=0.05)


def _from_bag(record, duration, observed, work):
    """Score a recorded run from its bag (the observer's figures if the recording failed)."""
    from pneu_teleop.bag.analysis import analyze
    from pneu_teleop.bag.format import BagError
    try:
        run, _, report = analyze(record, duration)
    except BagError as error:
        log = (work / 'recorder.log').read_text(encoding='utf-8', errors='replace')
        tail = ' | '.join(log.strip().splitlines()[-2:])
        observed.metrics_source = f'the run observer (the bag failed: {error}; {tail})'
        return observed
    run.metrics_source = f'the bag {record}'
    run.recorded_messages = sum(report['counts'].values())
    run.bag_report = report
    return run
