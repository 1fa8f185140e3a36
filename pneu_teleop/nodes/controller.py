"""
The ``controller`` node: the slave controller of DESIGN section 1 around the core.

It computes when a state arrives (the lowest latency): for the state x(t_k) it takes the
reference window stamped t_k if it has it (in lockstep the master publishes one sample
ahead, so it has), else the newest window, shifted to start at t_k by its stamp (real time,
where master and plant keep their own sample clocks; counted as ``unpaired_references``); in
lockstep it waits for the window of t_k, and states that arrive meanwhile (a replayed bag
does not wait for answers) queue up and are answered in order. The command carries the
state's stamp.

Safety (DESIGN, issue 3):

- a malformed or non-finite state or reference is dropped and counted
  (``rejected_inputs``), never used;
- until a state and a reference have both arrived once, states are answered with the safe
  command (start-up, not a fault; counted as ``waiting_for_reference``);
- a state older than ``state_timeout`` or a reference older than ``reference_timeout``
  (wall clock, checked at 200 Hz and confirmed on the next check, so a stall of this process
  is not taken for a dead input; in real time a window older than the state by more than
  ``reference_timeout`` is never used: the state waits for a fresher one, counted as
  ``stale_reference_waits``, so a stall of this process cannot answer queued states from a
  dead master's last window;
  ``lockstep_timeout`` for both in lockstep, where sim time may legitimately pause), or a
  computed command that is not finite, latches a fault:
  from then on every command is the safe command (``safe_mode: vent`` = 0 Pa,
  ``hold`` = the last valid command, both clipped to the limits), published on each state
  and at 200 Hz while no state arrives;
- the fault shows on ``/diagnostics`` (ERROR) and stays until ``~/reset_fault``
  (``std_srvs/Trigger``) succeeds, which it does only with fresh inputs; the reset restarts
  the estimator and the command history;
- on shutdown the node publishes the safe command;
- no command is ever non-finite or outside ``[pressure_min, pressure_max]``.
"""

import collections

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from pneu_teleop.core import parameters as P
from pneu_teleop.core.config import controller_config
from pneu_teleop.core.controllers import Controller
from pneu_teleop.interface.wire import (
    PressureCodec, StateCodec, window_from_message, WindowCodec, WrenchCodec)
from pneu_teleop.nodes.common import (
    finite, input_qos, JOINT, LoopStats, publish_qos, run_nodes, stamp_ns, StampedBuffer,
    TeleopNode, TOPICS)
from sensor_msgs.msg import FluidPressure, JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

WATCHDOG_PERIOD = 0.005


