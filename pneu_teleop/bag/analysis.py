"""
``pneu-teleop analyze``: re-score a run from its bag alone.

The bag carries the scenario's parameter file (so the metrics use the run's own reference
settings), the control topics (decoded with the same codecs the nodes use, into the same
:class:`~pneu_teleop.runs.RunSamples` the run observer fills, then
:func:`~pneu_teleop.runs.assemble`), ``/parameter_events`` (the changes made during the
run) and ``/diagnostics`` (the nodes' own loop figures). On top of DESIGN section 7 it
reports:

- the disturbance estimate against the measured force (error RMS, max, mean);
- force-feedback transparency: the reflected force against ``force_scale`` times the
  reflector's input (sensor or estimate): error RMS, least-squares gain, lag;
- loop timing from the bag itself: per topic the receive rate, inter-arrival p50 / p99 /
  max, samples missing on the stamp grid, gaps in the publisher's sequence numbers; the
  state-to-command latency as the recorder saw it (command receive time minus state
  receive time, same stamp).
"""

from dataclasses import dataclass, field
import math

import numpy as np
from pneu_teleop.bag import format as bag_format
from pneu_teleop.bag.reader import open_bag
from pneu_teleop.core.config import load_scenario, parse_parameter_text
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.interface.stamps import to_ns
from pneu_teleop.interface.topics import (
    DELAY_ESTIMATE, DIAGNOSTICS, PARAMETER_EVENTS, TOPICS)
from pneu_teleop.interface.wire import (
    PressureCodec, StateCodec, Vector3Codec, WindowCodec, WrenchCodec)
from pneu_teleop.runs import assemble, RunSamples, take_diagnostics

# topics published once per sample by a single node: the sequence and stamp-grid checks
PERIODIC = ('reference', 'state', 'command', 'force', 'estimate', 'feedback')


@dataclass
class BagRun:
    """A bag, decoded."""

    bag: object
    scenario: object
    mode: str
    samples: RunSamples
    receipts: dict = field(default_factory=dict)      # topic -> [(stamp, log_time, seq)]
    parameter_changes: list = field(default_factory=list)
    diagnostics: dict = field(default_factory=dict)   # node -> {key: value}, the last seen
    rejected: dict = field(default_factory=dict)      # topic -> messages not decodable


def scenario_of(bag):
    """
    Rebuild the scenario from the parameter file a bag carries.

    :param bag: a :class:`~pneu_teleop.bag.reader.Bag`
    :returns: the :class:`~pneu_teleop.core.config.Scenario`
    :raises ConfigError: when the bag has no parameter file or it is not valid
    """
    text = bag.scenario_text
    if text is None:
        raise ConfigError(f'{bag.path}: the bag carries no scenario parameter file (record '
                          f'with the recorder given --params-file)')
    return load_scenario(sections=parse_parameter_text(text, f'{bag.path} (recorded)'))


def read_run(path):
    """
    Decode a bag's control topics, parameter changes and diagnostics.

    :param path: the bag directory
    :returns: a :class:`BagRun`
    :raises BagError: when the bag cannot be read
    :raises ConfigError: when its scenario cannot be rebuilt
    """
    bag = open_bag(path)
    scenario = scenario_of(bag)
    mode = bag.run.get('mode') or ('lockstep' if scenario.values['controller']['lockstep']
                                   else 'realtime')
    period_ns = to_ns(scenario.sample_period)
    samples = RunSamples()
    run = BagRun(bag, scenario, mode, samples)
    state, pressure, wrench = StateCodec(), PressureCodec(), WrenchCodec()
    window = WindowCodec(1, period_ns)
    delay = Vector3Codec()
    names = {topic: key for key, topic in TOPICS.items()}
    targets = {'command': samples.commands, 'estimate': samples.estimates,
               'force': samples.forces, 'feedback': samples.feedback}
    for record in bag.messages():
        key = names.get(record.topic)
        if key is None:
            if record.topic == PARAMETER_EVENTS:
                run.parameter_changes.extend(_parameter_changes(record))
            elif record.topic == DIAGNOSTICS:
                _diagnostics(record, run.diagnostics)
            elif record.topic == DELAY_ESTIMATE:
                _delay(record, delay, run)
            continue
        if key == 'state':
            decoded = state.decode(record.data)
            if decoded is not None:
                samples.states.setdefault(decoded[0], decoded[1:])
        elif key == 'reference':
            decoded = window.decode(record.data)
            if decoded is not None:
                samples.references.append((decoded[0], list(decoded[1])))
        else:
            decoded = (pressure if key == 'command' else wrench).decode(record.data)
            if decoded is not None:
                # the first message of a stamp: a latched fault re-publishes the last one
                targets[key].setdefault(decoded[0], decoded[1])
        if decoded is None:
            run.rejected[record.topic] = run.rejected.get(record.topic, 0) + 1
            continue
        run.receipts.setdefault(key, []).append((decoded[0], record.log_time, record.sequence))
    return run


