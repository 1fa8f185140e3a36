"""
One run of the graph as per-sample arrays, from what was observed or recorded.

The run observer (:mod:`pneu_teleop.graph_run`) and the bag reader
(:mod:`pneu_teleop.bag.analysis`) both fill a :class:`RunSamples` (messages keyed by their
header stamp); :func:`assemble` puts them on the sample grid and scores them, so a run and
its bag give the same figures.
"""

import bisect
from dataclasses import dataclass, field

import numpy as np
from pneu_teleop.core.metrics import compute_metrics
from pneu_teleop.core.plant import DelaySchedule
from pneu_teleop.core.simulation import Trajectories
from pneu_teleop.interface.stamps import to_ns


@dataclass
class RunSamples:
    """What the control topics carried, by header stamp (ns)."""

    states: dict = field(default_factory=dict)       # stamp -> (x1, x2, effort)
    commands: dict = field(default_factory=dict)     # stamp -> u
    estimates: dict = field(default_factory=dict)    # stamp -> estimate
    forces: dict = field(default_factory=dict)       # stamp -> measured force
    feedback: dict = field(default_factory=dict)     # stamp -> reflected force
    references: list = field(default_factory=list)   # [(stamp, [x1D per point])]
    delays: dict = field(default_factory=dict)       # stamp -> (estimate, confidence, N)


@dataclass
class GraphRun:
    """
    What a run of the graph did.

    ``x1``, ``x2``, ``command``, ``estimate``, ``x1_ref`` are per sample (lockstep: sample k
    at index k); ``time`` is from the master's start (real time) or sim time (lockstep).
    """

    time: np.ndarray
    x1_ref: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    command: np.ndarray
    estimate: np.ndarray
    metrics: dict
    timing: dict
    missing: dict = field(default_factory=dict)
    exit_codes: dict = field(default_factory=dict)
    deaths: dict = field(default_factory=dict)  # real time: {node: exit code} during the run
    cpu_percent: dict = field(default_factory=dict)
    applied: np.ndarray = None
    force: np.ndarray = None
    feedback: np.ndarray = None
    speed: float = None
    stamps: list = None
    metrics_source: str = ''
    recorded_messages: int = 0
    bag_report: dict = None
    link: dict = None  # two hosts: the link's specification, placement and relay figures
    # delay adaptation on: per sample, NaN where absent (None when nothing was published)
    delay_estimate: np.ndarray = None
    delay_confidence: np.ndarray = None
    delay_in_use: np.ndarray = None
    true_delay: np.ndarray = None  # the plant's D_k from the scenario (schedule or seed)

    def trajectories(self):
        """
        Return the run as :class:`~pneu_teleop.core.simulation.Trajectories` (for plots).

        The plant's effort A u_applied is stored in state k after the sample it acted over,
        so ``applied`` is shifted back by one sample; ``disturbance`` is the force sensor.

        :returns: the trajectories (x2D is not observed and is NaN)
        """
        applied = np.append(self.applied[1:], np.nan)
        return Trajectories(time=self.time, x1_ref=self.x1_ref,
                            x2_ref=np.full_like(self.x1, np.nan), x1=self.x1, x2=self.x2,
                            command=self.command, applied=applied, disturbance=self.force,
                            estimate=self.estimate,
                            delay=self.true_delay if self.true_delay is not None
                            else np.full_like(self.x1, np.nan),
                            delay_estimate=self.delay_estimate,
                            delay_confidence=self.delay_confidence,
                            delay_in_use=self.delay_in_use)


def sample_stamps(scenario, samples, lockstep, duration=None):
    """
    Return the stamps a run is scored on.

    Lockstep (and offline) runs: sample k at k T, for the run's samples. Real time: every
    recorded state within the scenario's duration of the first one.

    :param scenario: the :class:`~pneu_teleop.core.config.Scenario`
    :param samples: the :class:`RunSamples`
    :param lockstep: stamps are the sim-time grid
    :param duration: seconds to score (default: the scenario's duration)
    :returns: (stamps, origin): the sorted stamps (ns) and the stamp of t = 0
    """
    period_ns = to_ns(scenario.sample_period)
    duration = scenario.reference.duration if duration is None else duration
    count = round(duration / scenario.sample_period)
    if lockstep:
        return [k * period_ns for k in range(count)], 0
    if not samples.states:
        return [], 0
    first = min(samples.states)
    stamps = sorted(s for s in samples.states if s - first < to_ns(duration))
    origin = min(r[0] for r in samples.references) if samples.references else first
    return stamps, origin


