"""
``pneu-teleop run``: the ROS 2 graph of a scenario, its metrics, loop timing and deaths.

A node that dies during a real-time run is reported at once; the others keep running to the
end of the run, and the run then fails (exit 1) naming the dead nodes.
"""

import json
import sys

from pneu_teleop.cli import (
    CommandError, EXIT_USAGE, metrics_json, print_metrics, refuse_existing)
from pneu_teleop.core.config import load_scenarios
from pneu_teleop.core.live_view import check_address
from pneu_teleop.core.metrics import format_metric

# said on stderr once every node is up and the first state has arrived
RUNNING = 'pneu-teleop: the graph is running (Ctrl-C stops it)'


def add_parser(verbs):
    """
    Add the ``run`` verb to the command's subparsers.

    :param verbs: the ``add_subparsers`` object
    """
    run_parser = verbs.add_parser('run', help='run the ROS 2 graph of a scenario')
    run_parser.add_argument('file', nargs='+', metavar='FILE',
                            help='scenario: ROS 2 parameter files, later ones overriding '
                            'earlier ones (each node gets them all, in order)')
    run_parser.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=V',
                            help='override a parameter (repeatable)')
    run_parser.add_argument('--lockstep', action='store_true',
                            help='deterministic sim-time run, as fast as the graph goes')
    run_parser.add_argument('--composed', action='store_true',
                            help='all nodes in one process (default: one process per node)')
    run_parser.add_argument('--duration', type=float, metavar='S',
                            help="seconds to run (default: the scenario's duration)")
    run_parser.add_argument('--logs', metavar='DIR', help="keep the nodes' logs here")
    run_parser.add_argument('--plot', metavar='PNG', help='write a figure of the run')
    run_parser.add_argument('--json', action='store_true', help='print JSON')
    run_parser.add_argument('--record', metavar='DIR',
                            help='record the run to this bag; the metrics come from it')
    run_parser.add_argument('--hosts', metavar='master,slave',
                            help='run on two network hosts of this machine (needs root)')
    run_parser.add_argument('--link', metavar='SPEC', default='',
                            help='the link between the hosts: delay=10ms,jitter=2ms,loss=1%%,'
                            '... (README, "Two hosts and a link")')
    run_parser.add_argument('--controller-on', choices=('slave', 'master'), default='slave',
                            help='the host the controller runs on (default: slave)')
    view = run_parser.add_argument_group('live view (Foxglove)')
    view.add_argument('--view', action='store_true',
                      help='run live_view too: the graph in Foxglove at ws://HOST:PORT')
    view.add_argument('--view-port', type=int, default=8765, metavar='PORT',
                      help='its port (default 8765)')
    view.add_argument('--view-host', default='127.0.0.1', metavar='HOST',
                      help='its address (default 127.0.0.1; another needs TLS or '
                           '--view-insecure)')
    view.add_argument('--view-tls-cert', default='', metavar='PEM', help='serve wss:// only')
    view.add_argument('--view-tls-key', default='', metavar='PEM', help='the key of the cert')
    view.add_argument('--view-insecure', action='store_true',
                      help='allow plain ws:// on a non-loopback --view-host')
    run_parser.set_defaults(handler=cmd_run)


def view_parameters(args):
    """
    Return the ``live_view`` parameters of ``run --view``, or ``None`` without ``--view``.

    :param args: parsed arguments
    :returns: {name: value} or ``None``
    :raises ConfigError: a non-loopback address without TLS or --view-insecure
    """
    if not args.view:
        return None
    check_address(args.view_host, args.view_tls_cert, args.view_tls_key, args.view_insecure)
    return {'host': args.view_host, 'port': args.view_port, 'tls_cert': args.view_tls_cert,
            'tls_key': args.view_tls_key, 'insecure': args.view_insecure}


def cmd_run(args, out):
    """
    Start the ROS 2 graph of a scenario, run it, stop it, print metrics and loop timing.

    :param args: parsed arguments
    :param out: where to print
    :returns: the exit code
    """
    from pneu_teleop.graph_run import GraphError, run_graph
    from pneu_teleop.hosts import HostsError
    scenario = load_scenarios(args.file, args.set)
    label = ' + '.join(args.file)
    refuse_existing(args.record)
    hosts = _hosts_layout(args)
    if hosts is EXIT_USAGE:
        return EXIT_USAGE
    view = view_parameters(args)
    layout = 'composed' if args.composed else 'process per node'
    time_base = 'lockstep' if args.lockstep else 'real time'
    if not args.json:
        out.write(f'{label}: {scenario.controller.mode}, {scenario.reference.trajectory}, '
                  f'{time_base}, {layout}\n')
        out.flush()
    try:
        run = run_graph(scenario, lockstep=args.lockstep, composed=args.composed,
                        duration=args.duration, log_dir=args.logs, record=args.record,
                        observe_forces=bool(args.plot), started=_say_running, hosts=hosts,
                        params_files=args.file, view=view)
    except (GraphError, HostsError) as error:
        raise CommandError(str(error)) from None
    timing = {node: {key: figures.get(key) for key in TIMING_KEYS if key in figures}
              for node, figures in sorted(run.timing.items())}
    if args.plot:
        from pneu_teleop.plotting import plot_bag, plot_run
        title = f'{label}: ROS 2 graph, {time_base}, {layout}'
        if args.record:
            plot_bag(run, scenario, args.plot, title=title)
        else:
            plot_run(run.trajectories(), args.plot, title=title)
    if args.json:
        json.dump({'scenario': label, 'overrides': list(args.set),
                   'lockstep': args.lockstep, 'composed': args.composed,
                   'metrics': metrics_json(run.metrics), 'timing': timing,
                   'samples': int(run.x1.size), 'missing_samples': run.missing,
                   'lockstep_speed': run.speed, 'cpu_percent': run.cpu_percent,
                   'exit_codes': run.exit_codes, 'deaths': run.deaths, 'bag': args.record,
                   'metrics_source': run.metrics_source, 'link': run.link}, out, indent=2)
        out.write('\n')
        return _deaths_code(run)
    _print_run(run, timing, args, out)
    return _deaths_code(run)


