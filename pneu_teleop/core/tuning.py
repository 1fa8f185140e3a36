"""
Automatic tuning against a specification: what is asked, over which plants, and the score.

The pieces, each pure (no optimiser here, see :mod:`pneu_teleop.core.optimizers`):

- a *specification* ``rise<=0.15,settle<=0.2,overshoot<=1,sse<=0.01``: upper bounds on the
  DESIGN section 7 metrics, in their units (s, s, %, mm). ``rise``, ``settle`` and
  ``overshoot`` bind the step scenarios, ``sse``, ``rmse`` and ``max_error`` every scenario.
  A specification is always held over every plant of the robust set (worst case);
- the *tunables* ``controller.c1,controller.c2=10..900``, with bounds from the parameter table
  (open bounds and the stability conditions c2 T < 1, c3 T < 1 give the upper ends; c1, which
  the table leaves unbounded, gets 1 / T, where the discrete sliding surface stops being a
  monotone first-order filter) or as given;
- the *robust set* (``plant_simulator.delay_steps=15..25`` and the like, sampled as a grid or
  at random from the seed), times the scenarios (``step``, ``ramp``);
- the *hard constraints*: the enforced stability conditions of
  :mod:`pneu_teleop.core.stability` on each candidate, and saturation on the robust set (the
  pressure that holds the reference's end against the plant's damping and the paper's force
  terms must lie in [pressure_min, pressure_max]; no gains can do without it). A candidate
  that breaks one is never simulated;
- the *score* the optimiser minimises: the objective (``rmse`` of the ramp scenarios,
  ``itae``, or ``settle``; the worst or the mean over the plants) when the specification is
  met, else ``PENALTY`` plus the sum of the relative violations, so a best compromise is
  still ranked. Unstable runs and runs that never rise or settle count as the longest time
  the run allows.
"""

from dataclasses import dataclass, field
import itertools
import math
import random

import numpy as np

from pneu_teleop.core import parameters as param_table
from pneu_teleop.core.config import parse_override, Scenario, with_overrides
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.stability import stability_violations

SPEC_METRICS = {'rise': 'rise_time_s', 'settle': 'settling_time_s',
                'overshoot': 'overshoot_pct', 'sse': 'steady_state_error_mm',
                'rmse': 'rmse_mm', 'max_error': 'max_abs_error_mm'}
SPEC_UNITS = {'rise': 's', 'settle': 's', 'overshoot': '%', 'sse': 'mm', 'rmse': 'mm',
              'max_error': 'mm'}
STEP_ONLY = ('rise', 'settle', 'overshoot')
OBJECTIVES = ('rmse', 'itae', 'settle')
ROBUST_MODES = ('worst', 'mean')
SCENARIO_KINDS = ('step', 'ramp', 'sine', 'hold', 'waypoints')
GRID_POINTS = 3
PENALTY = 1e6
# relative violation charged for an unstable run (it dominates any finite miss)
UNSTABLE_VIOLATION = 1e3
# a never-simulated candidate: above every simulated one, ranked by how far it is out
HARD_PENALTY = 1e9
SIGNIFICANT = 6


@dataclass(frozen=True)
class Bound:
    """One line of the specification: ``metric <= limit``."""

    key: str
    limit: float

    def text(self) -> str:
        """Return it as written on the command line."""
        return f'{self.key}<={self.limit:g}'


def parse_spec(text: str) -> tuple[Bound, ...]:
    """
    Parse ``rise<=0.15,settle<=0.2,...``.

    :param text: the specification
    :returns: the bounds, in the order given
    :raises ConfigError: unknown metric, missing ``<=`` or a limit that is no number >= 0
    """
    bounds = []
    for item in filter(None, (part.strip() for part in text.split(','))):
        key, sep, limit = item.partition('<=')
        key = key.strip()
        if not sep or key not in SPEC_METRICS:
            raise ConfigError(f'--spec {item!r}: expected METRIC<=LIMIT with METRIC one of '
                              f'{", ".join(SPEC_METRICS)}')
        try:
            value = float(limit)
        except ValueError:
            raise ConfigError(f'--spec {item!r}: the limit must be a number') from None
        if not value >= 0.0 or math.isinf(value):
            raise ConfigError(f'--spec {item!r}: the limit must be finite and >= 0')
        bounds.append(Bound(key, value))
    if len({b.key for b in bounds}) != len(bounds):
        raise ConfigError(f'--spec {text!r}: each metric may be bounded once')
    return tuple(bounds)


@dataclass(frozen=True)
class Tunable:
    """A controller parameter to tune, within ``[low, high]`` (searched on a log scale)."""

    name: str
    low: float
    high: float

    @property
    def key(self) -> str:
        """Return ``controller.NAME``."""
        return f'{param_table.CONTROLLER}.{self.name}'


