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
            'estimate', 'delay')

CHANNEL_UNITS = {
    'time': 's', 'x1_ref': 'm', 'x2_ref': 'm/s', 'x1': 'm', 'x2': 'm/s', 'command': 'Pa',
    'applied': 'Pa', 'disturbance': 'N', 'estimate': 'N', 'delay': 'samples'}


@dataclass
class Trajectories:
    """
    Every recorded signal of a run, one array element per sample.

    ``command`` is u_k as issued, ``applied`` the pressure acting over sample k,
    ``disturbance`` the true force d at t_k, ``estimate`` the controller's
    d_hat - c3 m x2 at t_k, ``delay`` the plant's D_k.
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

    def as_columns(self) -> dict[str, np.ndarray]:
        """
        Return the signals as an ordered dict of name -> array.

        :returns: the columns, in :data:`CHANNELS` order
        """
        return {name: getattr(self, name) for name in CHANNELS}


@dataclass
class SimulationResult:
    """A scenario, what it did, and its metrics."""

    scenario: object
    trajectories: Trajectories
    metrics: dict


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


def simulate(scenario: Scenario) -> SimulationResult:
    """
    Run one scenario offline.

    :param scenario: a :class:`~pneu_teleop.core.config.Scenario`
    :returns: a :class:`SimulationResult`
    """
    samples = scenario.reference.samples
    preview = scenario.reference.preview_steps
    x1_table, x2_table, x3_table = reference_table(scenario.reference, samples)
    controller = Controller(scenario.controller)
    plant = Plant(scenario.plant)
    line = DelayLine(plant.delays.max_delay)
    period = scenario.sample_period
    record = {name: [0.0] * samples for name in CHANNELS}
    time, x1_rec, x2_rec = record['time'], record['x1'], record['x2']
    command_rec, applied_rec = record['command'], record['applied']
    force_rec, estimate_rec, delay_rec = record['disturbance'], record['estimate'], \
        record['delay']
    for k in range(samples):
        x1, x2 = plant.x1, plant.x2
        window = (x1_table[k:k + preview + 1], x2_table[k:k + preview + 1],
                  x3_table[k:k + preview + 1])
        force = plant.force(k)
        pressure = controller.compute(x1, x2, window)
        line.put(k, pressure)
        delay = plant.delays.delay(k)
        applied = line.get(k - delay)
        plant.integrate(k, applied)
        time[k] = k * period
        x1_rec[k], x2_rec[k] = x1, x2
        command_rec[k], applied_rec[k] = pressure, applied
        force_rec[k], estimate_rec[k], delay_rec[k] = force, controller.estimate, delay
    record['x1_ref'] = x1_table[:samples]
    record['x2_ref'] = x2_table[:samples]
    trajectories = Trajectories(**{name: np.asarray(values, dtype=float)
                                   for name, values in record.items()})
    return SimulationResult(scenario, trajectories, score(scenario, trajectories))