def _delay(record, codec, run):
    decoded = codec.decode(record.data)
    if decoded is None:
        run.rejected[record.topic] = run.rejected.get(record.topic, 0) + 1
        return
    run.samples.delays.setdefault(decoded[0], decoded[1:])


# rcl_interfaces/msg/ParameterType -> the field of ParameterValue that holds the value
_PARAMETER_FIELDS = {1: 'bool_value', 2: 'integer_value', 3: 'double_value',
                     4: 'string_value', 5: 'byte_array_value', 6: 'bool_array_value',
                     7: 'integer_array_value', 8: 'double_array_value',
                     9: 'string_array_value'}


def parameter_value(value):
    """
    Return a ``rcl_interfaces/ParameterValue`` as a Python value (``None`` when not set).

    :param value: the decoded message
    :returns: bool, int, float, str or a list of them
    """
    field_name = _PARAMETER_FIELDS.get(int(value.type))
    if field_name is None:
        return None
    held = getattr(value, field_name)
    return held.tolist() if hasattr(held, 'tolist') else \
        (list(held) if isinstance(held, (list, tuple)) else held)


def _parameter_changes(record):
    event = bag_format.deserialize(record.data, 'rcl_interfaces/msg/ParameterEvent')
    return [{'time_ns': record.log_time, 'stamp_ns': record.publish_time,
             'node': event.node, 'name': parameter.name,
             'value': parameter_value(parameter.value)}
            for parameter in event.changed_parameters]


def _diagnostics(record, latest):
    take_diagnostics(bag_format.deserialize(record.data, 'diagnostic_msgs/msg/DiagnosticArray'),
                     latest)


def analyze(path, duration=None):
    """
    Re-score a bag: DESIGN 7 metrics, estimate, transparency and timing.

    :param path: the bag directory
    :param duration: seconds to score (default: the scenario's duration)
    :returns: (the :class:`~pneu_teleop.runs.GraphRun`, the :class:`BagRun`, a dict of
        report sections: ``metrics``, ``estimate``, ``transparency``, ``timing``,
        ``parameter_changes``, ``counts``)
    """
    bag_run = read_run(path)
    scenario = bag_run.scenario
    lockstep = bag_run.mode in ('lockstep', 'offline')
    run = assemble(scenario, bag_run.samples, lockstep, duration)
    run.timing = dict(bag_run.diagnostics)
    report = {
        'bag': str(bag_run.bag.path),
        'mode': bag_run.mode,
        'run': dict(bag_run.bag.run),
        'samples': len(run.stamps),
        'missing_samples': run.missing,
        'estimate': estimate_figures(run),
        'transparency': transparency_figures(run, scenario),
        'timing': timing_figures(bag_run, scenario),
        'parameter_changes': bag_run.parameter_changes,
        'counts': bag_run.bag.statistics_counts(),
        'rejected_messages': bag_run.rejected,
        'node_diagnostics': bag_run.diagnostics,
    }
    return run, bag_run, report


def _finite_pairs(a, b):
    keep = np.isfinite(a) & np.isfinite(b)
    return a[keep], b[keep]


def estimate_figures(run):
    """
    Compare the disturbance estimate with the measured force.

    :param run: the :class:`~pneu_teleop.runs.GraphRun`
    :returns: {rms_error_N, max_abs_error_N, mean_error_N, final_error_N, samples}
    """
    estimate, force = _finite_pairs(run.estimate, run.force)
    if estimate.size == 0:
        return {'samples': 0}
    error = estimate - force
    return {'samples': int(error.size), 'rms_error_N': float(np.sqrt(np.mean(error ** 2))),
            'max_abs_error_N': float(np.max(np.abs(error))),
            'mean_error_N': float(np.mean(error)), 'final_error_N': float(error[-1])}


