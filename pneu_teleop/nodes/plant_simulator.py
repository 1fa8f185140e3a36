"""
The ``plant_simulator`` node: the delayed-pressure actuator (Eq. 1) and its force sensor.

Sample 0 starts once ``wait_for_subscribers`` subscriptions to the state topic and a
publisher on the command topic exist (see below for the settling time). For each sample k
the node publishes x(t_k) (``/slave/joint_states``, effort = A u_applied) and the
interaction force d
(``/slave/force``), then integrates [t_k, t_{k+1}] under u_{k - D_k}, looked up by stamp in
its delay line.

- **Real time** (default): a 1 kHz timer on the steady clock. Stamps are the wall-clock
  sample times ``t0 + k T``. If the timer falls behind, the missed samples are integrated
  (not published) so simulated time keeps up with the wall clock, and counted as
  ``ticks_skipped``. A command that has not arrived when it is due is replaced by the last
  applied one (the pressure regulator holds its set-point) and counted as
  ``missing_commands``.
- **Lockstep** (``lockstep: true``): stamps are sim time k T. The node advances one sample
  only when the command stamped t_k has arrived, and publishes ``/clock`` every
  ``clock_every`` samples. A command awaited longer than a quarter of ``lockstep_timeout``
  is reported (``lockstep_timeouts``) and the state is sent again (the controller answers a
  repeated state with the same command, and calls its inputs stale only after the whole
  ``lockstep_timeout``).

Sample 0 waits until the peers have been visible for 0.5 s: discovery shows an endpoint
before the reliable data path to it is matched.

Commands that are malformed, non-finite or beyond ``MAX_MAGNITUDE`` are dropped and counted
(``rejected_inputs``); so is a second command for a sample that has one
(``duplicate_commands``: a re-sent or forged duplicate never replaces it). None reaches the
plant.

The true delay may change during a run: ``delay_schedule`` (steps or a linear drift, by sample
time), or ``ros2 param set /plant_simulator delay_steps D``, which applies from the first
sample not yet integrated (a sample boundary) and replaces the schedule; the current delay is
``delay`` on ``/diagnostics``. The random delay of Figure 9 is unchanged.

The actuator protects itself (real time): with no fresh command for ``command_timeout``
(50 ms, wall clock) its command watchdog (:mod:`pneu_teleop.core.command_watchdog`)
commands ``safe_pressure`` (0 Pa gauge = vent) for every sample without a command, which
reaches the cylinder one line delay later; WARN on ``/diagnostics``, counted as
``watchdog_trips`` and ``vented_samples``. It follows commands again when fresh ones arrive
(a late command for a sample it already vented is dropped, ``overridden_commands``).
"""

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from pneu_teleop.core import parameters as param_table
from pneu_teleop.core.command_watchdog import CommandWatchdog
from pneu_teleop.core.loop_stats import LoopStats
from pneu_teleop.core.node_configs import plant_config
from pneu_teleop.core.plant import DelayLine, Plant
from pneu_teleop.core.sample_grid import due_sample, physical, sample_index
from pneu_teleop.interface.qos import MATCH_SETTLE_S
from pneu_teleop.interface.stamps import NS_PER_S
from pneu_teleop.interface.topics import TOPICS
from pneu_teleop.interface.wire import PressureCodec, StateCodec, WrenchCodec
from pneu_teleop.nodes.lifecycle import run_nodes
from pneu_teleop.nodes.qos import input_qos, publish_qos
from pneu_teleop.nodes.teleop_node import TeleopNode
from rosgraph_msgs.msg import Clock as ClockMessage
from sensor_msgs.msg import FluidPressure, JointState

MAX_CATCH_UP = 100
# commands kept beyond the delay, so a late or re-sent sample still finds its own
LINE_SLACK = 64
# lockstep: a state whose command is overdue by this part of lockstep_timeout is re-sent
RESEND_FRACTION = 0.25

# logged once, when the run begins (tests and users wait for it)
SAMPLE_ZERO = 'sample 0 published'