def _range(text, what):
    low, sep, high = text.partition('..')
    try:
        if not sep:
            raise ValueError
        return float(low), float(high)
    except ValueError:
        raise ConfigError(f'{what}: expected lo..hi, got {text!r}') from None


def parse_tunables(text: str, sample_period: float) -> tuple[Tunable, ...]:
    """
    Parse ``controller.c1,controller.c2=10..900``.

    :param text: the ``--tune`` argument
    :param sample_period: T (s), for the bounds the stability conditions imply
    :returns: the tunables
    :raises ConfigError: not a double of the controller, or bounds outside the table's range
    """
    specs = param_table.node_specs(param_table.CONTROLLER)
    tunables = []
    for item in filter(None, (part.strip() for part in text.split(','))):
        key, sep, bounds = item.partition('=')
        node, _, name = key.partition('.')
        spec = specs.get(name)
        if node != param_table.CONTROLLER or spec is None or spec.kind != param_table.DOUBLE:
            raise ConfigError(f"--tune {key}: only the controller's double parameters are "
                              f'tuned (the output is a file for the controller alone)')
        low, high = _range(bounds, f'--tune {key}') if sep else _table_bounds(spec, sample_period)
        for value in (low, high):
            _checked(spec, value, f'--tune {key}')
        if not 0.0 < low < high:
            raise ConfigError(f'--tune {key}: needs 0 < lo < hi, got {low:g}..{high:g}')
        tunables.append(Tunable(name, low, high))
    if not tunables or len({t.name for t in tunables}) != len(tunables):
        raise ConfigError(f'--tune {text!r}: name each parameter once')
    return tuple(tunables)


def _checked(spec, value, what):
    try:
        spec.check(value)
    except ConfigError as error:
        raise ConfigError(f'{what}: {error}') from None


def _table_bounds(spec, sample_period):
    """Bounds from the table; open ends pulled in, 1 / T for the rates c1, c2, c3."""
    high = spec.high
    if spec.name in ('c1', 'c2', 'c3') and not high < 1.0 / sample_period:
        high = 1.0 / sample_period
    if not math.isfinite(high) or not spec.low >= 0.0:
        raise ConfigError(f'--tune controller.{spec.name}: the parameter table gives no finite '
                          f'range; give one (controller.{spec.name}=lo..hi)')
    high = high * (1.0 - 1e-6)
    low = max(spec.low, high * 1e-3)
    return low, high


def rounded(value: float) -> float:
    """Round to the digits a tuned file holds, so the file is what was simulated."""
    return float(f'{value:.{SIGNIFICANT}g}')


@dataclass(frozen=True)
class RobustAxis:
    """One uncertain parameter: a range ``lo..hi`` or a list of values."""

    key: str
    values: tuple = ()
    low: float = 0.0
    high: float = 0.0
    integer: bool = False

    def text(self) -> str:
        """Return it as written on the command line."""
        if self.values:
            return f'{self.key}=' + ','.join(f'{v:g}' for v in self.values)
        return f'{self.key}={self.low:g}..{self.high:g}'

    def grid(self, points: int) -> list:
        """Return the values of a grid with ``points`` per range (ends included)."""
        if self.values:
            return list(self.values)
        values = np.linspace(self.low, self.high, points)
        return sorted({int(round(v)) for v in values}) if self.integer else \
            [rounded(v) for v in values]

    def draw(self, rng: random.Random):
        """Return one uniform random value."""
        if self.values:
            return rng.choice(self.values)
        if self.integer:
            return rng.randint(int(self.low), int(self.high))
        return rounded(rng.uniform(self.low, self.high))

    def override(self, value) -> str:
        """Return ``key=value`` typed as the table declares it."""
        return f'{self.key}={int(value)}' if self.integer else f'{self.key}={float(value)!r}'


