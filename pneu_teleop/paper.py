"""
Reproduce the paper's Table 2 and Figures 3-9 (``pneu-teleop paper``).

Every run comes from the shipped scenario files in ``config/paper/`` with ``--set``-style
overrides, simulated together by the batch engine. The paper leaves some choices open (step
shaping, ramp feed-forward, the preview the predictor is given, the predictor inputs, the
metric windows); :func:`explore_choices` scores each combination against the published
numbers so the README can say which choices come closest.
"""

import itertools
import json
import pathlib

import numpy as np

from pneu_teleop.core.batch import simulate_batch
from pneu_teleop.core.config import load_scenario, with_overrides
from pneu_teleop.core.metrics import format_metric
from pneu_teleop.plotting import plot_comparison
from pneu_teleop.share import config_dir

CASES = ('baseline_step', 'baseline_ramp', 'adaptive_step', 'adaptive_ramp',
         'predictive_step', 'predictive_ramp', 'adaptive_predictive_step',
         'adaptive_predictive_ramp')

# Table 2 of the paper, as published ('-' entries left out).
PUBLISHED = {
    'baseline_step': {'steady_state_error_mm': 0.0, 'overshoot_pct': 0.0,
                      'rise_time_s': 0.14, 'settling_time_s': 0.19},
    'baseline_ramp': {'steady_state_error_mm': 0.0, 'overshoot_pct': 0.0, 'rmse_mm': 0.43},
    'adaptive_step': {'steady_state_error_mm': 0.0, 'overshoot_pct': 0.69,
                      'rise_time_s': 0.12, 'settling_time_s': 0.17},
    'adaptive_ramp': {'steady_state_error_mm': 0.0, 'overshoot_pct': 0.10, 'rmse_mm': 0.41},
    'predictive_step': {'steady_state_error_mm': 0.0, 'overshoot_pct': 0.0,
                        'rise_time_s': 0.28, 'settling_time_s': 0.41},
    'predictive_ramp': {'steady_state_error_mm': 0.0, 'overshoot_pct': 0.0, 'rmse_mm': 0.76},
    'adaptive_predictive_step': {'steady_state_error_mm': 0.0, 'overshoot_pct': 2.20,
                                 'rise_time_s': 0.21, 'settling_time_s': 0.29},
    'adaptive_predictive_ramp': {'steady_state_error_mm': 0.0, 'overshoot_pct': 0.62,
                                 'rmse_mm': 0.65},
}

ROWS = (('steady_state_error_mm', 'Steady-state error (mm)'),
        ('overshoot_pct', 'Overshoot (%)'),
        ('rise_time_s', 'Rise time (s)'),
        ('settling_time_s', 'Settling time (s)'),
        ('rmse_mm', 'RMSE (mm)'))

# How far apart two values of a metric count as "one unit" when comparing with the paper.
SCALES = {'steady_state_error_mm': 0.1, 'overshoot_pct': 1.0, 'rise_time_s': 0.05,
          'settling_time_s': 0.05, 'rmse_mm': 0.1}


def paper_scenario(name, overrides=()):
    """
    Load a shipped paper scenario, with overrides.

    :param name: the file's stem, e.g. ``adaptive_step``
    :param overrides: ``node.param=value`` strings
    :returns: the :class:`~pneu_teleop.core.config.Scenario`
    """
    scenario = load_scenario(config_dir() / 'paper' / f'{name}.yaml')
    return with_overrides(scenario, overrides) if overrides else scenario


def whole_run_rmse_mm(trajectories):
    """
    Return the RMSE over the whole run (including before start_time), in mm.

    :param trajectories: a run's trajectories
    :returns: the RMSE, or ``None`` when non-finite
    """
    error = trajectories.x1_ref - trajectories.x1
    value = float(np.sqrt(np.mean(error * error)) * 1e3)
    return value if np.isfinite(value) else None


def distance_to_published(case, metrics):
    """
    Score how far a run's metrics are from the published Table 2 column.

    :param case: one of :data:`CASES`
    :param metrics: the run's metrics
    :returns: the sum of |ours - published| / scale over the published entries we compute
        (entries this package leaves undefined, such as a ramp's overshoot, do not count)
    """
    total = 0.0
    for name, published in PUBLISHED[case].items():
        ours = metrics.get(name)
        if ours is None:
            if case.endswith('_ramp') and name == 'overshoot_pct':
                continue
            return float('inf')
        total += abs(ours - published) / SCALES[name]
    return total