class ControllerNode(TeleopNode):
    """
    The adaptive-predictive slave controller.

    :param kwargs: passed to :class:`rclpy.node.Node`
    """

    NODE = P.CONTROLLER
    BUILDER = staticmethod(controller_config)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.lockstep = self.values['lockstep']
        self.controller = Controller(self.config)
        self.loop = LoopStats(self.period, self.values['stats_window'])
        self.counters.update(unpaired_references=0, faults=0, duplicate_states=0,
                             waiting_for_reference=0, stale_reference_waits=0)
        # lockstep: windows may run ahead of states (a replayed bag), keep a second's worth
        self.references = StampedBuffer(1024 if self.lockstep else 64)
        self.pending_state = None
        self.waiting_states = collections.deque()  # lockstep: states awaiting their window
        self.last_answer = None
        self.last_state_time = None
        self.last_reference_time = None
        self.last_valid_command = 0.0
        self.fault = ''
        self.stale_seen = False  # the previous watchdog check found an input stale
        self.state_codec = StateCodec()
        self.pressure_codec = PressureCodec()
        self.wrench_codec = WrenchCodec()
        writers = publish_qos(self.lockstep)
        self.command_pub = self.create_publisher(FluidPressure, TOPICS['command'], writers)
        self.estimate_pub = self.create_publisher(WrenchStamped, TOPICS['estimate'], writers)
        inputs = input_qos(self.lockstep)
        self.create_subscription(JointState, TOPICS['state'], self.on_state_bytes, inputs,
                                 raw=True)
        # raw: decoded by WindowCodec, ten times faster than rclpy message objects
        self.codec = WindowCodec(self.config.delay_steps + 1, self.period_ns)
        self.create_subscription(JointTrajectory, TOPICS['reference'], self.on_reference_bytes,
                                 inputs, raw=True)
        self.create_service(Trigger, '~/reset_fault', self.on_reset)
        self.create_timer(WATCHDOG_PERIOD, self.on_watchdog, clock=self.steady)

    def apply(self, config):
        """
        Hand a new configuration to the core; it takes effect at the next sample, bumplessly.

        :param config: the new configuration
        """
        self.controller.configure(config)

    # inputs -----------------------------------------------------------------------------
    def on_state_bytes(self, data):
        """
        Take a serialized state.

        :param data: CDR bytes of a ``sensor_msgs/JointState``
        """
        decoded = self.decode(self.state_codec, data)
        if decoded is not None:
            self.take_state(decoded[0], decoded[1], decoded[2])

    def on_state(self, message):
        """
        Take a state message.

        :param message: ``sensor_msgs/JointState``
        """
        state = _parse_state(message)
        if state is None:
            self.counters['rejected_inputs'] += 1
            return
        self.take_state(stamp_ns(message.header.stamp), state[0], state[1])

    def take_state(self, stamp, x1, x2):
        """
        Take x(t_k) and answer it with u_k.

        :param stamp: the state's stamp (ns)
        :param x1: position (m)
        :param x2: rate (m/s)
        """
        if not finite(x1, x2):
            self.counters['rejected_inputs'] += 1
            return
        state = (x1, x2)
        self.last_state_time = self.monotonic()
        if self.last_answer is not None and self.last_answer[0] == stamp:
            self.counters['duplicate_states'] += 1  # lockstep re-send: same answer again
            self._publish(stamp, self.last_answer[1], self.last_answer[2])
            return
        if self.lockstep:
            newest = self.waiting_states[-1][0] if self.waiting_states else \
                (self.last_answer[0] if self.last_answer is not None else None)
            if newest is not None and stamp <= newest:
                # a re-send of a state already taken: each sample is computed once
                self.counters['duplicate_states'] += 1
                return
            self.waiting_states.append((stamp, state[0], state[1]))
            self._answer_waiting()
            return
        self.pending_state = (stamp, state[0], state[1])
        self._try_compute()

    def _answer_waiting(self):
        """Lockstep: answer the waiting states in order, each once its window is here."""
        while self.waiting_states and self.pending_state is None and (
                self.fault or self.references.get(self.waiting_states[0][0]) is not None):
            self.pending_state = self.waiting_states.popleft()
            self._try_compute()

    def on_reference_bytes(self, data):
        """
        Store a serialized reference window under its stamp.

        :param data: CDR bytes of a ``trajectory_msgs/JointTrajectory``
        """
        decoded = self.decode(self.codec, data)
        if decoded is not None:
            self._store_window(decoded[0], decoded[1:])

    def on_reference(self, message):
        """
        Store a reference window under its stamp.

        :param message: ``trajectory_msgs/JointTrajectory``
        """
        decoded = window_from_message(message)
        if decoded is None:
            self.counters['rejected_inputs'] += 1
            return
        self._store_window(decoded[0], decoded[1:])

    def _store_window(self, stamp, window):
        if not finite(*window[0], *window[1], *window[2]):
            self.counters['rejected_inputs'] += 1
            return
        self.last_reference_time = self.monotonic()
        self.references.put(stamp, window)
        if self.lockstep:
            self._answer_waiting()
        elif self.pending_state is not None:
            self._try_compute()

    def _try_compute(self):
        stamp, x1, x2 = self.pending_state
        window = self.references.get(stamp)
        if window is None:
            if self.lockstep and not self.fault:
                return  # wait for the window of this very sample
            newest = self.references.newest()
            if newest is None and not self.fault:
                # start-up, no reference yet: the safe command, not a fault
                self.pending_state = None
                self.counters['waiting_for_reference'] += 1
                self.last_answer = (stamp, self.safe_command(), self.controller.estimate)
                self._publish(*self.last_answer)
                return
            if newest is not None:
                # judged on the stamps too: a window older than the state by more than the
                # timeout is never used. The state waits for a fresh window (after a stall
                # of the whole machine it comes at once); if none comes, the wall-clock
                # watchdog latches the fault and the state gets the safe command.
                age = (stamp - newest[0]) * 1e-9
                if not self.lockstep and not self.fault and \
                        age > self.values['reference_timeout']:
                    self.counters['stale_reference_waits'] += 1
                    return
                window = _aligned(newest[1], stamp - newest[0], self.period_ns)
                self.counters['unpaired_references'] += 1
        started = self.monotonic()
        self.pending_state = None
        if self.fault:
            command = self.safe_command()
            estimate = self.controller.estimate
        else:
            command = self.controller.compute(x1, x2, window)
            estimate = self.controller.estimate
            if not finite(command, estimate):
                self.latch_fault('computed command is not finite')
                command = self.safe_command()
            else:
                self.last_valid_command = command
        self.last_answer = (stamp, command, estimate)
        self._publish(stamp, command, estimate)
        now = self.monotonic()
        latency = self.get_clock().now().nanoseconds - stamp
        self.loop.tick(now, duration=now - started,
                       latency=latency * 1e-9 if not self.lockstep else None)

    def _publish(self, stamp, command, estimate):
        self.command_pub.publish(self.pressure_codec.encode(stamp, command, 0.0))
        self.estimate_pub.publish(self.wrench_codec.encode(stamp, estimate, 0.0, 0.0, 0.0, 0.0,
                                                           0.0))

    # safety -----------------------------------------------------------------------------
    def safe_command(self):
        """
        Return the documented safe pressure: vent (0 Pa) or hold, within the limits.

        :returns: the command (Pa)
        """
        config = self.config
        value = 0.0 if self.values['safe_mode'] == 'vent' else self.last_valid_command
        return min(max(value, config.pressure_min), config.pressure_max)

    def latch_fault(self, reason):
        """
        Enter the fault state (idempotent) and command the safe pressure at once.

        :param reason: what happened, for /diagnostics and the log
        """
        if self.fault:
            return
        self.fault = reason
        self.counters['faults'] += 1
        self.get_logger().error(f'fault latched: {reason}; commanding '
                                f'{self.values["safe_mode"]} until ~/reset_fault')
        stamp = self.last_answer[0] if self.last_answer else 0
        self._publish(stamp, self.safe_command(), self.controller.estimate)

    def _stale(self):
        if self.last_state_time is None or self.last_reference_time is None:
            return ''  # start-up: nothing to go stale yet (states get the safe command)
        now = self.monotonic()
        state_timeout, reference_timeout = self.values['state_timeout'], \
            self.values['reference_timeout']
        if self.lockstep:
            state_timeout = reference_timeout = self.values['lockstep_timeout']
        if self.last_state_time is not None and now - self.last_state_time > state_timeout:
            return f'state stale for {now - self.last_state_time:.3f} s'
        if self.last_reference_time is not None and \
                now - self.last_reference_time > reference_timeout:
            return f'reference stale for {now - self.last_reference_time:.3f} s'
        return ''

    def on_watchdog(self):
        """
        Check input freshness; in a fault, keep the safe command flowing.

        Staleness must be seen on two checks in a row (one watchdog period apart): after a
        stall of this process the executor may run this timer before the inputs that queued
        up meanwhile, and a live input must not be taken for a dead one.
        """
        reason = self._stale()
        if reason and not self.fault and not self.stale_seen:
            self.stale_seen = True
            return
        self.stale_seen = bool(reason)
        if reason and not self.fault:
            self.counters['stale_events'] += 1
            self.latch_fault(reason)
            if self.pending_state is not None:
                self._try_compute()
            self._answer_waiting()
        elif self.fault and self.last_state_time is not None and \
                self.monotonic() - self.last_state_time > WATCHDOG_PERIOD:
            stamp = self.last_answer[0] if self.last_answer else 0
            self._publish(stamp, self.safe_command(), self.controller.estimate)

    def on_reset(self, request, response):
        """
        Clear a latched fault, if the inputs are fresh again.

        :param request: ``std_srvs/Trigger`` request
        :param response: ``std_srvs/Trigger`` response
        :returns: the response
        """
        if not self.fault:
            response.success, response.message = True, 'no fault'
            return response
        reason = self._stale()
        if reason or self.last_state_time is None or self.last_reference_time is None:
            response.success = False
            response.message = f'fault kept ({self.fault}): inputs not fresh: ' + \
                (reason or 'no input yet')
            return response
        self.get_logger().info(f'fault reset (was: {self.fault})')
        self.fault = ''
        self.controller.reset()
        response.success, response.message = True, 'fault cleared; estimator restarted'
        return response

    def on_shutdown(self):
        """Publish the safe command on the way out, and wait for it to be delivered."""
        stamp = self.last_answer[0] if self.last_answer else 0
        self._publish(stamp, self.safe_command(), self.controller.estimate)
        self.command_pub.wait_for_all_acked(timeout=_duration(0.2))

    # diagnostics ------------------------------------------------------------------------
    def diagnostic_values(self):
        """
        Return the controller's figures.

        :returns: counters, loop statistics, mode and fault
        """
        values = dict(self.counters)
        values.update(self.loop.summary())
        values.update(mode=self.config.mode, fault=self.fault or 'none',
                      d_hat=self.controller.d_hat)
        return values

    def diagnostic_level(self):
        """
        Return ERROR while a fault is latched.

        :returns: (level, message)
        """
        if self.fault:
            return DiagnosticStatus.ERROR, f'fault: {self.fault}'
        return DiagnosticStatus.OK, f'{self.config.mode} running'


def _duration(seconds):
    from rclpy.duration import Duration
    return Duration(seconds=seconds)


def _aligned(window, lag_ns, period_ns):
    """Drop the points of a window that lie before the state's time (real time only)."""
    shift = (lag_ns + period_ns // 2) // period_ns
    if shift <= 0:
        return window
    shift = min(shift, len(window[0]) - 1)
    return tuple(column[shift:] for column in window)


def _parse_state(message):
    """Return (x1, x2) from a well-formed, finite JointState, else None."""
    try:
        index = list(message.name).index(JOINT) if message.name else 0
        x1, x2 = message.position[index], message.velocity[index]
    except (ValueError, IndexError):
        return None
    if not finite(x1, x2):
        return None
    return x1, x2


def main(args=None):
    """Run the controller node (``ros2 run pneu_teleop controller``)."""
    return run_nodes([ControllerNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
