"""
``pneu-teleop simulate --record DIR``: an offline run written in the graph's bag layout.

Each sample k gets the messages the lockstep graph would publish for it, encoded by the
nodes' own codecs, with ``log_time = publish_time = k T`` (sim time from 0) and
``sequence = k + 1``: the master's window (``preview_steps + 1`` points from the same
:class:`~pneu_teleop.core.reference.Reference`), the plant's state (effort = A times the
pressure applied over the previous sample, as the plant node publishes it) and force, the
controller's command and estimate, and the reflector's output (the core
:class:`~pneu_teleop.core.reflector.ForceReflector`, stepped once per sample); with
``delay_adaptation`` on, the controller's delay estimate too (x the estimate, y its
confidence, z the N in use). So ``pneu-teleop analyze`` reads offline and ROS runs alike.
"""

import datetime
import socket

from pneu_teleop.bag import format as bag_format
from pneu_teleop.bag.writer import BagWriter
from pneu_teleop.core.reference import Reference
from pneu_teleop.core.reflector import ForceReflector
from pneu_teleop.interface import qos
from pneu_teleop.interface.stamps import to_ns
from pneu_teleop.interface.topics import DELAY_ESTIMATE, TOPIC_TYPES, TOPICS
from pneu_teleop.interface.wire import PressureCodec, StateCodec, Vector3Codec, WindowCodec, \
    WrenchCodec


def _qos():
    return [bag_format.qos_profile(depth=qos.PUBLISH.depth)]


def record_simulation(result, bag_dir, parameter_text, flush_every=1000):
    """
    Write an offline run as a bag.

    :param result: the :class:`~pneu_teleop.core.simulation.SimulationResult`
    :param bag_dir: the bag directory to create (never overwritten)
    :param parameter_text: the scenario as a ROS 2 parameter file (stored in the bag)
    :param flush_every: samples per chunk
    :returns: the metadata document written
    :raises BagExistsError: when ``bag_dir`` exists
    """
    scenario, runs = result.scenario, result.trajectories
    period_ns = to_ns(scenario.sample_period)
    preview = scenario.reference.preview_steps
    reference = Reference(scenario.reference)
    window_codec = WindowCodec(preview + 1, period_ns)
    state_codec, pressure_codec, wrench_codec = StateCodec(), PressureCodec(), WrenchCodec()
    reflector = ForceReflector(scenario.reflector)
    area = scenario.plant.piston_area
    writer = BagWriter(bag_dir)
    now = datetime.datetime.now(datetime.timezone.utc)
    writer.add_metadata(bag_format.RUN_RECORD, {
        'package': 'pneu_teleop', 'package_version': bag_format.package_version(),
        'host': socket.gethostname(), 'start_time': now.isoformat(), 'mode': 'offline',
        'ros_distro': 'jazzy', 'command_line': 'pneu-teleop simulate --record',
        'parameter_files': scenario.source})
    writer.add_metadata(bag_format.SCENARIO_RECORD,
                        {'parameters.yaml': parameter_text, 'path': scenario.source})
    names = ('reference', 'state', 'force', 'command', 'estimate', 'feedback')
    for name in names:
        writer.add_topic(TOPICS[name], TOPIC_TYPES[TOPICS[name]], _qos())
    use_estimate = scenario.reflector.source == 'estimate'
    delays = _delay_payloads(runs, period_ns)
    if delays is not None:
        writer.add_topic(DELAY_ESTIMATE, TOPIC_TYPES[DELAY_ESTIMATE], _qos())
    for k in range(runs.x1.size):
        stamp = k * period_ns
        points = [reference.at_sample(k + i) for i in range(preview + 1)]
        effort = area * runs.applied[k - 1] if k > 0 else 0.0
        force = float(runs.disturbance[k])
        estimate = float(runs.estimate[k])
        feedback = reflector.step(estimate if use_estimate else force, scenario.sample_period)
        payloads = (
            window_codec.encode(stamp, [p[0] for p in points], [p[1] for p in points],
                                [p[2] for p in points]),
            state_codec.encode(stamp, float(runs.x1[k]), float(runs.x2[k]), float(effort)),
            wrench_codec.encode(stamp, force, 0.0, 0.0, 0.0, 0.0, 0.0),
            pressure_codec.encode(stamp, float(runs.command[k]), 0.0),
            wrench_codec.encode(stamp, estimate, 0.0, 0.0, 0.0, 0.0, 0.0),
            wrench_codec.encode(stamp, feedback, 0.0, 0.0, 0.0, 0.0, 0.0))
        for name, data in zip(names, payloads):
            writer.write(TOPICS[name], data, stamp, stamp, k + 1)
        if delays is not None:
            writer.write(DELAY_ESTIMATE, delays(k), stamp, stamp, k + 1)
        if (k + 1) % flush_every == 0:
            writer.flush()
    return writer.close({'mode': 'offline', 'samples': str(runs.x1.size)})


def _delay_payloads(runs, period_ns):
    """
    Return k -> the delay estimate message of sample k, or ``None`` (no adaptation).

    As the controller node publishes it after each command: ``Vector3Stamped`` with the
    state's stamp, x the estimate, y its confidence, z the N in use (samples).
    """
    if runs.delay_estimate is None:
        return None
    codec = Vector3Codec()
    return lambda k: codec.encode(k * period_ns, float(runs.delay_estimate[k]),
                                  float(runs.delay_confidence[k]), float(runs.delay_in_use[k]))