class PlantSimulatorNode(TeleopNode):
    """
    The simulated slave actuator.

    :param kwargs: passed to :class:`rclpy.node.Node`
    """

    NODE = param_table.PLANT
    BUILDER = staticmethod(plant_config)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.lockstep = self.run.lockstep
        self.plant = Plant(self.config)
        # room for any delay: delay_steps is settable while running
        self.line = DelayLine(param_table.MAX_DELAY_STEPS + LINE_SLACK)
        self.loop = LoopStats(self.period, self.run.stats_window)
        self.counters.update(missing_commands=0, unmatched_commands=0, lockstep_timeouts=0,
                             watchdog_trips=0, vented_samples=0, overridden_commands=0,
                             duplicate_commands=0)
        # real time only: in lockstep the plant waits for every command by design
        self.watchdog = CommandWatchdog(self.config.command_timeout,
                                        self.config.safe_pressure, self.monotonic)
        self.vented_through = -1  # the last sample the watchdog commanded itself
        self.k = 0
        self.started = False
        self.epoch_ns = 0
        self.last_applied = 0.0
        self.waiting_since = None
        self.peers_since = None
        self.state_codec = StateCodec()
        self.wrench_codec = WrenchCodec()
        self.pressure_codec = PressureCodec()
        writers = publish_qos(self.lockstep)
        self.state_pub = self.create_publisher(JointState, TOPICS['state'], writers)
        self.force_pub = self.create_publisher(WrenchStamped, TOPICS['force'], writers)
        self.clock_pub = self.create_publisher(ClockMessage, '/clock', 10) \
            if self.lockstep else None
        # raw: messages are packed and unpacked by pneu_teleop.interface.wire, much faster than
        # rclpy's Python message objects; the bytes on the wire are the standard CDR
        self.command_sub = self.create_subscription(
            FluidPressure, TOPICS['command'], self.on_command_bytes, input_qos(self.lockstep),
            raw=True)
        if self.lockstep:
            self.create_timer(0.01, self.on_lockstep_watchdog, clock=self.steady)
        else:
            self.create_timer(self.period, self.on_tick, clock=self.steady)

    def apply(self, config):
        """
        Take new physical parameters; the state, tissue and delay sequence carry over.

        :param config: the new :class:`~pneu_teleop.core.node_configs.PlantConfig`
        """
        plant = Plant(config)
        plant.x1, plant.x2 = self.plant.x1, self.plant.x2
        plant.disturbance.punctured = self.plant.disturbance.punctured
        plant.disturbance.deepest = self.plant.disturbance.deepest
        plant.delays = self.plant.delays
        if config.delay_steps != self.plant.config.delay_steps and config.delay_mode == 'fixed':
            # from the first sample not integrated yet: a sample boundary
            plant.delays.set_delay(self.k, config.delay_steps)
            self.get_logger().info(f'true delay set to {config.delay_steps} samples from '
                                   f'sample {self.k}')
        self.plant = plant

    def _peers_ready(self):
        """
        Tell whether the peers have been there for MATCH_SETTLE_S seconds.

        Even matched, a reliable path may need a moment before the first sample is safe.
        """
        # matched endpoints, not merely discovered ones (nor ghosts of killed processes)
        present = (self.state_pub.get_subscription_count() >= self.config.wait_for_subscribers
                   and self.command_sub.get_publisher_count() >= 1)
        now = self.monotonic()
        if not present:
            self.peers_since = None
            return False
        if self.peers_since is None:
            self.peers_since = now
        return now - self.peers_since >= MATCH_SETTLE_S

    def _stamp(self, k):
        return self.epoch_ns + k * self.period_ns

    def _publish_sample(self, applied):
        k = self.k
        stamp = self._stamp(k)
        self.state_pub.publish(self.state_codec.encode(
            stamp, self.plant.x1, self.plant.x2, self.config.piston_area * applied))
        self.force_pub.publish(self.wrench_codec.encode(stamp, self.plant.force(k), 0.0, 0.0,
                                                        0.0, 0.0, 0.0))

    def _applied(self, k):
        command = self.line.get(k - self.plant.delays.delay(k))
        if command is None:
            self.counters['missing_commands'] += 1
            return self.last_applied
        self.last_applied = command
        return command

    # real time --------------------------------------------------------------------------
    def on_tick(self):
        """Integrate the elapsed samples and publish the current one (real time)."""
        now_ns = self.steady.now().nanoseconds
        if not self.started:
            if not self._peers_ready():
                return
            self.started = True
            self.start_steady_ns = now_ns
            self.epoch_ns = self.get_clock().now().nanoseconds
            self.k = 0
            self._publish_sample(0.0)
            self.loop.tick(now_ns * 1e-9)
            self.get_logger().info(f'{SAMPLE_ZERO}: every peer is matched, running')
            return
        due = due_sample(now_ns - self.start_steady_ns, self.period_ns)
        if self.watchdog.check():
            self._vent(due)
        previous = self.k
        skipped = 0
        while self.k < due:
            applied = self._applied(self.k)
            self.plant.integrate(self.k, applied)
            self.k += 1
            if self.k < due:
                skipped += 1
            if due - self.k > MAX_CATCH_UP:
                skipped += due - self.k
                self.k = due
        if self.k == previous:
            return  # woke early: the sample is already published
        self._publish_sample(self.last_applied)
        self.loop.tick(now_ns * 1e-9, skipped=skipped)

    def _vent(self, through):
        """Command the safe pressure for every sample through `through` without a command."""
        if self.watchdog.trips != self.counters['watchdog_trips']:
            self.counters['watchdog_trips'] = self.watchdog.trips
            self.get_logger().error(
                f'command watchdog: no command for {self.watchdog.silence():.3f} s; '
                f'commanding safe_pressure {self.watchdog.safe_pressure:g} Pa until commands '
                f'come back', throttle_duration_sec=1.0)
        safe = self.watchdog.safe_pressure
        for j in range(max(self.vented_through + 1, self.k), through + 1):
            if self.line.get(j) is None:
                self.line.put(j, safe)
                self.counters['vented_samples'] += 1
        self.vented_through = max(self.vented_through, through)

    # lockstep ---------------------------------------------------------------------------
    def _lockstep_start(self):
        self.started = True
        self.k = 0
        self._publish_clock()
        self._publish_sample(0.0)
        self.get_logger().info(f'{SAMPLE_ZERO}: every peer is matched, running (lockstep)')
        self.waiting_since = self.monotonic()

    def _publish_clock(self):
        message = ClockMessage()
        message.clock.sec, message.clock.nanosec = divmod(self._stamp(self.k), NS_PER_S)
        self.clock_pub.publish(message)

    def on_lockstep_watchdog(self):
        """Start when the peers are there; re-send a state whose command is overdue."""
        if not self.started:
            if self._peers_ready():
                self._lockstep_start()
            return
        resend_after = self.run.lockstep_timeout * RESEND_FRACTION
        if self.monotonic() - self.waiting_since > resend_after:
            self.counters['lockstep_timeouts'] += 1
            self.get_logger().warning(
                f'lockstep: no command for sample {self.k} after {resend_after:g} s; '
                f're-sending the state', throttle_duration_sec=5.0)
            self.waiting_since = self.monotonic()
            self._publish_sample(self.last_applied)

    # commands ---------------------------------------------------------------------------
    def on_command_bytes(self, data):
        """
        Take a serialized command.

        :param data: CDR bytes of a ``sensor_msgs/FluidPressure``
        """
        decoded = self.decode(self.pressure_codec, data)
        if decoded is not None:
            self.take_command(decoded[0], decoded[1])

    def take_command(self, stamp, command):
        """
        Store u_k by its stamp; in lockstep, advance when it is the awaited one.

        :param stamp: the command's stamp (ns): the state it answers
        :param command: u_k (Pa)
        """
        if not physical(command):
            self.counters['rejected_inputs'] += 1
            return
        offset = stamp - self.epoch_ns
        k = sample_index(offset, self.period_ns)
        if not self.started or k < 0 or k > self.k or \
                abs(offset - k * self.period_ns) > self.period_ns // 4:
            self.counters['unmatched_commands'] += 1
            return
        if k > self.vented_through and self.line.get(k) is not None:
            # the first command of a sample stays; a duplicate proves nothing about the sender
            self.counters['duplicate_commands'] += 1
            return
        if not self.lockstep:
            self.watchdog.command_arrived()
        if k <= self.vented_through:
            # the actuator already commanded the safe pressure for this sample itself
            self.counters['overridden_commands'] += 1
            return
        self.line.put(k, command)
        if self.lockstep and k == self.k:
            started = self.monotonic()
            applied = self._applied(k)
            self.plant.integrate(k, applied)
            self.k += 1
            if self.k % self.config.clock_every == 0:
                self._publish_clock()
            self._publish_sample(applied)
            self.waiting_since = self.monotonic()
            self.loop.tick(self.waiting_since, duration=self.waiting_since - started)

    def diagnostic_values(self):
        """
        Return the plant's figures.

        :returns: counters, loop statistics and the sample index
        """
        values = dict(self.counters)
        values.update(self.loop.summary())
        values.update(sample=self.k, started=self.started, lockstep=self.lockstep,
                      delay=self.plant.delays.delay(self.k),
                      command_watchdog='tripped' if self.watchdog.tripped else 'ok')
        return values

    def diagnostic_level(self):
        """
        Return WARN while the actuator commands the safe pressure itself.

        :returns: (level, message)
        """
        if self.watchdog.tripped:
            return DiagnosticStatus.WARN, (f'command watchdog: no command for '
                                           f'{self.watchdog.silence():.3f} s, commanding '
                                           f'{self.watchdog.safe_pressure:g} Pa')
        return DiagnosticStatus.OK, 'running'


def main(args=None):
    """Run the plant simulator node (``ros2 run pneu_teleop plant_simulator``)."""
    return run_nodes([PlantSimulatorNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