def assemble(scenario, samples, lockstep, duration=None):
    """
    Put a run's samples on its grid and score them (DESIGN section 7).

    :param scenario: the :class:`~pneu_teleop.core.config.Scenario`
    :param samples: the :class:`RunSamples`
    :param lockstep: sim-time run (sample k at k T)
    :param duration: seconds to score (default: the scenario's duration)
    :returns: a :class:`GraphRun` (``timing`` empty: the caller adds it)
    """
    period_ns = to_ns(scenario.sample_period)
    stamps, origin = sample_stamps(scenario, samples, lockstep, duration)
    time_axis = (np.array(stamps, dtype=np.int64) - origin) * 1e-9
    if lockstep:
        time_axis = np.arange(len(stamps)) * scenario.sample_period
    blank = (np.nan, np.nan, np.nan)
    states = [samples.states.get(s, blank) for s in stamps]
    x1 = np.array([s[0] for s in states], dtype=float)
    x2 = np.array([s[1] for s in states], dtype=float)
    applied = np.array([s[2] for s in states], dtype=float) / scenario.plant.piston_area
    force = np.array([samples.forces.get(s, np.nan) for s in stamps], dtype=float)
    command = np.array([samples.commands.get(s, np.nan) for s in stamps], dtype=float)
    estimate = np.array([samples.estimates.get(s, np.nan) for s in stamps], dtype=float)
    feedback = np.array([samples.feedback.get(s, np.nan) for s in stamps], dtype=float)
    x1_ref = reference_at(samples.references, stamps, period_ns)
    missing = {}
    for name, values in (('state', x1), ('command', command), ('estimate', estimate),
                         ('reference', x1_ref)):
        count = int(np.count_nonzero(np.isnan(values)))
        if count:
            missing[name] = count
    reference = scenario.reference
    keep = ~np.isnan(x1_ref) & ~np.isnan(x1)
    metrics = compute_metrics(time_axis[keep], x1_ref[keep], x1[keep], reference.start_time,
                              reference.trajectory, reference.amplitude,
                              reference.sample_period)
    run = GraphRun(time_axis, x1_ref, x1, x2, command, estimate, metrics, {}, missing,
                   applied=applied, force=force, feedback=feedback, stamps=stamps)
    if samples.delays:
        _delay_columns(run, scenario, samples, stamps, period_ns)
    return run


def _delay_columns(run, scenario, samples, stamps, period_ns):
    """Fill the delay estimate's columns, and the true delay the scenario prescribes."""
    blank = (np.nan, np.nan, np.nan)
    values = np.array([samples.delays.get(s, blank) for s in stamps], dtype=float)
    values = values.reshape(len(stamps), 3)
    run.delay_estimate, run.delay_confidence, run.delay_in_use = values.T.copy()
    # the plant's sample k is stamped first state + k T (sim time k T in lockstep); a live
    # `ros2 param set` of its delay is in the bag's parameter events, not in this column
    first = min(samples.states) if samples.states else 0
    index = [(s - first + period_ns // 2) // period_ns for s in stamps]
    schedule = DelaySchedule(scenario.plant).sequence(max(index, default=-1) + 1)
    run.true_delay = np.array([schedule[k] if k >= 0 else np.nan for k in index], dtype=float)


def reference_at(references, stamps, period_ns):
    """
    Return x1D at each state stamp: the newest window at or before it, indexed by the lag.

    :param references: [(window stamp, [x1D per point])]
    :param stamps: the state stamps (ns)
    :param period_ns: T (ns)
    :returns: an array, NaN where no window precedes the stamp
    """
    references = sorted(references, key=lambda item: item[0])
    starts = [item[0] for item in references]
    values = np.full(len(stamps), np.nan)
    for index, stamp in enumerate(stamps):
        position = bisect.bisect_right(starts, stamp + period_ns // 2) - 1
        if position < 0:
            continue
        start, window = references[position]
        offset = max(0, (stamp - start + period_ns // 2) // period_ns)
        values[index] = window[min(offset, len(window) - 1)]
    return values


def take_diagnostics(message, latest):
    """
    Keep the figures each pneu_teleop node reported in a ``DiagnosticArray``.

    :param message: the ``diagnostic_msgs/DiagnosticArray``
    :param latest: {node: {key: value}}, updated with this message's statuses
    """
    for status in message.status:
        if status.name.startswith('pneu_teleop/'):
            latest[status.name.split('/', 1)[1]] = {
                item.key: _number(item.value) for item in status.values}


def _number(text):
    try:
        return float(text) if any(c in text for c in '.en') else int(text)
    except ValueError:
        return text