def parse_robust(text: str, base: Scenario) -> RobustAxis:
    """
    Parse ``node.param=lo..hi`` or ``node.param=v1,v2,...``.

    :param text: one ``--robust`` argument
    :param base: the scenario (each value is checked against it and the table)
    :returns: the axis
    :raises ConfigError: not of that form, or a value the scenario rejects
    """
    key, sep, raw = text.partition('=')
    key = key.strip()
    node, _, name = key.partition('.')
    spec = param_table.node_specs(node).get(name) if node in param_table.NODES else None
    if not sep or spec is None or spec.kind not in (param_table.DOUBLE, param_table.INTEGER):
        raise ConfigError(f'--robust {text!r}: expected node.param=lo..hi or =v1,v2,... for a '
                          f'numeric parameter of a node')
    integer = spec.kind == param_table.INTEGER
    if '..' in raw:
        low, high = _range(raw, f'--robust {key}')
        if integer and not (low.is_integer() and high.is_integer()):
            raise ConfigError(f'--robust {key}: an integer parameter needs integer ends')
        if not low <= high:
            raise ConfigError(f'--robust {key}: needs lo <= hi, got {raw}')
        axis = RobustAxis(key, low=low, high=high, integer=integer)
    else:
        values = tuple(parse_override(f'{key}={v.strip()}')[2] for v in raw.split(','))
        axis = RobustAxis(key, values=tuple(int(v) if integer else float(v) for v in values),
                          integer=integer)
    for value in axis.grid(2):
        with_overrides(base, [axis.override(value)])
    return axis


def robust_plants(axes: tuple[RobustAxis, ...], samples: str,
                  seed: int) -> list[tuple[str, ...]]:
    """
    Return the plants of the robust set, each as its ``--set`` overrides.

    :param axes: the uncertain parameters
    :param samples: ``grid`` (3 points per range), ``grid:K`` or ``random:N``
    :param seed: the seed of ``random:N``
    :returns: one tuple of overrides per plant (one empty tuple without axes)
    :raises ConfigError: an unknown sampling
    """
    kind, _, count = samples.partition(':')
    try:
        number = int(count) if count else GRID_POINTS
    except ValueError:
        number = 0
    if kind not in ('grid', 'random') or number < (2 if kind == 'grid' else 1) or \
            (kind == 'random' and not count):
        raise ConfigError(f'--robust-samples {samples!r}: expected grid, grid:K (K >= 2) or '
                          f'random:N (N >= 1)')
    if not axes:
        return [()]
    if kind == 'grid':
        return [tuple(a.override(v) for a, v in zip(axes, combo))
                for combo in itertools.product(*(a.grid(number) for a in axes))]
    rng = random.Random(seed)
    return [tuple(a.override(a.draw(rng)) for a in axes) for _ in range(number)]


def saturation_violations(cases: list[Scenario]) -> list[str]:
    """
    List the cases whose holding pressure at the reference's end leaves the saturation band.

    p = (b v + offset + stiffness x + damping v + |square_amplitude|) / A at the end point
    (x, v) of the reference: what any controller must command there at steady state (tissue
    layers, whose force depends on the path, are not in this check).

    :param cases: the scenarios of the robust set
    :returns: one message per case that no gains can hold
    """
    problems = []
    for case in cases:
        plant, controller, reference = case.plant, case.controller, case.reference
        x_end, v_end = _reference_end(reference)
        force = plant.disturbance
        needed = (plant.damping * v_end + force.offset + force.stiffness * x_end
                  + force.damping * v_end + abs(force.square_amplitude)) / plant.piston_area
        if not controller.pressure_min <= needed <= controller.pressure_max:
            problems.append(
                f'saturation: holding x = {x_end:g} m at v = {v_end:g} m/s needs '
                f'{needed:g} Pa, outside [{controller.pressure_min:g}, '
                f'{controller.pressure_max:g}] Pa ({reference.trajectory}, {case.source})')
    return problems


def _reference_end(reference):
    from pneu_teleop.core.simulation import reference_table
    x1, x2, _ = reference_table(reference, reference.samples)
    return x1[reference.samples - 1], x2[reference.samples - 1]


@dataclass
class Evaluation:
    """One candidate, how it did on every case, and its score."""

    values: dict
    simulated: bool
    hard_violations: list = field(default_factory=list)
    worst: dict = field(default_factory=dict)
    violations: dict = field(default_factory=dict)
    objective: float = math.inf
    score: float = math.inf
    stable: bool = False

    @property
    def meets(self) -> bool:
        """Tell whether it meets the specification on every plant (never for unsimulated)."""
        return self.simulated and self.stable and not any(self.violations.values())


def hard_violations(values: dict, base: Scenario) -> tuple[list[str], float]:
    """
    Check a candidate against the enforced stability conditions, before any simulation.

    :param values: {name: value} of the tuned controller parameters
    :param base: the scenario (the gains not tuned, and T)
    :returns: (messages, how far out: the sum of the excesses of c2 T, c3 T, (c2 + c3) T)
    """
    gains = {name: values.get(name, getattr(base.controller, name)) for name in ('c1', 'c2',
                                                                                 'c3')}
    period = base.sample_period
    problems = stability_violations(gains['c1'], gains['c2'], gains['c3'], period)
    excess = sum(max(0.0, x * period - 1.0) for x in
                 (gains['c2'], gains['c3'], gains['c2'] + gains['c3']))
    return problems, excess