def table2(results):
    """
    Render this package's Table 2 beside the published one, as Markdown.

    :param results: {case: SimulationResult}
    :returns: the Markdown text
    """
    header = '| metric | ' + ' | '.join(
        f'{case.replace("_", " ")}: ours / paper' for case in CASES) + ' |'
    lines = [header, '|---' * (len(CASES) + 1) + '|']
    for name, label in ROWS:
        cells = []
        for case in CASES:
            ours = results[case].metrics.get(name)
            published = PUBLISHED[case].get(name)
            digits = 2
            cells.append(f'{format_metric(ours, digits)} / {format_metric(published, digits)}')
        lines.append(f'| {label} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def choice_variants(case):
    """
    List the open choices that apply to a case, as (label, overrides) pairs.

    Feed-forward matters only for ramps (a step has x2D = x3D = 0); the preview window and
    the predictor inputs only for the predictive modes.

    :param case: one of :data:`CASES`
    :returns: the variants; the first is the shipped file itself
    """
    dimensions = []
    if case.endswith('_ramp'):
        dimensions.append((('feed-forward on', ()),
                           ('feed-forward off', ('master_reference.feedforward=false',))))
    if case.startswith('predictive') or case.startswith('adaptive_predictive'):
        dimensions.append((('preview N', ()),
                           ('no preview', ('master_reference.preview_steps=0',))))
        dimensions.append((('control_law inputs', ()),
                           ('issued inputs', ('controller.predictor_inputs=issued',))))
    if not dimensions:
        return [('as shipped (no open choice applies)', [])]
    variants = []
    for parts in itertools.product(*dimensions):
        label = ', '.join(part[0] for part in parts)
        variants.append((label, [o for part in parts for o in part[1]]))
    return variants


def explore_choices(workers=0):
    """
    Score every combination of the open choices against the published Table 2.

    :param workers: processes for the batch engine
    :returns: {case: [(label, metrics, whole-run RMSE, distance), ...]} sorted by distance
    """
    jobs = [(case, label, paper_scenario(case, overrides))
            for case in CASES for label, overrides in choice_variants(case)]
    results = simulate_batch([job[2] for job in jobs], workers=workers)
    explored = {case: [] for case in CASES}
    for (case, label, _), result in zip(jobs, results):
        explored[case].append((label, result.metrics, whole_run_rmse_mm(result.trajectories),
                               distance_to_published(case, result.metrics)))
    for rows in explored.values():
        rows.sort(key=lambda row: row[3])
    return explored


def choices_markdown(explored):
    """
    Render the exploration of open choices as Markdown.

    :param explored: as from :func:`explore_choices`
    :returns: the Markdown text
    """
    lines = ['| case | choices | distance | rise (s) | settling (s) | overshoot (%) | '
             'RMSE from t0 (mm) | RMSE whole run (mm) |', '|---|---|---|---|---|---|---|---|']
    for case, rows in explored.items():
        for rank, (label, metrics, whole, distance) in enumerate(rows):
            marker = ' **closest**' if rank == 0 else ''
            lines.append(
                f'| {case} | {label}{marker} | {distance:.2f} | '
                f'{format_metric(metrics["rise_time_s"])} | '
                f'{format_metric(metrics["settling_time_s"])} | '
                f'{format_metric(metrics["overshoot_pct"], 2)} | '
                f'{format_metric(metrics["rmse_mm"])} | {format_metric(whole)} |')
    return '\n'.join(lines)


def figure_runs():
    """
    Define the runs of Figures 3-9.

    :returns: {figure stem: (title, [panel specs])}; a panel spec is (title, signal,
        reference signal, [(label, scenario name, overrides), ...])
    """
    c3s = (('c3 = 30', ()), ('c3 = 10', ('controller.c3=10.0',)),
           ('c3 = 50', ('controller.c3=50.0',)))
    figures = {
        'fig3_baseline': ('Figure 3: baseline controller (Eq. 9), no delay, no disturbance', [
            ('(A) step response', 'x1', 'x1_ref', [('baseline', 'baseline_step', ())]),
            ('(B) ramp', 'x1', 'x1_ref', [('baseline', 'baseline_ramp', ())])]),
    }
    for number, trajectory in ((4, 'step'), (5, 'ramp')):
        runs = [(label, f'adaptive_{trajectory}', over) for label, over in c3s]
        runs.append(('baseline (Eq. 9)', f'adaptive_{trajectory}', ('controller.mode=baseline',)))
        figures[f'fig{number}_adaptive_{trajectory}'] = (
            f'Figure {number}: adaptive controller (Eq. 16), d = 1 + 100 x1 + 10 x2, no delay', [
                (f'(A) {trajectory} response', 'x1', 'x1_ref', runs),
                ('(B) disturbance estimate', 'estimate', 'disturbance', runs[:3])])
    figures['fig6_predictive'] = (
        'Figure 6: predictive controller (Eq. 25), N = 20, no disturbance', [
            (f'({letter}) {trajectory}', 'x1', 'x1_ref', [
                ('predictive (Eq. 25)', f'predictive_{trajectory}', ()),
                ('baseline c1 = 25', f'predictive_{trajectory}', ('controller.mode=baseline',)),
                ('baseline c1 = 15', f'predictive_{trajectory}',
                 ('controller.mode=baseline', 'controller.c1=15.0'))])
            for letter, trajectory in (('A', 'step'), ('B', 'ramp'))])
    for number, trajectory in ((7, 'step'), (8, 'ramp')):
        runs = [(label, f'adaptive_predictive_{trajectory}', over) for label, over in c3s]
        runs.append(('predictive (Eq. 25)', f'adaptive_predictive_{trajectory}',
                     ('controller.mode=predictive',)))
        runs.append(('adaptive (Eq. 16), unstable', f'adaptive_predictive_{trajectory}',
                     ('controller.mode=adaptive',)))
        figures[f'fig{number}_adaptive_predictive_{trajectory}'] = (
            f'Figure {number}: adaptive-predictive controller (Eq. 36), N = 20, '
            f'd = 1 + 100 x1 + 10 x2', [
                (f'(A) {trajectory} response', 'x1', 'x1_ref', runs),
                ('(B) disturbance estimate', 'estimate', 'disturbance', runs[:3])])
    robust = [('adaptive-predictive, control_law inputs', 'robustness_ramp', ()),
              ('adaptive-predictive, issued inputs', 'robustness_ramp',
               ('controller.predictor_inputs=issued',)),
              ('adaptive (Eq. 16), c1 = 15, c3 = 10', 'robustness_ramp',
               ('controller.mode=adaptive', 'controller.c1=15.0', 'controller.c3=10.0'))]
    figures['fig9_robustness'] = (
        "Figure 9: robustness, d' = 1 + 200 x1 + 10 x2 + 0.1 sign(sin(pi t)), "
        'random delay 1..20', [
            ('(A) ramp response', 'x1', 'x1_ref', robust),
            ('(B) disturbance estimate', 'estimate', 'disturbance', robust)])
    return figures


def reproduce(out_dir, workers=0, log=print):
    """
    Write Table 2, the exploration of open choices and Figures 3-9 to a folder.

    :param out_dir: the folder (created if missing)
    :param workers: processes for the batch engine
    :param log: where progress lines go
    :returns: {'table2': {case: metrics}, 'closest': {case: label}, 'files': [...]}
    """
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table_results = dict(zip(CASES, simulate_batch([paper_scenario(c) for c in CASES],
                                                   workers=workers)))
    table = table2(table_results)
    (out / 'table2.md').write_text(table + '\n', encoding='utf-8')
    files = [out / 'table2.md']
    log('Table 2 (this package / published):\n' + table + '\n')
    explored = explore_choices(workers)
    (out / 'choices.md').write_text(choices_markdown(explored) + '\n', encoding='utf-8')
    files.append(out / 'choices.md')
    closest = {case: rows[0][0] for case, rows in explored.items()}
    log('Open choices closest to the published numbers:')
    for case, label in closest.items():
        log(f'  {case:26s} {label} (distance {explored[case][0][3]:.2f})')
    figures = figure_runs()
    specs = [(stem, panel_index, run_index, run)
             for stem, (_, panels) in figures.items()
             for panel_index, panel in enumerate(panels)
             for run_index, run in enumerate(panel[3])]
    unique = {}
    for _, _, _, (_, name, overrides) in specs:
        unique.setdefault((name, tuple(overrides)), None)
    keys = list(unique)
    runs = simulate_batch([paper_scenario(name, overrides) for name, overrides in keys],
                          workers=workers)
    by_key = dict(zip(keys, runs))
    for stem, (title, panels) in figures.items():
        rendered = [{'title': panel_title, 'signal': signal, 'reference': reference,
                     'runs': [(label, by_key[(name, tuple(over))].trajectories)
                              for label, name, over in panel_runs]}
                    for panel_title, signal, reference, panel_runs in panels]
        path = out / f'{stem}.png'
        plot_comparison(rendered, path, title)
        files.append(path)
    summary = {'table2': {case: table_results[case].metrics for case in CASES},
               'published': PUBLISHED, 'closest': closest,
               'figure_metrics': {f'{name} {" ".join(over)}'.strip(): by_key[(name, over)].metrics
                                  for name, over in keys}}
    (out / 'paper.json').write_text(json.dumps(summary, indent=2) + '\n', encoding='utf-8')
    files.append(out / 'paper.json')
    log(f'Wrote {len(files)} files to {out}/')
    return {'table2': summary['table2'], 'closest': closest, 'files': [str(f) for f in files]}
