"""
Lockstep speed of the graph, with the run observer and without any external subscriber.

With the observer: :func:`pneu_teleop.graph_run.run_graph` (its speed: simulated over wall
time, from the first state to the last command). Without: the graph's processes alone, told
to start on their own subscribers (the controller and the master); this process takes only
``/diagnostics`` and reads the plant's sample index in its once-a-second figures: the speed
is the samples it advanced between two of them, over their receive times.
"""

import os
import pathlib
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from pneu_teleop.core.config import load_scenario, with_overrides
from pneu_teleop.graph_run import MODULES, run_graph, write_parameter_file
from pneu_teleop.processes import cpu_seconds, start_process, stop_processes
from pneu_teleop.runs import take_diagnostics
import rclpy
from rclpy.experimental import EventsExecutor

SCENARIO = pathlib.Path(__file__).resolve().parents[1] / 'config' / 'paper' / \
    'adaptive_predictive_ramp.yaml'
STARTUP_S = 60.0


def scenario(seconds):
    """Return the adaptive-predictive ramp lasting `seconds` of simulated time."""
    return with_overrides(load_scenario(SCENARIO), [f'master_reference.duration={seconds}'])


def with_observer(seconds, composed, intra_process, work):
    """Return the lockstep speed of a run observed by the run observer."""
    run = run_graph(scenario(seconds), lockstep=True, composed=composed, log_dir=work,
                    extra_parameters={'intra_process': intra_process})
    return run.speed


def alone(seconds, composed, intra_process, work):
    """
    Return the lockstep speed of the graph with no subscriber outside it.

    :param seconds: wall-clock seconds to measure over
    :returns: (simulated seconds per wall-clock second, CPU of the graph in cores)
    """
    work = pathlib.Path(work)
    work.mkdir(parents=True, exist_ok=True)
    params = work / 'scenario.yaml'
    # long enough never to end while measured
    write_parameter_file(scenario(1000.0), params, {
        'lockstep': True, 'use_sim_time': True, 'wait_for_subscribers': 2,
        'intra_process': intra_process})
    groups = {'graph': 'pneu_teleop.nodes.graph'} if composed else dict(MODULES)
    env = dict(os.environ)
    command = ['--ros-args', '--params-file', str(params)]
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_lockstep_diagnostics', context=context)
    seen = []  # (receive time, plant sample, CPU seconds of the graph's processes)

    def on_diagnostics(message):
        figures = {}
        take_diagnostics(message, figures)
        plant = figures.get('plant_simulator')
        if plant and plant.get('sample', 0) > 0:
            cpu = sum(cpu_seconds(p.pid) or 0.0 for p in processes.values())
            seen.append((time.monotonic(), plant['sample'], cpu))

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    processes = {name: start_process([sys.executable, '-m', module] + command,
                                     work / f'{name}.log', env)
                 for name, module in groups.items()}
    try:
        deadline = time.monotonic() + STARTUP_S + seconds
        while time.monotonic() < deadline and \
                (not seen or seen[-1][0] - seen[0][0] < seconds):
            executor.spin_once(timeout_sec=0.1)
    finally:
        stop_processes(processes)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    if len(seen) < 2:
        return None, None
    (t0, k0, cpu0), (t1, k1, cpu1) = seen[0], seen[-1]
    period = scenario(1.0).sample_period
    return (k1 - k0) * period / (t1 - t0), (cpu1 - cpu0) / (t1 - t0)
