"""
The cost of the graph's topics themselves: one process publishing the six topics at 1 kHz.

``floor``: one rclpy process that publishes, on a 1 kHz steady timer, the graph's six
control topics as pre-serialized bytes with the package's QoS (a 21-point reference window,
the state, the force, the command, the estimate and the feedback, all stamped with the
tick's time), and takes one raw subscription (the command, as the plant does); no other
work. It measures its own timer as the plant does (rate, period error, ticks skipped) and
prints the figures as JSON when stopped by SIGINT.

``view``: a separate process that subscribes to the six topics raw (RELIABLE, as the run
observer does) and measures what it receives: the rate and the share of inter-arrival gaps
over 1.5 ms of the state, and the state-to-command latency seen from outside (the receive
time of each command less its stamp, the stamp of the state it answers). It works beside
the floor and beside the graph alike.

Usage: python benchmark/six_topics.py floor|view [--priority P]
"""

import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from pingpong import bench_node, spin_and_report  # noqa: E402 (this script's folder)
from pneu_teleop.core.loop_stats import LoopStats  # noqa: E402
from pneu_teleop.core.sample_grid import due_sample  # noqa: E402
from pneu_teleop.interface.topics import TOPICS  # noqa: E402
from pneu_teleop.interface.wire import (  # noqa: E402
    PressureCodec, StateCodec, WindowCodec, WrenchCodec)
from pneu_teleop.nodes.qos import CONTROL_QOS, PUBLISH_QOS, RECORD_QOS  # noqa: E402
from rclpy.clock import Clock, ClockType  # noqa: E402
from sensor_msgs.msg import FluidPressure, JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

PERIOD_NS = 1_000_000
POINTS = 21
GAP_S = 0.0015
TYPES = {'reference': JointTrajectory, 'state': JointState, 'command': FluidPressure,
         'force': WrenchStamped, 'estimate': WrenchStamped, 'feedback': WrenchStamped}


def floor(node, stats):
    """Publish the six topics pre-serialized at 1 kHz; take the command raw."""
    publishers = {role: node.create_publisher(kind, TOPICS[role], PUBLISH_QOS)
                  for role, kind in TYPES.items()}
    state, pressure, wrench = StateCodec(), PressureCodec(), WrenchCodec()
    window = WindowCodec(POINTS, PERIOD_NS)
    zeros = [0.0] * POINTS
    steady = Clock(clock_type=ClockType.STEADY_TIME)
    clock = node.get_clock()
    start = {'ns': None, 'k': 0}

    def tick():
        now_ns = steady.now().nanoseconds
        if start['ns'] is None:
            start['ns'] = now_ns
        due = due_sample(now_ns - start['ns'], PERIOD_NS)
        skipped = max(0, due - start['k'] - 1)
        start['k'] = due
        stamp = clock.now().nanoseconds
        publishers['reference'].publish(window.encode(stamp, zeros, zeros, zeros))
        publishers['state'].publish(state.encode(stamp, 0.0, 0.0, 0.0))
        publishers['force'].publish(wrench.encode(stamp, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        publishers['command'].publish(pressure.encode(stamp, 0.0, 0.0))
        publishers['estimate'].publish(wrench.encode(stamp, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        publishers['feedback'].publish(wrench.encode(stamp, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        stats.tick(now_ns * 1e-9, skipped=skipped)

    def on_command(data):
        pressure.decode(data)

    node.create_subscription(FluidPressure, TOPICS['command'], on_command, CONTROL_QOS,
                             raw=True)
    node.create_timer(0.001, tick, clock=steady)


class View:
    """Receive the six topics raw and measure them from outside."""

    def __init__(self, node):
        self.node = node
        self.state_codec = StateCodec()
        self.pressure_codec = PressureCodec()
        self.counts = dict.fromkeys(TYPES, 0)
        self.state_times = []
        self.latency = LoopStats(0.001, window=10 ** 7)
        for role, kind in TYPES.items():
            node.create_subscription(kind, TOPICS[role], self._taker(role), RECORD_QOS,
                                     raw=True)

    def _taker(self, role):
        def take(data):
            self.counts[role] += 1
            if role == 'state':
                self.state_times.append(time.monotonic())
            elif role == 'command':
                decoded = self.pressure_codec.decode(data)
                if decoded is not None:
                    now = self.node.get_clock().now().nanoseconds
                    self.latency.add_latency((now - decoded[0]) * 1e-9)
        return take

    def summary(self):
        """Return the rate, the gaps and the latency seen from outside."""
        times = self.state_times
        gaps = [b - a for a, b in zip(times, times[1:])]
        figures = {f'{role}_messages': count for role, count in self.counts.items()}
        if len(times) > 1:
            figures['state_rate_hz'] = (len(times) - 1) / (times[-1] - times[0])
            figures['state_gaps_over_1_5ms_pct'] = \
                100.0 * sum(gap > GAP_S for gap in gaps) / len(gaps)
        summary = self.latency.summary()
        figures.update({key: value for key, value in summary.items() if 'latency' in key})
        return figures


def main():
    """Run the floor or the view until SIGINT; print its figures."""
    role, node, stop, stats = bench_node('bench_six_topics_')
    view = None
    if role == 'floor':
        floor(node, stats)
    else:
        view = View(node)
    spin_and_report(node, stop, stats.summary if view is None else view.summary)


if __name__ == '__main__':
    main()
