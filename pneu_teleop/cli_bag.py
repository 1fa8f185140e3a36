"""
The bag verbs of ``pneu-teleop``: ``analyze``, ``compare``, ``recover``, ``replay``.

They read (or repair, or republish) a bag from ``pneu-teleop run --record``,
``pneu-teleop simulate --record`` or ``ros2 run pneu_teleop recorder``.
"""

import csv
import json
import math

from pneu_teleop.core.metrics import format_metric, METRIC_NAMES

TIMING_COLUMNS = ('messages', 'rate_hz', 'samples_missing_on_grid', 'sequence_gaps',
                  'interarrival_p50_ms', 'interarrival_p99_ms', 'interarrival_max_ms')
TIMING_LABELS = ('messages', 'rate Hz', 'missing stamps', 'sequence gaps', 'arrival p50 ms',
                 'arrival p99 ms', 'arrival max ms')


def _clean(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def _fmt(value, digits=3):
    if value is None:
        return '-'
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return format_metric(value, digits)
    return str(value)


def write_columns_csv(columns, path):
    """
    Write per-sample columns as CSV, one row per sample.

    :param columns: {name: array}
    :param path: the file
    """
    with open(path, 'w', newline='', encoding='utf-8') as handle:
        writer = csv.writer(handle)
        writer.writerow(list(columns))
        for row in zip(*columns.values()):
            writer.writerow([repr(int(v)) if name == 'stamp_ns' else repr(float(v))
                             for name, v in zip(columns, row)])


def cmd_analyze(args, out):
    """
    Re-score a bag and print (or write) what it shows.

    :param args: parsed arguments
    :param out: where to print
    :returns: the exit code
    """
    from pneu_teleop.bag.analysis import analyze, csv_columns
    run, bag_run, report = analyze(args.bag, args.duration)
    if args.csv:
        write_columns_csv(csv_columns(run), args.csv)
    if args.plot:
        from pneu_teleop.plotting import plot_bag
        plot_bag(run, bag_run.scenario, args.plot, title=f'{args.bag} ({bag_run.mode})')
    if args.json:
        json.dump(_clean({'bag': str(args.bag), 'metrics': run.metrics, **report}), out,
                  indent=2, default=str)
        out.write('\n')
        return 0
    scenario = bag_run.scenario
    info = bag_run.bag.run
    out.write(f'{args.bag}: {bag_run.mode} run of {scenario.controller.mode}, '
              f'{scenario.reference.trajectory}; recorded {info.get("start_time", "?")} on '
              f'{info.get("host", "?")} by pneu_teleop {info.get("package_version", "?")}\n')
    out.write(f'  samples scored           {report["samples"]}')
    out.write(f'  (missing: {report["missing_samples"]})\n' if report['missing_samples']
              else '\n')
    out.write('metrics (DESIGN 7):\n')
    for name in METRIC_NAMES:
        out.write(f'  {name:24s} {_fmt(run.metrics[name])}\n')
    estimate = report['estimate']
    out.write('disturbance estimate against the measured force:\n')
    for key in ('rms_error_N', 'max_abs_error_N', 'mean_error_N', 'final_error_N'):
        out.write(f'  {key:24s} {_fmt(estimate.get(key))}\n')
    transparency = report['transparency']
    out.write(f'force feedback against {transparency["force_scale"]:g} x '
              f'{transparency["source"]}:\n')
    for key in ('rms_error_N', 'gain', 'lag_ms'):
        out.write(f'  {key:24s} {_fmt(transparency.get(key))}\n')
    timing = report['timing']
    out.write('timing (from the bag: stamps, receive times, sequence numbers):\n')
    out.write(f'  {"topic":34s}' + ''.join(f'{label:>15s}' for label in TIMING_LABELS)
              + '\n')
    for topic, figures in timing['topics'].items():
        cells = ''.join(f'{_fmt(figures.get(c)):>15s}' for c in TIMING_COLUMNS)
        out.write(f'  {topic:34s}{cells}\n')
    latency = timing['state_to_command']
    if latency:
        out.write('  state -> command at the recorder: ' + ', '.join(
            f'{k[:-3]} {_fmt(v)} ms' for k, v in latency.items()) + '\n')
    changes = report['parameter_changes']
    out.write(f'parameter changes during the run: {len(changes)}\n')
    for change in changes:
        out.write(f'  {change["time_ns"]} {change["node"]}.{change["name"]} = '
                  f'{change["value"]!r}\n')
    for label, path in (('csv', args.csv), ('plot', args.plot)):
        if path:
            out.write(f'{label}: {path}\n')
    return 0


def cmd_compare(args, out):
    """
    Print the metrics of several bags side by side.

    :param args: parsed arguments
    :param out: where to print
    :returns: the exit code
    """
    from pneu_teleop.bag.analysis import analyze
    rows = []
    for bag in args.bags:
        run, bag_run, report = analyze(bag, args.duration)
        scenario = bag_run.scenario
        rows.append({'bag': str(bag), 'mode': bag_run.mode,
                     'controller': scenario.controller.mode,
                     **{name: run.metrics[name] for name in METRIC_NAMES},
                     'estimate_rms_error_N': report['estimate'].get('rms_error_N'),
                     'feedback_rms_error_N': report['transparency'].get('rms_error_N')})
    if args.json:
        json.dump(_clean(rows), out, indent=2)
        out.write('\n')
        return 0
    if args.csv:
        with open(args.csv, 'w', newline='', encoding='utf-8') as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(_clean(rows))
    names = list(rows[0])
    width = max(12, *(len(row['bag']) for row in rows))
    out.write(f'{"":26s}' + ''.join(f'{row["bag"][-width:]:>{width + 2}s}' for row in rows)
              + '\n')
    for name in names[1:]:
        out.write(f'{name:26s}' + ''.join(f'{_fmt(row[name]):>{width + 2}s}' for row in rows)
                  + '\n')
    if args.csv:
        out.write(f'csv: {args.csv}\n')
    return 0


def cmd_recover(args, out):
    """
    Repair a killed bag in place and say what was kept.

    :param args: parsed arguments
    :param out: where to print
    :returns: the exit code
    """
    from pneu_teleop.bag.recover import recover
    report = recover(args.bag)
    if report.already_valid:
        out.write(f'{report.bag}: already a complete bag ({report.messages} messages); '
                  f'nothing to do\n')
        return 0
    out.write(f'{report.bag}: recovered {report.messages} messages '
              f'({report.kept_bytes} of {report.file_bytes} bytes kept; stopped: '
              f'{report.stop_reason})\n')
    for topic, count in sorted(report.counts.items()):
        out.write(f'  {topic:36s} {count}\n')
    out.write(f'  damaged file kept as {report.damaged_file}\n')
    return 0


def cmd_replay(args, out):
    """
    Republish a bag (the ``replay`` node, in this process) until its end.

    :param args: parsed arguments
    :param out: where to print
    :returns: the exit code
    """
    from pneu_teleop.nodes.replay import main
    ros_args = ['pneu-teleop', '--ros-args', '-p', f'bag:={args.bag}',
                '-p', f'rate:={float(args.rate)}', '-p', f'loop:={str(args.loop).lower()}',
                '-p', f'clock:={str(not args.no_clock).lower()}',
                '-p', f'wait_for_subscribers:={args.wait_for_subscribers}']
    if args.topics:
        ros_args += ['-p', 'topics:=[' + ','.join(f"'{t}'" for t in args.topics) + ']']
    return main(ros_args)


def _report_options(parser, rows):
    parser.add_argument('--json', action='store_true', help='print JSON')
    parser.add_argument('--csv', metavar='CSV', help=f'write {rows} as CSV')
    parser.add_argument('--duration', type=float, metavar='S',
                        help="seconds to score (default: the recorded scenario's duration)")


def add_parsers(verbs):
    """
    Add the bag verbs to the ``pneu-teleop`` parser.

    :param verbs: the sub-parsers object
    """
    analyze_parser = verbs.add_parser('analyze', help='metrics, timing and plots from a bag')
    analyze_parser.add_argument('bag', help='bag directory')
    analyze_parser.add_argument('--plot', metavar='PNG', help='write a figure of the run')
    _report_options(analyze_parser, 'every sample')
    analyze_parser.set_defaults(handler=cmd_analyze)

    compare_parser = verbs.add_parser('compare', help='metrics of several bags side by side')
    compare_parser.add_argument('bags', nargs='+', help='bag directories')
    _report_options(compare_parser, 'one row per bag')
    compare_parser.set_defaults(handler=cmd_compare)

    recover_parser = verbs.add_parser('recover', help='repair the bag of a killed recorder')
    recover_parser.add_argument('bag', help='bag directory')
    recover_parser.set_defaults(handler=cmd_recover)

    replay_parser = verbs.add_parser('replay', help="republish a bag's topics")
    replay_parser.add_argument('bag', help='bag directory')
    replay_parser.add_argument('--rate', type=float, default=1.0, metavar='R',
                               help='speed factor (default 1)')
    replay_parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                               help='topics to replay (default: all but /parameter_events)')
    replay_parser.add_argument('--loop', action='store_true', help='start again at the end')
    replay_parser.add_argument('--no-clock', action='store_true', help='do not publish /clock')
    replay_parser.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                               help='start once every topic has N matched subscribers')
    replay_parser.set_defaults(handler=cmd_replay)
