"""
The ``pneu-teleop`` command: everything that is not a single node (DESIGN section 6).

Verbs: ``simulate``, ``sweep``, ``paper``, ``run``, ``analyze``, ``compare``, ``recover``,
``replay``, ``tune``, ``params``. Errors print one line on stderr and exit non-zero (2 for a bad
scenario or argument, 1 for a failure while running, 130 when interrupted).
"""

import argparse
import csv
import itertools
import json
import math
import pathlib
import sys

from pneu_teleop.core.batch import simulate_batch
from pneu_teleop.core.config import load_scenarios, parse_override, with_overrides
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.metrics import format_metric, METRIC_NAMES
from pneu_teleop.core.simulation import CHANNEL_UNITS, simulate
from pneu_teleop.interrupt import INTERRUPT

EXIT_FAILURE = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class CommandError(RuntimeError):
    """A verb could not do its job; the message says why."""


class ProgressBar:
    """
    A one-line progress bar on stderr, drawn only when stderr is a terminal.

    :param label: what is counted
    :param stream: where to draw (default: stderr)
    """

    def __init__(self, label, stream=None):
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty()
        self._last = -1

    def __call__(self, done, total):
        """
        Redraw the bar.

        :param done: work done
        :param total: all the work
        """
        if not self.enabled or total <= 0:
            return
        percent = int(100 * done / total)
        if percent == self._last:
            return
        self._last = percent
        filled = percent // 4
        self.stream.write(f'\r{self.label} [{"#" * filled}{"." * (25 - filled)}] {percent:3d}%')
        if done >= total:
            self.stream.write('\n')
        self.stream.flush()