def _hosts_layout(args):
    """
    Return the two-host layout the arguments ask for (None: one host).

    :returns: a :class:`~pneu_teleop.graph_hosts.HostsLayout`, None, or ``EXIT_USAGE``
        after saying in one line why the arguments are refused
    :raises LinkSpecError: a bad ``--link`` (a ConfigError: exit 2)
    """
    from pneu_teleop.core.link import parse_link
    if args.hosts is None:
        if args.link or args.controller_on != 'slave':
            return _refuse('--link and --controller-on need --hosts master,slave')
        return None
    if args.hosts != 'master,slave':
        return _refuse(f'--hosts {args.hosts}: the hosts are master,slave')
    if args.composed:
        return _refuse('--composed puts every node in one process: not with --hosts')
    link = parse_link(args.link)
    from pneu_teleop.graph_hosts import HostsLayout
    from pneu_teleop.hosts import NetAdminRequired, require_net_admin
    try:
        require_net_admin()
    except NetAdminRequired as error:
        return _refuse(str(error))
    return HostsLayout(link=link, controller_on=args.controller_on)


def _refuse(reason):
    sys.stderr.write(f'pneu-teleop: error: {reason}\n')
    return EXIT_USAGE


def _say_running():
    sys.stderr.write(f'{RUNNING}\n')
    sys.stderr.flush()


def _deaths_code(run):
    """Return 1 (and say so on stderr) if a node died during the run, else 0."""
    if not run.deaths:
        return 0
    sys.stderr.write('pneu-teleop: error: nodes died during the run: ' + ', '.join(
        f'{name} (exit code {code})' for name, code in sorted(run.deaths.items())) + '\n')
    return 1


def _print_run(run, timing, args, out):
    """Print a graph run's metrics, loop timing, speed and CPU."""
    out.write(f'metrics (from {run.metrics_source}):\n')
    print_metrics(run.metrics, out)
    if run.missing:
        out.write(f'  missing samples          {run.missing}\n')
    out.write('loop timing (from /diagnostics):\n')
    out.write(f'  {"node":18s} ' + ' '.join(f'{key:>16s}' for key in TIMING_KEYS) + '\n')
    for node, figures in timing.items():
        cells = ' '.join(f'{format_metric(_as_float(figures.get(key)), 3):>16s}'
                         for key in TIMING_KEYS)
        out.write(f'  {node:18s} {cells}\n')
    if run.speed is not None:
        out.write(f'lockstep speed: {run.speed:.2f} simulated s per wall-clock s\n')
    cpu = ', '.join(f'{name} {value:.0f} %' for name, value in sorted(run.cpu_percent.items()))
    out.write(f'CPU (of one core): {cpu}\n')
    if args.record:
        out.write(f'bag: {args.record} ({run.recorded_messages} messages; '
                  f'"pneu-teleop analyze {args.record}" for more)\n')
    if args.plot:
        out.write(f'plot: {args.plot}\n')
    if run.link:
        _print_link(run.link, out)


def _print_link(link, out):
    """Print the link's specification and what its relay did."""
    out.write(f'link: {link["spec"]} (controller on the {link["controller_on"]}; '
              f'namespaces {", ".join(link["namespaces"].values())}, removed)\n')
    relay = link['relay']
    if relay is None:
        out.write('  the relay gave no figures (it died)\n')
        return
    for way in ('master_to_slave', 'slave_to_master'):
        figures = relay[way]
        out.write(f'  {way.replace("_", " "):16s} passed {figures["passed"]}, dropped '
                  f'{figures["dropped"]} {figures["dropped_by"] or ""}, duplicated '
                  f'{figures["duplicated"]}, delayed {figures["delayed"]}, delay p50 '
                  f'{format_metric(figures["delay_p50_ms"], 3)} ms, p99 '
                  f'{format_metric(figures["delay_p99_ms"], 3)} ms\n')
    out.write(f'  relay CPU (of one core) {format_metric(relay["relay_cpu_percent"], 1)} %\n')


TIMING_KEYS = ('rate_hz', 'period_error_p99_ms', 'overruns', 'ticks_skipped',
               'latency_p50_ms', 'latency_p99_ms')


def _as_float(value):
    return float(value) if isinstance(value, (int, float)) else None
