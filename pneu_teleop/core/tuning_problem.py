"""
A tuning problem: candidates in, scores out, every evaluation kept.

It owns the cases (each plant of the robust set times each scenario), checks the hard
constraints of :mod:`pneu_teleop.core.tuning` before simulating anything, runs the feasible
candidates of a batch together through
:func:`~pneu_teleop.core.batch.simulate_batch`, and scores them. Optimisers see the unit
cube: :meth:`TuningProblem.decode` maps it onto the tunables' ranges on a log scale, and
rounds to the digits a tuned file holds, so what is reported is exactly what was simulated.
"""

import math
from typing import Sequence

import numpy as np

from pneu_teleop.core.batch import simulate_batch
from pneu_teleop.core.config import Scenario, with_overrides
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.tuning import (
    Bound, Evaluation, HARD_PENALTY, hard_violations, OBJECTIVES, PENALTY, ROBUST_MODES,
    rounded, saturation_violations, SPEC_METRICS, STEP_ONLY, Tunable, UNSTABLE_VIOLATION)


class TuningProblem:
    """
    The cases, the constraints and the score of one tuning run.

    :param base: the scenario (merged files and ``--set``)
    :param tunables: what to tune
    :param spec: the specification
    :param objective: one of :data:`~pneu_teleop.core.tuning.OBJECTIVES`
    :param robust_mode: ``worst`` or ``mean`` (how the objective aggregates the plants; the
        specification is always held on every plant)
    :param plants: the robust set, each plant as its overrides
    :param kinds: the scenario trajectories (``None``: the file's own)
    :param workers: processes for the batch engine
    """

    def __init__(self, base: Scenario, tunables: Sequence[Tunable], spec: Sequence[Bound],
                 objective: str = 'rmse', robust_mode: str = 'worst',
                 plants: Sequence[tuple] = ((),), kinds: Sequence[str] | None = None,
                 workers: int = 1):
        if objective not in OBJECTIVES:
            raise ConfigError(f'--objective {objective!r}: one of {", ".join(OBJECTIVES)}')
        if robust_mode not in ROBUST_MODES:
            raise ConfigError(f'--robust-mode {robust_mode!r}: one of {", ".join(ROBUST_MODES)}')
        self.base, self.tunables, self.spec = base, tuple(tunables), tuple(spec)
        self.objective, self.robust_mode, self.workers = objective, robust_mode, workers
        self.plants = [tuple(p) for p in plants]
        self.kinds = list(kinds) if kinds else [base.reference.trajectory]
        self.cases = [with_overrides(base, plant + (f'master_reference.trajectory={kind}',))
                      for plant in self.plants for kind in self.kinds]
        self.steps = [c.reference.trajectory == 'step' for c in self.cases]
        if not any(self.steps) and (objective == 'settle' or
                                    any(b.key in STEP_ONLY for b in self.spec)):
            raise ConfigError('--spec / --objective: rise, settle and overshoot need a step '
                              'scenario (--scenarios step,...)')
        self.saturation = saturation_violations(self.cases)
        self.history: list[Evaluation] = []
        self.simulated = 0

    def decode(self, unit: Sequence[float]) -> dict[str, float]:
        """
        Map a point of the unit cube to parameter values (log scale, rounded).

        :param unit: one number in [0, 1] per tunable (clipped)
        :returns: {name: value}
        """
        values = {}
        for tunable, u in zip(self.tunables, unit):
            u = min(max(float(u), 0.0), 1.0)
            low, high = math.log(tunable.low), math.log(tunable.high)
            values[tunable.name] = rounded(math.exp(low + u * (high - low)))
        return values

    def encode(self, values: dict[str, float]) -> list[float]:
        """
        Map parameter values to the unit cube (the inverse of :meth:`decode`, unrounded).

        :param values: {name: value}
        :returns: one number per tunable, clipped to [0, 1]
        """
        unit = []
        for t in self.tunables:
            u = (math.log(values[t.name]) - math.log(t.low)) / (math.log(t.high) - math.log(t.low))
            unit.append(min(max(u, 0.0), 1.0))
        return unit

    def evaluate(self, candidates: Sequence[dict], record: bool = True) -> list[Evaluation]:
        """
        Score candidates; the feasible ones are simulated together on every case.

        :param candidates: {name: value} each
        :param record: count them and append them to :attr:`history` (``False``: an
            assessment outside the search, such as the starting gains)
        :returns: one :class:`~pneu_teleop.core.tuning.Evaluation` each
        """
        evaluations, runs = [], []
        for values in candidates:
            problems, excess = hard_violations(values, self.base)
            problems = problems + self.saturation
            evaluation = Evaluation(dict(values), simulated=not problems,
                                    hard_violations=problems)
            if problems:
                evaluation.score = HARD_PENALTY * (1.0 + excess)
            else:
                overrides = [f'controller.{name}={value!r}' for name, value in values.items()]
                runs.extend(with_overrides(case, overrides) for case in self.cases)
            evaluations.append(evaluation)
        keep = self.objective == 'itae'
        results = simulate_batch(runs, workers=self.workers, trajectories=keep) if runs else []
        at = 0
        for evaluation in evaluations:
            if evaluation.simulated:
                self._score(evaluation, results[at:at + len(self.cases)])
                at += len(self.cases)
                self.simulated += record
        if record:
            self.history.extend(evaluations)
        return evaluations

    def scores(self, units: np.ndarray) -> np.ndarray:
        """
        Score points of the unit cube (rows), as optimisers want it.

        :param units: shape (candidates, tunables)
        :returns: the scores, shape (candidates,)
        """
        evaluations = self.evaluate([self.decode(row) for row in np.atleast_2d(units)])
        return np.array([e.score for e in evaluations])

    def _score(self, evaluation, results):
        metrics = [r.metrics for r in results]
        evaluation.stable = all(m['stable'] for m in metrics)
        for key, name in SPEC_METRICS.items():
            cases = [(r, m) for r, m, step in zip(results, metrics, self.steps)
                     if step or key not in STEP_ONLY]
            if cases:
                evaluation.worst[key] = max(_charged(r, m, name) for r, m in cases)
        for bound in self.spec:
            excess = evaluation.worst[bound.key] - bound.limit
            scale = bound.limit if bound.limit > 0.0 else 1.0
            evaluation.violations[bound.key] = (
                UNSTABLE_VIOLATION if math.isinf(excess) else max(0.0, excess / scale))
        evaluation.objective = self._objective(results, metrics)
        if evaluation.meets:
            evaluation.score = evaluation.objective
        else:
            evaluation.score = PENALTY + sum(evaluation.violations.values()) + \
                (0.0 if evaluation.stable else UNSTABLE_VIOLATION)

    def _objective(self, results, metrics):
        if self.objective == 'settle':
            chosen = [(r, m) for r, m, s in zip(results, metrics, self.steps) if s]
            values = [_charged(r, m, 'settling_time_s') for r, m in chosen]
        elif self.objective == 'rmse':
            chosen = [(r, m) for r, m, s in zip(results, metrics, self.steps) if not s] or \
                list(zip(results, metrics))
            values = [_charged(r, m, 'rmse_mm') for r, m in chosen]
        else:
            values = [itae(r) for r in results]
        return max(values) if self.robust_mode == 'worst' else float(np.mean(values))

    def best(self) -> Evaluation | None:
        """Return the lowest-scoring evaluation (the first of equals), or ``None``."""
        if not self.history:
            return None
        return min(self.history, key=lambda e: e.score)

    def best_seen(self) -> dict[str, float]:
        """
        Return, for each bound, the best worst-case value any simulated candidate reached.

        :returns: {spec key: value}
        """
        seen = {}
        for bound in self.spec:
            values = [e.worst[bound.key] for e in self.history if e.simulated]
            if values:
                seen[bound.key] = min(values)
        return seen

    def binding(self) -> list[str]:
        """
        Name the constraints that bind when nothing meets the specification.

        A bound that no simulated candidate met on every plant is infeasible by itself
        within what was searched; when each was met by some candidate but never all at
        once, the one the best compromise misses most is named.

        :returns: spec keys (empty when a candidate meets the specification); ``saturation``
            or ``stability`` when nothing could be simulated
        """
        best = self.best()
        if best is None or best.meets:
            return []
        if not best.simulated:
            return ['saturation' if self.saturation else 'stability']
        seen = self.best_seen()
        alone = [b.key for b in self.spec if seen[b.key] > b.limit]
        if alone:
            return alone
        return [max(best.violations, key=best.violations.get)]


def _charged(result, metrics, name):
    """Return a metric as the score counts it: unstable inf, never risen/settled the time left."""
    if not metrics['stable']:
        return math.inf
    value = metrics[name]
    if value is None:
        reference = result.scenario.reference
        return reference.duration - reference.start_time
    return value


def itae(result) -> float:
    """
    Return the integral of time-weighted absolute error, from start_time (mm s^2).

    ITAE = sum over samples t_k >= t0 of (t_k - t0) |e_k| T; inf when unstable.

    :param result: a :class:`~pneu_teleop.core.simulation.SimulationResult` with trajectories
    :returns: the ITAE
    """
    if not result.metrics['stable']:
        return math.inf
    trajectories = result.trajectories
    start = result.scenario.reference.start_time
    window = trajectories.time >= start
    error = np.abs(trajectories.x1_ref[window] - trajectories.x1[window])
    elapsed = trajectories.time[window] - start
    return float(np.sum(elapsed * error) * result.scenario.sample_period * 1e3)
