"""
``pneu-teleop tune``: gains designed against a specification, robust over a set of plants.

The verb parses its options into the core's tuning problem
(:mod:`pneu_teleop.core.tuning`, :mod:`pneu_teleop.core.tuning_problem`), runs an optimiser
(:mod:`pneu_teleop.core.optimizers`) with a progress bar, and reports: text, ``--json``, a
ROS 2 parameter file for the controller alone (``--out``) and a figure (``--plot``). Exit 0
when the specification is met on every plant, 3 when no candidate met it (the best
compromise is reported, with the binding constraint, and never as a pass).
"""

import json
import math
import pathlib

from pneu_teleop.cli import metrics_json, ProgressBar
from pneu_teleop.core import ros_yaml
from pneu_teleop.core.config import load_scenarios
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.optimizers import DEFAULT, optimize, OPTIMIZERS
from pneu_teleop.core.parameters import TRAJECTORIES
from pneu_teleop.core.tuning import (
    OBJECTIVES, parse_robust, parse_spec, parse_tunables, ROBUST_MODES, robust_plants,
    SPEC_UNITS)
from pneu_teleop.core.tuning_problem import TuningProblem

EXIT_INFEASIBLE = 3
PAPER_SPEC = 'rise<=0.15,settle<=0.2,overshoot<=1,sse<=0.01'


def add_parser(verbs):
    """
    Add the ``tune`` verb to the command's subparsers.

    :param verbs: the ``add_subparsers`` object
    """
    parser = verbs.add_parser('tune', help='tune controller gains against a specification')
    parser.add_argument('files', nargs='+', metavar='FILE',
                        help='ROS 2 parameter files, later ones overriding earlier ones')
    parser.add_argument('--spec', default=PAPER_SPEC,
                        help=f'upper bounds on DESIGN 7 metrics (default: {PAPER_SPEC})')
    parser.add_argument('--objective', default='rmse', choices=OBJECTIVES,
                        help='minimised: ramp rmse (mm), itae (mm s^2) or settle (s)')
    parser.add_argument('--tune', default='controller.c1,controller.c2,controller.c3',
                        help='controller parameters, each optionally =lo..hi')
    parser.add_argument('--robust', action='append', default=[],
                        metavar='NODE.PARAM=LO..HI', help='an uncertain parameter (repeatable)')
    parser.add_argument('--robust-mode', default='worst', choices=ROBUST_MODES,
                        help='how the objective aggregates the plants (the spec: always '
                        'every plant)')
    parser.add_argument('--robust-samples', default='grid',
                        help='grid (3 per range), grid:K or random:N')
    parser.add_argument('--scenarios', help='trajectories to tune on at once, e.g. step,ramp '
                        "(default: the file's)")
    parser.add_argument('--optimizer', default=DEFAULT, choices=OPTIMIZERS)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--budget', type=int, default=240, help='candidates at most')
    parser.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=V',
                        help='override a parameter (repeatable)')
    parser.add_argument('--workers', type=int, default=0,
                        help='processes (default: one per CPU)')
    parser.add_argument('--json', action='store_true', help='print JSON')
    parser.add_argument('--out', metavar='YAML', help='write the tuned controller parameters')
    parser.add_argument('--plot', metavar='PNG',
                        help='responses before and after, and the score against candidates')
    parser.set_defaults(handler=cmd_tune)


def _problem(args):
    base = load_scenarios(args.files, args.set)
    kinds = None
    if args.scenarios:
        kinds = [kind.strip() for kind in args.scenarios.split(',') if kind.strip()]
        for kind in kinds:
            if kind not in TRAJECTORIES or kind == 'device':
                raise ConfigError(f'--scenarios {kind!r}: a scripted trajectory, one of '
                                  f'{", ".join(t for t in TRAJECTORIES if t != "device")}')
    axes = tuple(parse_robust(text, base) for text in args.robust)
    plants = robust_plants(axes, args.robust_samples, args.seed)
    problem = TuningProblem(base, parse_tunables(args.tune, base.sample_period),
                            parse_spec(args.spec), args.objective, args.robust_mode, plants,
                            kinds, workers=args.workers)
    return problem, axes


def cmd_tune(args, out):
    """
    Tune, report, and write what was asked.

    :param args: parsed arguments
    :param out: where to print
    :returns: 0 when the specification is met, 3 when it is not
    """
    problem, axes = _problem(args)
    start = {t.name: getattr(problem.base.controller, t.name) for t in problem.tunables}
    before = problem.evaluate([start], record=False)[0]
    progress = ProgressBar(f'tune {args.budget} candidates x {len(problem.cases)} cases')
    optimize(args.optimizer, problem, args.budget, args.seed, progress)
    best = problem.best()
    report = _report(args, problem, axes, before, best)
    if args.out:
        pathlib.Path(args.out).write_text(tuned_file_text(report), encoding='utf-8')
    if args.plot:
        from pneu_teleop.plotting import plot_tuning
        plot_tuning(problem, before, best, args.plot)
    if args.json:
        json.dump(report, out, indent=2)
        out.write('\n')
    else:
        _print(report, out)
    return 0 if report['meets'] else EXIT_INFEASIBLE


