"""
The closed loop of DESIGN section 5 for one scenario, without ROS.

For k = 0 .. K - 1 (t_k = k T):

1. the controller reads x(t_k) and the reference window r(t_k + i T), i = 0..P (P =
   ``preview_steps``; beyond it the last point is held) and computes u_k;
2. the plant applies u_{k - D_k} (0 for a negative index) over [t_k, t_{k+1}] with Euler
   substeps.

The recorded values for sample k are those at t_k: x1(t_k) is what the controller saw.
The ROS nodes call the same core objects in the same order, so a lockstep run of the graph
reproduces these trajectories bit for bit.
"""

import dataclasses
from dataclasses import dataclass

import numpy as np

from pneu_teleop.core.config import Scenario
from pneu_teleop.core.controllers import Controller
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.metrics import compute_metrics
from pneu_teleop.core.node_configs import ReferenceConfig
from pneu_teleop.core.plant import DelayLine, Plant
from pneu_teleop.core.reference import Reference

CHANNELS = ('time', 'x1_ref', 'x2_ref', 'x1', 'x2', 'command', 'applied', 'disturbance',
            'estimate', 'delay', 'delay_estimate', 'delay_confidence', 'delay_in_use')

CHANNEL_UNITS = {
    'time': 's', 'x1_ref': 'm', 'x2_ref': 'm/s', 'x1': 'm', 'x2': 'm/s', 'command': 'Pa',
    'applied': 'Pa', 'disturbance': 'N', 'estimate': 'N', 'delay': 'samples',
    'delay_estimate': 'samples', 'delay_confidence': '', 'delay_in_use': 'samples'}


@dataclass
class Trajectories:
    """
    Every recorded signal of a run, one array element per sample.

    ``command`` is u_k as issued, ``applied`` the pressure acting over sample k,
    ``disturbance`` the true force d at t_k, ``estimate`` the controller's
    d_hat - c3 m x2 at t_k, ``delay`` the plant's D_k. With ``delay_adaptation`` on,
    ``delay_estimate`` and ``delay_confidence`` are the delay estimator's at t_k and
    ``delay_in_use`` the predictor's N for u_k (``None`` when not recorded).
    """

    time: np.ndarray
    x1_ref: np.ndarray
    x2_ref: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    command: np.ndarray
    applied: np.ndarray
    disturbance: np.ndarray
    estimate: np.ndarray
    delay: np.ndarray
    delay_estimate: np.ndarray | None = None
    delay_confidence: np.ndarray | None = None
    delay_in_use: np.ndarray | None = None

    def as_columns(self) -> dict[str, np.ndarray]:
        """
        Return the signals as an ordered dict of name -> array.

        :returns: the columns, in :data:`CHANNELS` order (those recorded)
        """
        return {name: getattr(self, name) for name in CHANNELS
                if getattr(self, name) is not None}


@dataclass
class SimulationResult:
    """A scenario, what it did, and its metrics."""

    scenario: object
    trajectories: Trajectories
    metrics: dict
    events: tuple = ()  # delay adaptation: (sample, kind, message), in order


def score(scenario: Scenario, trajectories: Trajectories) -> dict[str, float | bool | None]:
    """
    Compute the DESIGN section 7 metrics of a run.

    :param scenario: the :class:`~pneu_teleop.core.config.Scenario`
    :param trajectories: its :class:`Trajectories`
    :returns: the metrics dict
    """
    reference = scenario.reference
    return compute_metrics(trajectories.time, trajectories.x1_ref, trajectories.x1,
                           reference.start_time, reference.trajectory, reference.amplitude,
                           reference.sample_period)


def reference_table(reference_config: ReferenceConfig,
                    samples: int) -> tuple[list[float], list[float], list[float]]:
    """
    Tabulate a scenario's reference for every sample a run and its preview can read.

    :param reference_config: a :class:`~pneu_teleop.core.node_configs.ReferenceConfig`
    :param samples: K, the samples of the run
    :returns: three lists (x1D, x2D, x3D) of length K + preview_steps
    :raises ConfigError: for ``trajectory: device``, which only a live master can provide
    """
    if reference_config.trajectory == 'device':
        raise ConfigError('master_reference.trajectory: "device" follows a live master '
                          'device; offline runs need a scripted trajectory')
    return Reference(reference_config).table(samples + reference_config.preview_steps)


def _record_delay(record, k, controller, events):
    adaptation = controller.adaptation
    if adaptation.events:
        events.extend((k, kind, message) for kind, message in adaptation.drain_events())
    estimator = adaptation.estimator
    record['delay_estimate'][k] = estimator.estimate
    record['delay_confidence'][k] = estimator.confidence
    record['delay_in_use'][k] = controller.delay_in_use


def simulate(scenario: Scenario, oracle: bool = False) -> SimulationResult:
    """
    Run one scenario offline.

    :param scenario: a :class:`~pneu_teleop.core.config.Scenario`
    :param oracle: the benchmark's oracle: the controller's N is set to the plant's true
        delay D_k before each sample (bumplessly, as a parameter change), instead of the
        configured or estimated one
    :returns: a :class:`SimulationResult`
    """
    samples = scenario.reference.samples
    preview = scenario.reference.preview_steps
    x1_table, x2_table, x3_table = reference_table(scenario.reference, samples)
    controller = Controller(scenario.controller)
    plant = Plant(scenario.plant)
    line = DelayLine(plant.delays.max_delay)
    period = scenario.sample_period
    area = scenario.plant.piston_area
    adapting = scenario.controller.delay_adaptation != 'off'
    names = CHANNELS if adapting else CHANNELS[:CHANNELS.index('delay_estimate')]
    record = {name: [0.0] * samples for name in names}
    time, x1_rec, x2_rec = record['time'], record['x1'], record['x2']
    command_rec, applied_rec = record['command'], record['applied']
    force_rec, estimate_rec, delay_rec = record['disturbance'], record['estimate'], \
        record['delay']
    events = []
    effort = 0.0  # A u_applied over the last sample, as the plant's state carries it
    for k in range(samples):
        x1, x2 = plant.x1, plant.x2
        window = (x1_table[k:k + preview + 1], x2_table[k:k + preview + 1],
                  x3_table[k:k + preview + 1])
        force = plant.force(k)
        delay = plant.delays.delay(k)
        if oracle and delay != controller.config.delay_steps:
            controller.configure(dataclasses.replace(controller.config, delay_steps=delay))
        pressure = controller.compute(x1, x2, window, effort)
        line.put(k, pressure)
        applied = line.get(k - delay)
        plant.integrate(k, applied)
        effort = area * applied
        time[k] = k * period
        x1_rec[k], x2_rec[k] = x1, x2
        command_rec[k], applied_rec[k] = pressure, applied
        force_rec[k], estimate_rec[k], delay_rec[k] = force, controller.estimate, delay
        if adapting:
            _record_delay(record, k, controller, events)
    record['x1_ref'] = x1_table[:samples]
    record['x2_ref'] = x2_table[:samples]
    trajectories = Trajectories(**{name: np.asarray(values, dtype=float)
                                   for name, values in record.items()})
    return SimulationResult(scenario, trajectories, score(scenario, trajectories),
                            tuple(events))
