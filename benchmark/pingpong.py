"""
The floor for a 1 kHz loop on this machine: a bare rclpy ping-pong between two processes.

``ping`` publishes a stamped ``sensor_msgs/JointState`` on a 1 kHz steady timer;
``pong`` answers each with a ``sensor_msgs/FluidPressure`` carrying the same stamp (no
computation), as the controller answers the plant. ``ping`` measures its timer's rate and
period error and the ping-to-pong latency, and prints them as JSON when stopped by SIGINT.
Both use the EventsExecutor and the package's QoS.

Usage: python benchmark/pingpong.py ping|pong [--priority P]
"""

import json
import os
import signal
import sys
import time

from pneu_teleop.core.loop_stats import LoopStats
from pneu_teleop.interface.stamps import set_stamp, stamp_ns
from pneu_teleop.nodes.lifecycle import apply_realtime_priority
from pneu_teleop.nodes.qos import CONTROL_QOS, PUBLISH_QOS
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from sensor_msgs.msg import FluidPressure, JointState


def bench_node(prefix):
    """
    Start a benchmark process's node from ``sys.argv`` (``ROLE [--priority P]``).

    :param prefix: the node's name before the role
    :returns: (role, node, a Future that SIGINT completes, the loop statistics)
    """
    role = sys.argv[1]
    priority = int(sys.argv[3]) if len(sys.argv) > 3 and sys.argv[2] == '--priority' else 0
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = Future()
    signal.signal(signal.SIGINT, lambda signum, frame: stop.set_result(True))
    node = rclpy.create_node(f'{prefix}{role}')
    apply_realtime_priority(priority, node.get_logger())
    return role, node, stop, LoopStats(0.001, window=10 ** 6)


def spin_and_report(node, stop, summary):
    """
    Spin ``node`` until ``stop`` completes, print ``summary()`` as JSON, and leave at once.

    :param node: the benchmark's node
    :param stop: the Future SIGINT completes (from :func:`bench_node`)
    :param summary: returns the figures to print, or ``None`` to print nothing
    """
    executor = EventsExecutor()
    executor.add_node(node)
    while not stop.done():
        executor.spin_until_future_complete(stop, timeout_sec=1.0)
    figures = summary()
    if figures is not None:
        print(json.dumps(figures), flush=True)
    node.destroy_node()
    executor.shutdown()
    rclpy.try_shutdown()
    os._exit(0)  # rclpy's threads must not delay the parent's collection of the figures


def main():
    """Run one side of the ping-pong."""
    role, node, stop, stats = bench_node('bench_')
    if role == 'ping':
        publisher = node.create_publisher(JointState, '/bench/ping', PUBLISH_QOS)
        message = JointState(name=['insertion'], position=[0.0], velocity=[0.0])

        def tick():
            now = time.monotonic()
            set_stamp(message.header, node.get_clock().now().nanoseconds)
            publisher.publish(message)
            stats.tick(now)

        def answer(reply):
            latency = (node.get_clock().now().nanoseconds - stamp_ns(reply.header.stamp)) * 1e-9
            stats.add_latency(latency)

        node.create_subscription(FluidPressure, '/bench/pong', answer, CONTROL_QOS)
        node.create_timer(0.001, tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
    else:
        publisher = node.create_publisher(FluidPressure, '/bench/pong', PUBLISH_QOS)
        reply = FluidPressure()

        def echo(ping):
            reply.header.stamp = ping.header.stamp
            publisher.publish(reply)

        node.create_subscription(JointState, '/bench/ping', echo, CONTROL_QOS)
    spin_and_report(node, stop, stats.summary if role == 'ping' else lambda: None)


if __name__ == '__main__':
    main()
