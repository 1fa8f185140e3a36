"""
The fault campaign (``make reliability``): every case, one after the other, and the table.

Each row is a case: its expectation, the measured figures of its checks, and pass or fail
(every check held). The node cases (:mod:`pneu_teleop.faults.cases`) run on one host; the
link cases (:mod:`pneu_teleop.faults.link_cases`: partition, loss, bursts, jitter,
reordering) on the two-host layout.

``python -m pneu_teleop.faults.campaign [--only REGEX] [--soak S] [--fuzz S] [--out DIR]``
"""

import argparse
import json
import os
import pathlib
import re
import sys
import tempfile
import time
import traceback

from pneu_teleop.core.config import load_scenario
from pneu_teleop.core.fault_checks import Verdict
from pneu_teleop.faults import cases, link_cases

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENARIO = ROOT / 'config' / 'teleop.yaml'
KILL_EXPECT = {
    'master_reference': 'safe command within timeout + 2 periods, at the cylinder one line '
                        'delay later, fault latched, no resume',
    'plant_simulator': 'safe command within timeout + 2 periods, fault latched, no resume',
    'controller': "the actuator's watchdog vents within command_timeout + 2 T + N T, stays",
    'force_reflector': 'no fault, control goes on',
    'recorder': 'the graph goes on; recover repairs the bag, no gap',
}
STALL_EXPECT = {
    'short': 'no fault, no safe command, no unsafe command',
    'long': 'as a kill; no self-resume after SIGCONT; clean after reset_fault + enable',
    'benign': 'no fault, no unsafe command, nothing lost',
}


def case_list(soak_s, fuzz_s):
    """
    Return the campaign: (name, expectation, function of a Case).

    :param soak_s: the soak's length (s; 600 in a full campaign)
    :param fuzz_s: the malformed-input run's length (s)
    """
    entries = []
    for victim in cases.NODES:
        entries.append((f'SIGKILL {victim}', KILL_EXPECT[victim],
                        lambda case, v=victim: cases.kill(case, v)))
    for seconds in (0.02, 0.2, 2.0):
        for victim in cases.NODES:
            long_stall = seconds > cases.INPUT_TIMEOUT_S
            kind = 'benign' if victim in ('force_reflector', 'recorder') else \
                ('long' if long_stall else 'short')
            entries.append((f'SIGSTOP {victim} {seconds * 1e3:.0f} ms', STALL_EXPECT[kind],
                            lambda case, v=victim, s=seconds: cases.stall(case, v, s)))
    for victim in ('controller', 'master_reference'):
        entries.append((f'restart {victim}', 'safe until reset_fault + enable, then tracking '
                        'without restarting the others',
                        lambda case, v=victim: cases.restart(case, v)))
    entries += [
        (f'malformed input {fuzz_s:.0f} s, 2 kHz', 'every rejected message counted, none used',
         lambda case: cases.fuzz(case, fuzz_s)),
        ('parameter storm 200/s', 'invalid refused with the reason, valid applied; loop rate '
         'against the quiet seconds before', lambda case: cases.storm(case, 5.0)),
        ('recorder disk full', 'ERROR on /diagnostics, graph runs on, bag readable to then',
         lambda case: cases.recorder_disk(case, read_only=False)),
        ('recorder directory unwritable', 'ERROR on /diagnostics, graph runs on',
         lambda case: cases.recorder_disk(case, read_only=True)),
        (f'soak {soak_s / 60:.0f} min', 'no gap; RSS growth < 5 MB after the first minute; '
         'fds constant', lambda case: cases.soak(case, soak_s)),
    ]
    return entries + link_cases.entries()


def run_case(name, function, work, domain, scenario, priority=50):
    """
    Run one case; an exception is a failed row, not the end of the campaign.

    :returns: (verdicts, seconds)
    """
    started = time.monotonic()
    case = cases.Case(scenario, work, domain, priority)
    try:
        verdicts = function(case)
    except Exception as error:  # noqa: B902 a failed case is a row of the table
        (work / 'error.txt').write_text(traceback.format_exc(), encoding='utf-8')
        verdicts = [Verdict('case ran', False, f'{type(error).__name__}: {error}'[:120])]
    finally:
        case.close_all()
    return verdicts, time.monotonic() - started


def table(rows):
    """
    Format the campaign's rows as a Markdown table.

    :param rows: [(case, expectation, verdicts, seconds)]
    :returns: the text
    """
    lines = ['| case | expectation | measured | result |', '|---|---|---|---|']
    for name, expectation, verdicts, _ in rows:
        passed = all(v.passed for v in verdicts)
        measured = '; '.join(f'{v.check}: {v.figure}' + ('' if v.passed else ' **(fail)**')
                             for v in verdicts)
        lines.append(f"| {name} | {expectation} | {measured} | {'pass' if passed else 'FAIL'} |")
    return '\n'.join(lines)


def main(argv=None):
    """Run the campaign; print the table; exit 1 if a case failed."""
    parser = argparse.ArgumentParser(description='the fault campaign')
    parser.add_argument('--only', default='', help='run the cases whose name matches')
    parser.add_argument('--soak', type=float, default=600.0, help='soak length (s)')
    parser.add_argument('--fuzz', type=float, default=30.0, help='malformed input (s)')
    parser.add_argument('--out', default='', help="keep every case's logs and bag here")
    parser.add_argument('--json', default='', help='write the rows as JSON here')
    parser.add_argument('--priority', type=int, default=50,
                        help="the nodes' SCHED_FIFO priority (realtime_priority)")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out or tempfile.mkdtemp(prefix='pneu_teleop_faults_'))
    scenario = load_scenario(SCENARIO)
    base = int(os.environ.get('PNEU_TELEOP_FAULT_DOMAIN', '200'))
    rows = []
    entries = [e for e in case_list(args.soak, args.fuzz) if re.search(args.only, e[0])]
    for index, (name, expectation, function) in enumerate(entries):
        work = out / re.sub(r'[^a-z0-9]+', '_', name.lower()).strip('_')
        sys.stderr.write(f'[{index + 1}/{len(entries)}] {name} ... ')
        sys.stderr.flush()
        verdicts, seconds = run_case(name, function, work, base + index % 30, scenario,
                                     args.priority)
        passed = all(v.passed for v in verdicts)
        sys.stderr.write(f"{'pass' if passed else 'FAIL'} ({seconds:.0f} s)\n")
        rows.append((name, expectation, verdicts, seconds))
    print(f'fault campaign ({cases.environment_note()}); logs in {out}')
    print(table(rows))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(
            [{'case': n, 'expectation': e, 'seconds': s,
              'verdicts': [x._asdict() for x in v]}
             for n, e, v, s in rows], indent=2), encoding='utf-8')
    return 0 if all(all(x.passed for x in v) for _, _, v, _ in rows) else 1


if __name__ == '__main__':
    sys.exit(main())