def _json_value(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def metrics_json(metrics):
    """
    Return metrics ready for JSON (non-finite numbers become null).

    :param metrics: a metrics dict
    :returns: the cleaned dict
    """
    return {name: _json_value(value) for name, value in metrics.items()}


def write_trajectories_csv(trajectories, path):
    """
    Write a run's trajectories as CSV, one row per sample, units in the header.

    :param trajectories: a :class:`~pneu_teleop.core.simulation.Trajectories`
    :param path: the file to write
    """
    columns = trajectories.as_columns()
    with open(path, 'w', newline='', encoding='utf-8') as handle:
        writer = csv.writer(handle)
        writer.writerow([f'{name} [{CHANNEL_UNITS[name]}]' for name in columns])
        for row in zip(*columns.values()):
            writer.writerow([repr(float(value)) for value in row])


def print_metrics(metrics, out):
    for name in METRIC_NAMES:
        out.write(f'  {name:24s} {format_metric(metrics[name])}\n')
    if metrics.get('unstable_at_s') is not None:
        out.write(f'  {"unstable_at_s":24s} {metrics["unstable_at_s"]:.3f}\n')


def load_scenario_or_bag(paths, overrides=()):
    """
    Load a scenario from parameter files (later ones override), or from a bag's one.

    :param paths: ROS 2 parameter files, or one bag directory
    :param overrides: ``node.param=value`` strings
    :returns: the :class:`~pneu_teleop.core.config.Scenario`
    :raises ConfigError: as :func:`~pneu_teleop.core.config.load_scenarios`
    """
    paths = [paths] if isinstance(paths, (str, pathlib.Path)) else list(paths)
    if any(pathlib.Path(path).is_dir() for path in paths):
        if len(paths) > 1:
            raise ConfigError(f'{" ".join(map(str, paths))}: a bag is simulated alone')
        from pneu_teleop.bag.analysis import scenario_of
        from pneu_teleop.bag.reader import open_bag
        return with_overrides(scenario_of(open_bag(paths[0])), overrides)
    return load_scenarios(paths, overrides)


def files_label(paths):
    """
    Name one or several scenario files as the reports do.

    :param paths: the files
    :returns: ``a.yaml`` or ``a.yaml + b.yaml``
    """
    return ' + '.join(str(path) for path in paths)


def refuse_existing(path):
    if path and pathlib.Path(path).exists():
        raise ConfigError(f'--record {path}: exists; a bag is never overwritten')


def cmd_simulate(args, out):
    """
    Run one scenario offline and report its metrics.

    :param args: parsed arguments
    :param out: where to print
    :returns: the exit code
    """
    scenario = load_scenario_or_bag(args.file, args.set)
    label = files_label(args.file)
    refuse_existing(args.record)
    result = simulate(scenario)
    if args.record:
        from pneu_teleop.bag.offline import record_simulation
        from pneu_teleop.core.config import parameter_file_text
        record_simulation(result, args.record, parameter_file_text(scenario))
    if args.csv:
        write_trajectories_csv(result.trajectories, args.csv)
    if args.plot:
        from pneu_teleop.plotting import plot_run
        plot_run(result.trajectories, args.plot, title=label)
    if args.json:
        json.dump({'scenario': label, 'overrides': list(args.set),
                   'metrics': metrics_json(result.metrics), 'warnings': list(scenario.warnings)},
                  out, indent=2)
        out.write('\n')
        return 0
    for warning in scenario.warnings:
        sys.stderr.write(f'warning: {warning}\n')
    controller, reference = scenario.controller, scenario.reference
    out.write(f'{label}: {controller.mode}, {reference.trajectory}, '
              f'N = {controller.delay_steps} (plant {scenario.plant.delay_steps}, '
              f'{scenario.plant.delay_mode}), {reference.duration:g} s\n')
    print_metrics(result.metrics, out)
    for label, path in (('csv', args.csv), ('plot', args.plot), ('bag', args.record)):
        if path:
            out.write(f'  {label:24s} {path}\n')
    return 0


def parse_grid(text):
    """
    Parse a ``--grid node.param=v1,v2,...`` argument.

    :param text: the argument
    :returns: (key ``node.param``, list of ``node.param=value`` overrides)
    :raises ConfigError: when it is not of that form
    """
    key, sep, values = text.partition('=')
    if not sep or not values.strip():
        raise ConfigError(f'--grid {text!r}: expected node.param=v1,v2,...')
    overrides = [f'{key.strip()}={value.strip()}' for value in values.split(',')]
    for override in overrides:
        parse_override(override)
    return key.strip(), overrides


def cmd_sweep(args, out):
    """
    Run every combination of the grids offline, with the batch engine.

    :param args: parsed arguments
    :param out: where to print
    :returns: the exit code
    """
    base = load_scenarios(args.file, args.set)
    grids = [parse_grid(text) for text in args.grid]
    keys = [key for key, _ in grids]
    if len(set(keys)) != len(keys):
        raise ConfigError('--grid: each parameter may be swept once')
    combinations = list(itertools.product(*[overrides for _, overrides in grids]))
    scenarios = [with_overrides(base, combo) for combo in combinations]
    progress = ProgressBar(f'sweep {len(scenarios)} scenarios')
    results = simulate_batch(scenarios, progress=progress, workers=args.workers,
                             trajectories=False)
    rows = []
    for combo, result in zip(combinations, results):
        params = {key: parse_override(over)[2] for key, over in zip(keys, combo)}
        rows.append({'params': params, 'metrics': metrics_json(result.metrics)})
    if args.csv:
        with open(args.csv, 'w', newline='', encoding='utf-8') as handle:
            writer = csv.writer(handle)
            writer.writerow(keys + list(METRIC_NAMES))
            for row in rows:
                writer.writerow([row['params'][k] for k in keys]
                                + [row['metrics'][m] for m in METRIC_NAMES])
    if args.json:
        json.dump(rows, out, indent=2)
        out.write('\n')
        return 0
    widths = [max(len(k), 10) for k in keys]
    header = '  '.join(k.ljust(w) for k, w in zip(keys, widths))
    out.write(header + '  ' + '  '.join(f'{m:>12.12s}' for m in METRIC_NAMES) + '\n')
    for row in rows:
        cells = '  '.join(str(row['params'][k]).ljust(w) for k, w in zip(keys, widths))
        out.write(cells + '  ' + '  '.join(f'{format_metric(row["metrics"][m]):>12s}'
                                           for m in METRIC_NAMES) + '\n')
    return 0


def cmd_paper(args, out):
    """
    Reproduce the paper's Table 2 and Figures 3-9.

    :param args: parsed arguments
    :param out: where to print
    :returns: the exit code
    """
    from pneu_teleop.paper import reproduce
    reproduce(args.out, workers=args.workers, log=lambda line: out.write(line + '\n'))
    return 0


def cmd_params(args, out):
    """
    Print the parameter reference.

    :param args: parsed arguments
    :param out: where to print
    :returns: the exit code
    """
    from pneu_teleop.core.parameters import markdown_reference
    out.write(markdown_reference() + '\n')
    return 0


def build_parser():
    """
    Build the argument parser.

    :returns: the :class:`argparse.ArgumentParser`
    """
    parser = argparse.ArgumentParser(
        prog='pneu-teleop',
        description='Adaptive-predictive teleoperation of a pneumatic needle-insertion stage.')
    verbs = parser.add_subparsers(dest='verb', required=True, metavar='VERB')

    simulate_parser = verbs.add_parser('simulate', help='run a scenario offline (no ROS)')
    simulate_parser.add_argument('file', nargs='+', metavar='FILE',
                                 help='scenario: ROS 2 parameter files (later ones override '
                                 'earlier ones, as repeated --params-file), or a bag (its '
                                 'recorded scenario)')
    simulate_parser.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=V',
                                 help='override a parameter (repeatable)')
    simulate_parser.add_argument('--json', action='store_true', help='print JSON')
    simulate_parser.add_argument('--plot', metavar='PNG', help='write a figure of the run')
    simulate_parser.add_argument('--csv', metavar='CSV', help='write every sample as CSV')
    simulate_parser.add_argument('--record', metavar='DIR',
                                 help='write the run as a bag (the layout of a ROS run)')
    simulate_parser.set_defaults(handler=cmd_simulate)

    sweep_parser = verbs.add_parser('sweep', help='run every combination of parameter grids')
    sweep_parser.add_argument('file', nargs='+', metavar='FILE',
                              help='scenario: ROS 2 parameter files, later ones overriding')
    sweep_parser.add_argument('--grid', action='append', required=True,
                              metavar='NODE.PARAM=V1,V2,...', help='values to sweep')
    sweep_parser.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=V',
                              help='override a parameter for every run')
    sweep_parser.add_argument('--json', action='store_true', help='print JSON')
    sweep_parser.add_argument('--csv', metavar='CSV', help='write one row per combination')
    sweep_parser.add_argument('--workers', type=int, default=0,
                              help='processes (default: one per CPU)')
    sweep_parser.set_defaults(handler=cmd_sweep)

    paper_parser = verbs.add_parser('paper', help="reproduce the paper's Table 2 and figures")
    paper_parser.add_argument('--out', default='paper_results', metavar='DIR',
                              help='output folder (default: paper_results)')
    paper_parser.add_argument('--workers', type=int, default=0,
                              help='processes (default: one per CPU)')
    paper_parser.set_defaults(handler=cmd_paper)

    from pneu_teleop.cli_run import add_parser as add_run_parser
    add_run_parser(verbs)

    from pneu_teleop.cli_bag import add_parsers
    add_parsers(verbs)

    from pneu_teleop.cli_tune import add_parser as add_tune_parser
    add_tune_parser(verbs)

    params_parser = verbs.add_parser('params', help='print the parameter reference (Markdown)')
    params_parser.set_defaults(handler=cmd_params)
    return parser


def main(argv=None, out=None):
    """
    Run the command line.

    :param argv: arguments (default: ``sys.argv[1:]``)
    :param out: where to print (default: stdout)
    :returns: the exit code
    """
    out = out or sys.stdout
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args, out)
    except ConfigError as error:
        sys.stderr.write(f'pneu-teleop: error: {error}\n')
        return EXIT_USAGE
    except (CommandError, OSError) as error:
        sys.stderr.write(f'pneu-teleop: error: {error}\n')
        return EXIT_FAILURE
    except KeyboardInterrupt:
        sys.stderr.write('pneu-teleop: interrupted\n')
        return EXIT_INTERRUPTED
    finally:
        INTERRUPT.await_forced_exit()  # a second Ctrl-C's exit code, 130, is the one


if __name__ == '__main__':
    sys.exit(main())