def _report(args, problem, axes, before, best):
    def assessed(evaluation):
        return {'parameters': evaluation.values, 'simulated': evaluation.simulated,
                'hard_violations': evaluation.hard_violations, 'meets': evaluation.meets,
                'worst_case': metrics_json(evaluation.worst),
                'objective': _finite(evaluation.objective)}
    return {
        'files': [str(f) for f in args.files], 'overrides': list(args.set),
        'spec': [b.text() for b in problem.spec], 'objective': args.objective,
        'robust_mode': args.robust_mode, 'robust': [a.text() for a in axes],
        'robust_samples': args.robust_samples, 'plants': len(problem.plants),
        'scenarios': problem.kinds, 'cases': len(problem.cases),
        'optimizer': args.optimizer, 'seed': args.seed, 'budget': args.budget,
        'candidates': len(problem.history), 'simulated': problem.simulated,
        'scenario_evaluations': problem.simulated * len(problem.cases),
        'meets': best.meets, 'binding': problem.binding(),
        'best_seen': metrics_json(problem.best_seen()),
        'before': assessed(before), 'tuned': assessed(best),
        'history': [_finite(e.score) for e in problem.history]}


def _finite(value):
    return value if isinstance(value, float) and math.isfinite(value) else None


def _verdict(report):
    plants = f'{report["plants"]} plant{"s" * (report["plants"] != 1)}'
    if report['meets']:
        return f'MET on every one of {plants} x {", ".join(report["scenarios"])}'
    seen = report['best_seen']
    limits = dict(b.split('<=') for b in report['spec'])
    binding = '; '.join(
        f'{key} (best worst case over every candidate: {seen[key]:.4g} {SPEC_UNITS[key]} > '
        f'{limits[key]})' if key in seen and seen[key] is not None and
        seen[key] > float(limits[key]) else key for key in report['binding'])
    return (f'NOT MET: no candidate of {report["candidates"]} meets it on all {plants}; best '
            f'compromise below; binding constraint: {binding}')


def _metrics_text(worst):
    return ', '.join(f'{key} {value:.4g} {SPEC_UNITS[key]}' if value is not None else
                     f'{key} -' for key, value in worst.items())


def tuned_file_text(report: dict) -> str:
    """
    Return the tuned ROS 2 parameter file: a comment header, then the controller's section.

    :param report: the report of :func:`cmd_tune`
    :returns: the YAML text (nothing in it depends on the clock, so a seed gives one file)
    """
    tuned = report['tuned']
    robust = ', '.join(report['robust']) or 'none (the nominal plant)'
    objective = tuned['objective']
    lines = [
        '# Controller parameters from "pneu-teleop tune"; give this file after the scenario:',
        f'#   pneu-teleop simulate {" ".join(report["files"])} THIS_FILE',
        '#   ros2 run pneu_teleop controller --ros-args --params-file SCENARIO '
        '--params-file THIS_FILE',
        f'# scenario: {" + ".join(report["files"])}'
        + (f' with --set {" ".join(report["overrides"])}' if report['overrides'] else ''),
        f'# spec: {",".join(report["spec"]) or "none"}: {_verdict(report)}',
        f'# robust set: {robust} ({report["robust_samples"]}, {report["plants"]} plants) x '
        f'scenarios {", ".join(report["scenarios"])}',
        f'# worst-case metrics (tuned): {_metrics_text(tuned["worst_case"])}',
        f'# worst-case metrics (before: {_gains_text(report["before"]["parameters"])}): '
        f'{_metrics_text(report["before"]["worst_case"])}',
        f'# objective: {report["objective"]} ({report["robust_mode"]} over the plants) = '
        + (f'{objective:.6g}' if objective is not None else 'none'),
        f'# optimizer: {report["optimizer"]}, seed {report["seed"]}, budget '
        f'{report["budget"]} ({report["candidates"]} candidates, {report["simulated"]} '
        f'simulated)',
    ]
    body = ros_yaml.dump({'controller': {'ros__parameters': dict(tuned['parameters'])}})
    return '\n'.join(lines) + '\n' + body


def _gains_text(values):
    return ', '.join(f'{name} = {value:g}' for name, value in values.items())


def _print(report, out):
    out.write(f'{" + ".join(report["files"])}: {report["plants"]} plants x '
              f'{", ".join(report["scenarios"])} = {report["cases"]} cases per candidate; '
              f'{report["optimizer"]}, seed {report["seed"]}: {report["candidates"]} '
              f'candidates, {report["simulated"]} simulated '
              f'({report["scenario_evaluations"]} scenario runs)\n')
    out.write(f'spec {",".join(report["spec"]) or "none"}: {_verdict(report)}\n')
    for label in ('before', 'tuned'):
        entry = report[label]
        objective = entry['objective']
        out.write(f'  {label:7s} {_gains_text(entry["parameters"])}\n')
        if not entry['simulated']:
            out.write(f'          not simulated: {"; ".join(entry["hard_violations"])}\n')
            continue
        out.write(f'          worst case: {_metrics_text(entry["worst_case"])}\n')
        out.write(f'          {report["objective"]} ({report["robust_mode"]}) '
                  + (f'{objective:.5g}' if objective is not None else '-')
                  + f'; meets the spec: {"yes" if entry["meets"] else "NO"}\n')