def transparency_figures(run, scenario, max_lag=200):
    """
    Compare the reflected force with ``force_scale`` times the reflector's input.

    :param run: the :class:`~pneu_teleop.runs.GraphRun`
    :param scenario: the scenario (its reflector settings)
    :param max_lag: the largest lag searched (samples)
    :returns: {source, force_scale, rms_error_N, gain, lag_ms, samples}
    """
    reflector = scenario.reflector
    source = run.estimate if reflector.source == 'estimate' else run.force
    target = reflector.force_scale * source
    feedback, target = _finite_pairs(run.feedback, target)
    figures = {'source': reflector.source, 'force_scale': reflector.force_scale,
               'samples': int(feedback.size)}
    if feedback.size < 2:
        return figures
    error = feedback - target
    denominator = float(np.dot(target, target))
    figures.update(rms_error_N=float(np.sqrt(np.mean(error ** 2))),
                   gain=float(np.dot(feedback, target) / denominator) if denominator else None)
    best, best_lag = math.inf, 0
    for lag in range(0, min(max_lag, feedback.size - 1) + 1):
        residual = float(np.mean((feedback[lag:] - target[:feedback.size - lag]) ** 2))
        if residual < best:
            best, best_lag = residual, lag
    figures['lag_ms'] = best_lag * scenario.sample_period * 1e3
    return figures


def _percentiles(values):
    if not values:
        return {}
    ordered = np.sort(np.asarray(values, dtype=float))
    pick = (lambda p: float(ordered[min(len(ordered) - 1,
                                        max(0, math.ceil(p / 100 * len(ordered)) - 1))]))
    return {'p50_ms': pick(50) * 1e3, 'p99_ms': pick(99) * 1e3, 'p999_ms': pick(99.9) * 1e3,
            'max_ms': float(ordered[-1]) * 1e3}


def timing_figures(bag_run, scenario):
    """
    Loop timing from the bag: rates, inter-arrival, stamp-grid and sequence gaps, latency.

    :param bag_run: the :class:`BagRun`
    :param scenario: the scenario (its sample period)
    :returns: {'topics': {name: figures}, 'state_to_command_ms': percentiles}
    """
    period_ns = to_ns(scenario.sample_period)
    state_stamps = [r[0] for r in bag_run.receipts.get('state', [])]
    origin = min(state_stamps) if state_stamps else 0
    topics = {}
    for key in PERIODIC:
        receipts = bag_run.receipts.get(key, [])
        if not receipts:
            continue
        log_times = np.array([r[1] for r in receipts], dtype=np.int64)
        # the plant's sample grid: a fading reflector's own stamps are off it
        stamps = sorted({r[0] for r in receipts if (r[0] - origin) % period_ns == 0})
        sequences = [r[2] for r in receipts if r[2]]
        span = (log_times.max() - log_times.min()) * 1e-9
        grid = (stamps[-1] - stamps[0]) // period_ns + 1 if stamps else 0
        arrivals = np.diff(np.sort(log_times)) * 1e-9
        figures = {'messages': len(receipts),
                   'rate_hz': (len(receipts) - 1) / span if span > 0 else None,
                   'samples_missing_on_grid': int(grid - len(stamps)),
                   'sequence_gaps': (int(max(sequences) - min(sequences) + 1 - len(sequences))
                                     if sequences else None),
                   'first_sequence': min(sequences) if sequences else None,
                   'last_sequence': max(sequences) if sequences else None}
        figures.update({f'interarrival_{k}': v
                        for k, v in _percentiles(list(arrivals)).items()})
        topics[TOPICS[key]] = figures
    state_times = {}
    for stamp, log, _ in bag_run.receipts.get('state', []):
        state_times.setdefault(stamp, log)
    answered = {}
    for stamp, log, _ in bag_run.receipts.get('command', []):
        # the first answer only: a latched fault repeats the last stamp's safe command
        answered.setdefault(stamp, log)
    latencies = [(log - state_times[stamp]) * 1e-9 for stamp, log in answered.items()
                 if stamp in state_times and log >= state_times[stamp]]
    return {'topics': topics, 'state_to_command': _percentiles(latencies)}


def csv_columns(run):
    """
    Return a run's per-sample signals for ``analyze --csv``.

    :param run: the :class:`~pneu_teleop.runs.GraphRun`
    :returns: an ordered dict of column name -> array (SI units)
    """
    applied = np.append(run.applied[1:], np.nan) if run.applied is not None else None
    return {'time': run.time, 'stamp_ns': np.asarray(run.stamps, dtype=np.int64),
            'x1_ref': run.x1_ref, 'x1': run.x1, 'x2': run.x2, 'error': run.x1_ref - run.x1,
            'command': run.command, 'applied': applied, 'force': run.force,
            'estimate': run.estimate, 'feedback': run.feedback}
