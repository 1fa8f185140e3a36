"""
The one table of parameters.

Every parameter of every node is declared here once: name, type, default, unit, range,
whether it is read-only, and what it means. The same table drives

- the scenario-file loader and its validation (:mod:`pneu_teleop.core.config`),
- the ROS parameter declarations (descriptors with ranges) of the nodes,
- the parameter reference in the README (``pneu-teleop params --markdown``).

Ranges are inclusive unless ``low_open`` / ``high_open`` say otherwise; ROS descriptors
can only express closed ranges, so open bounds are enforced by the validator and stated in
the description.
"""

from dataclasses import dataclass
import math

from pneu_teleop.core.errors import ConfigError

DOUBLE = 'double'
INTEGER = 'integer'
BOOL = 'bool'
STRING = 'string'
DOUBLE_ARRAY = 'double[]'
STRING_ARRAY = 'string[]'

INF = math.inf

# Node names (also the sections of a scenario file).
SHARED = '/**'
CONTROLLER = 'controller'
PLANT = 'plant_simulator'
MASTER = 'master_reference'
REFLECTOR = 'force_reflector'
NODES = (MASTER, PLANT, CONTROLLER, REFLECTOR)
RECORDER = 'recorder'
REPLAY = 'replay'
LIVE_VIEW = 'live_view'
# nodes around the loop: they may have sections in a scenario file, but are no part of
# the scenario's numerics
TOOL_NODES = (RECORDER, REPLAY, LIVE_VIEW)

CONTROLLER_MODES = ('baseline', 'adaptive', 'predictive', 'adaptive_predictive')
PREDICTOR_INPUTS = ('control_law', 'issued')
TRAJECTORIES = ('step', 'ramp', 'sine', 'hold', 'waypoints', 'device')
DELAY_MODES = ('fixed', 'random')
REFLECTOR_SOURCES = ('sensor', 'estimate')
SAFE_MODES = ('vent', 'hold')
DELAY_ADAPTATIONS = ('off', 'monitor', 'follow')
DELAY_SOURCES = ('force', 'position')
EXECUTORS = ('events', 'single_threaded', 'multi_threaded')
COMPRESSIONS = ('none', 'zstd', 'lz4')
# DESIGN section 3 without /clock, plus /parameter_events (the run's parameter changes)
RECORDED_TOPICS = ['/master/reference', '/slave/joint_states', '/slave/pressure_command',
                   '/slave/force', '/controller/disturbance_estimate',
                   '/master/force_feedback', '/diagnostics', '/parameter_events',
                   '/controller/delay_estimate']

MAX_DELAY_STEPS = 1000
DELAY_STEPS = 20  # the paper's N


@dataclass(frozen=True)
class ParamSpec:
    """
    One parameter: its contract and its rules.

    :param name: dotted ROS parameter name (``disturbance.offset``)
    :param kind: one of ``double``, ``integer``, ``bool``, ``string``, ``double[]``
    :param default: the default value; ``None`` with ``default_from`` set means
        "the value of that other parameter of the same node"
    :param unit: SI unit, or ``''`` for dimensionless values
    :param description: what the value means, for descriptors and the README
    :param low: lower bound (inclusive unless ``low_open``)
    :param high: upper bound (inclusive unless ``high_open``)
    :param choices: the allowed strings, for ``string`` parameters
    :param read_only: cannot be changed once the node runs
    :param default_from: name of the parameter whose value is the default
    :param allow_infinite: +-inf is a valid value (an unbounded limit); nan never is
    """

    name: str
    kind: str
    default: object
    unit: str
    description: str
    low: float = -INF
    high: float = INF
    low_open: bool = False
    high_open: bool = False
    choices: tuple = ()
    read_only: bool = False
    default_from: str = ''
    allow_infinite: bool = False

    def range_text(self) -> str:
        """
        Describe the allowed values in words, as the README and error messages show them.

        :returns: e.g. ``'> 0'``, ``'[1, 1000]'``, ``'one of: step, ramp'`` or ``''``
        """
        if self.choices:
            return 'one of: ' + ', '.join(self.choices)
        lo_finite = math.isfinite(self.low)
        hi_finite = math.isfinite(self.high)
        if lo_finite and hi_finite:
            left = '(' if self.low_open else '['
            right = ')' if self.high_open else ']'
            return f'{left}{_fmt(self.low)}, {_fmt(self.high)}{right}'
        if lo_finite:
            return ('> ' if self.low_open else '>= ') + _fmt(self.low)
        if hi_finite:
            return ('< ' if self.high_open else '<= ') + _fmt(self.high)
        return ''

    def check(self, value: object) -> object:
        """
        Check a value against this parameter's type and range.

        Integers are not accepted for doubles (ROS 2 parameters are strictly typed, so
        ``c1: 25`` fails under ``ros2 run`` as well); write ``25.0``.

        :param value: the value as parsed from YAML or given at run time
        :returns: the value, normalised (tuples become lists of floats)
        :raises ConfigError: with the rule the value breaks (no parameter name)
        """
        checked = _check_type(self, value)
        if self.kind in (DOUBLE, INTEGER):
            _check_range(self, checked)
        elif self.kind == DOUBLE_ARRAY:
            for item in checked:
                _check_range(self, item)
        elif self.kind == STRING and self.choices and checked not in self.choices:
            raise ConfigError(f'{checked!r} is not {self.range_text()}')
        return checked


def _fmt(number):
    return f'{number:g}'


def _check_type(spec, value):
    if spec.kind == DOUBLE:
        if isinstance(value, bool) or not isinstance(value, float):
            raise ConfigError(f'expects a double (a number with a decimal point), got {value!r}')
        return value
    if spec.kind == INTEGER:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f'expects an integer, got {value!r}')
        return value
    if spec.kind == BOOL:
        if not isinstance(value, bool):
            raise ConfigError(f'expects true or false, got {value!r}')
        return value
    if spec.kind == STRING:
        if isinstance(value, bool):
            raise ConfigError(f'expects a string, got {value!r} (YAML reads on, off, yes, no '
                              f"unquoted as booleans: quote it, e.g. 'off')")
        if not isinstance(value, str):
            raise ConfigError(f'expects a string, got {value!r}')
        return value
    if spec.kind == STRING_ARRAY:
        if not isinstance(value, (list, tuple)) or any(not isinstance(item, str)
                                                       for item in value):
            raise ConfigError(f'expects a list of strings, got {value!r}')
        return list(value)
    if not isinstance(value, (list, tuple)) or any(
            isinstance(item, bool) or not isinstance(item, float) for item in value):
        raise ConfigError(f'expects a list of doubles (e.g. [0.01, 0.02]), got {value!r}')
    return [float(item) for item in value]


def _check_range(spec, number):
    if math.isnan(number) or (math.isinf(number) and not spec.allow_infinite):
        raise ConfigError(f'must be finite, got {number!r}')
    too_low = number <= spec.low if spec.low_open else number < spec.low
    too_high = number >= spec.high if spec.high_open else number > spec.high
    if too_low or too_high:
        raise ConfigError(f'{number!r} is outside {spec.range_text()}')


def _p(name, kind, default, unit, description, **rules):
    return ParamSpec(name, kind, default, unit, description, **rules)


_POSITIVE = {'low': 0.0, 'low_open': True}
_NON_NEGATIVE = {'low': 0.0}

SHARED_PARAMS = (
    _p('sample_period', DOUBLE, 0.001, 's',
       'Control sample period T of every loop', low=1e-5, high=0.1, read_only=True),
    _p('delay_steps', INTEGER, DELAY_STEPS, 'samples',
       "Input delay N in samples (shared nominal value; the plant's is the true delay)",
       low=0, high=MAX_DELAY_STEPS),
    _p('lockstep', BOOL, False, '',
       'Deterministic sim-time run: the plant advances one sample only when the command for '
       'it has arrived, and owns /clock', read_only=True),
    _p('lockstep_timeout', DOUBLE, 1.0, 's',
       'Lockstep: wall-clock wait after which the plant re-sends a state whose command is '
       'overdue, and the controller calls its inputs stale (sim time may pause on a loaded '
       'machine, so the real-time timeouts do not apply)', **_POSITIVE),
    _p('stats_window', INTEGER, 2000, 'samples',
       'Samples the loop-timing percentiles on /diagnostics cover', low=100, high=1_000_000,
       read_only=True),
    _p('executor', STRING, 'events', '',
       'rclpy executor of the process (events = rclpy.experimental.EventsExecutor)',
       choices=EXECUTORS, read_only=True),
    _p('intra_process', BOOL, True, '',
       'Composed graph: the control topics go directly between the nodes of the process '
       '(the same bytes; to the middleware only for subscribers outside it); no effect with '
       'one node per process or the multi_threaded executor', read_only=True),
    _p('realtime_priority', INTEGER, 0, '',
       'SCHED_FIFO priority of the process, 1-99 (0: normal scheduling); warned about and '
       'ignored when not permitted', low=0, high=99, read_only=True),
)

CONTROLLER_PARAMS = (
    _p('mode', STRING, 'adaptive_predictive', '',
       'Control law: baseline (Eq. 9), adaptive (Eq. 16), predictive (Eq. 25) or '
       'adaptive_predictive (Eq. 36)', choices=CONTROLLER_MODES),
    _p('delay_steps', INTEGER, DELAY_STEPS, 'samples',
       'Nominal input delay N used by the predictor (the shared delay_steps, unless set here)',
       low=0, high=MAX_DELAY_STEPS),
    _p('c1', DOUBLE, 25.0, '1/s', 'Sliding-variable bandwidth c1 (Eq. 5)', **_POSITIVE),
    _p('c2', DOUBLE, 40.0, '1/s', 'Sliding-variable convergence gain c2 (Eq. 9); c2 T < 1',
       **_POSITIVE),
    _p('c3', DOUBLE, 30.0, '1/s', 'I&I adaptation gain c3 (Eq. 16); c3 T < 1, (c2 + c3) T < 1',
       **_POSITIVE),
    _p('damping', DOUBLE, 10.0, 'N s/m', 'Model viscous damping b', **_NON_NEGATIVE),
    _p('mass', DOUBLE, 1.0, 'kg', 'Model moving mass m', **_POSITIVE),
    _p('piston_area', DOUBLE, 1.0, 'm^2', 'Model piston area A', **_POSITIVE),
    _p('known_disturbance', DOUBLE, 0.0, 'N',
       'Known disturbance d* used by baseline and predictive'),
    _p('predictor_inputs', STRING, 'control_law', '',
       'Inputs y_1..y_N of the predictor: re-evaluated control law (as printed in Eqs. 25, '
       '36) or the issued commands still in flight', choices=PREDICTOR_INPUTS),
    _p('pressure_min', DOUBLE, -INF, 'Pa', 'Lower saturation of the pressure command',
       allow_infinite=True),
    _p('pressure_max', DOUBLE, INF, 'Pa', 'Upper saturation of the pressure command',
       allow_infinite=True),
    _p('mode_switch_blend', DOUBLE, 0.05, 's',
       'Time constant over which the command difference at a mode or gain change decays '
       '(bumpless transfer); 0 switches hard', low=0.0, high=10.0),
    _p('start_enabled', BOOL, True, '',
       'Command motion from start-up; false: the safe pressure until ~/enable (true) is '
       'called. Use false on hardware, so a controller that (re)starts beside a running '
       'actuator never resumes motion by itself', read_only=True),
    _p('safe_mode', STRING, 'vent', '',
       'Command on a fault: vent (0 Pa gauge, clipped to the limits) or hold (the last '
       'valid command)', choices=SAFE_MODES),
    _p('state_timeout', DOUBLE, 0.05, 's',
       'A state older than this (wall clock) is stale: fault and safe command', **_POSITIVE),
    _p('reference_timeout', DOUBLE, 0.1, 's',
       'A reference older than this (wall clock) is stale: fault and safe command',
       **_POSITIVE),
    _p('delay_adaptation', STRING, 'off', '',
       'Online delay estimation: off; monitor (estimate, publish, warn when it differs from '
       'N for longer than delay_mismatch_time); follow (N follows the estimate, with '
       'hysteresis, within [delay_min, delay_max]; needs preview_steps >= delay_max)',
       choices=DELAY_ADAPTATIONS),
    _p('delay_source', STRING, 'force', '',
       'What the delay is estimated from: force (effort of the state = A u_applied) or '
       'position (the Euler model and the disturbance estimate)', choices=DELAY_SOURCES,
       read_only=True),
    _p('delay_min', INTEGER, 1, 'samples', 'Smallest candidate delay of the estimator',
       low=0, high=MAX_DELAY_STEPS, read_only=True),
    _p('delay_max', INTEGER, 50, 'samples', 'Largest candidate delay of the estimator',
       low=0, high=MAX_DELAY_STEPS, read_only=True),
    _p('delay_window', DOUBLE, 0.1, 's', 'Sliding window of the delay estimator',
       low=0.003, high=10.0, read_only=True),
    _p('delay_excitation', DOUBLE, 1e-4, 'Pa',
       'Least rms change of the command per sample (about its mean, over the window) for '
       'the estimate to move; below it the estimate holds', **_POSITIVE),
    _p('delay_min_confidence', DOUBLE, 0.5, '',
       'Least confidence (best against second-best lag, normalised) for the estimate to '
       'move', low=0.0, high=1.0),
    _p('delay_hysteresis', DOUBLE, 0.3, 'samples',
       'follow: N changes when the estimate is more than 0.5 + this from it', low=0.0,
       high=10.0),
    _p('delay_confirm_time', DOUBLE, 0.02, 's',
       'follow: the rounded estimate must hold one value, off N, this long before N moves',
       low=0.0, high=10.0),
    _p('delay_mismatch_time', DOUBLE, 0.5, 's',
       'Warn when the estimate differs from N (beyond the hysteresis) for longer than this',
       **_POSITIVE),
)

PLANT_PARAMS = (
    _p('mass', DOUBLE, 1.0, 'kg', 'Moving mass m (Eq. 1)', **_POSITIVE),
    _p('damping', DOUBLE, 10.0, 'N s/m', 'Viscous damping b (Eq. 1)', **_NON_NEGATIVE),
    _p('piston_area', DOUBLE, 1.0, 'm^2', 'Piston area A (Eq. 1)', **_POSITIVE),
    _p('delay_steps', INTEGER, DELAY_STEPS, 'samples',
       'True input delay (the maximum when random; the shared delay_steps, unless set here). '
       'Settable while running (fixed mode): the new delay applies from the next sample on, '
       'and replaces the schedule',
       low=0, high=MAX_DELAY_STEPS),
    _p('delay_schedule', DOUBLE_ARRAY, [], 's, samples',
       'Fixed mode: the true delay over time as flat pairs t1, D1, t2, D2, ... (ROS 2 '
       'parameters have no nested lists: [[t, D], ...] is written flat); delay_steps before '
       't1, D_i from the first sample with k T >= t_i; times strictly increasing, D whole '
       'numbers',
       low=0.0, high=1e9, read_only=True),
    _p('delay_schedule_interpolation', STRING, 'step', '',
       'step: the delay jumps at each schedule time; linear: it drifts linearly from one '
       'point to the next (rounded to whole samples), delay_steps to D1 from t = 0',
       choices=('step', 'linear'), read_only=True),
    _p('delay_mode', STRING, 'fixed', '',
       'fixed: always delay_steps; random: a fresh uniform integer in '
       '[delay_min_steps, delay_steps] every sample', choices=DELAY_MODES, read_only=True),
    _p('delay_min_steps', INTEGER, 1, 'samples', 'Smallest random delay',
       low=0, high=MAX_DELAY_STEPS, read_only=True),
    _p('seed', INTEGER, 0, '', 'Seed of the random delay sequence', low=0, high=2**63 - 1,
       read_only=True),
    _p('integration_step', DOUBLE, 1e-5, 's',
       'Explicit Euler substep; sample_period must be a whole multiple of it',
       low=1e-7, high=0.1, read_only=True),
    _p('disturbance.offset', DOUBLE, 0.0, 'N', 'Constant disturbance force (includes p0 a)'),
    _p('disturbance.stiffness', DOUBLE, 0.0, 'N/m', 'Disturbance force per metre of depth'),
    _p('disturbance.damping', DOUBLE, 0.0, 'N s/m', 'Disturbance force per m/s of rate'),
    _p('disturbance.square_amplitude', DOUBLE, 0.0, 'N',
       'Amplitude of the square-wave term a sign(sin(2 pi f t))'),
    _p('disturbance.square_frequency', DOUBLE, 0.5, 'Hz', 'Frequency f of the square wave',
       **_NON_NEGATIVE),
    _p('disturbance.layer_depths', DOUBLE_ARRAY, [], 'm',
       "Needle model: depth of each tissue layer's surface, strictly increasing; "
       'empty = no tissue layers'),
    _p('disturbance.layer_stiffness', DOUBLE_ARRAY, [], 'N/m',
       'Needle model: elastic stiffness of each layer before puncture', **_POSITIVE),
    _p('disturbance.layer_puncture_force', DOUBLE_ARRAY, [], 'N',
       "Needle model: force at which each layer's surface ruptures", **_POSITIVE),
    _p('disturbance.layer_cutting_force', DOUBLE_ARRAY, [], 'N',
       'Needle model: cutting force at the tip while advancing into fresh tissue',
       **_NON_NEGATIVE),
    _p('disturbance.layer_friction', DOUBLE_ARRAY, [], 'N/m',
       'Needle model: Coulomb shaft friction per metre of needle inside each layer',
       **_NON_NEGATIVE),
    _p('disturbance.layer_viscous_friction', DOUBLE_ARRAY, [], 'N s/m^2',
       'Needle model: viscous shaft friction per metre inside each layer, per m/s',
       **_NON_NEGATIVE),
    _p('disturbance.friction_velocity', DOUBLE, 1e-3, 'm/s',
       'Needle model: rate below which Coulomb friction scales linearly (stiction band)',
       **_POSITIVE),
    _p('wait_for_subscribers', INTEGER, 1, '',
       'Subscriptions to the state topic required before sample 0 (the controller, the '
       'master unless a device drives it, run observers, recorders, live views)', low=0,
       high=100, read_only=True),
    _p('clock_every', INTEGER, 10, 'samples',
       'Lockstep: publish /clock every this many samples (a 1 kHz /clock costs every '
       'sim-time node CPU)', low=1, high=1000, read_only=True),
    _p('command_timeout', DOUBLE, 0.05, 's',
       "The actuator's own watchdog (real time): with no fresh command for this long it "
       'commands safe_pressure itself until commands come back', **_POSITIVE),
    _p('safe_pressure', DOUBLE, 0.0, 'Pa',
       'What the actuator commands itself when its command watchdog trips (0 = vent)'),
)

MASTER_PARAMS = (
    _p('trajectory', STRING, 'ramp', '', 'Scripted reference', choices=TRAJECTORIES),
    _p('start_time', DOUBLE, 0.5, 's', 'Time t0 at which the reference starts',
       **_NON_NEGATIVE),
    _p('amplitude', DOUBLE, 0.01, 'm', 'Step height, sine amplitude, hold position'),
    _p('velocity', DOUBLE, 0.01, 'm/s', 'Ramp rate'),
    _p('frequency', DOUBLE, 0.5, 'Hz', 'Sine frequency', **_POSITIVE),
    _p('waypoint_times', DOUBLE_ARRAY, [], 's',
       'Waypoints: times after start_time, strictly increasing (the path starts at 0 m '
       'at start_time)', **_POSITIVE),
    _p('waypoint_positions', DOUBLE_ARRAY, [], 'm', 'Waypoints: positions'),
    _p('duration', DOUBLE, 3.0, 's', 'Length of the run', **_POSITIVE),
    _p('preview_steps', INTEGER, None, 'samples',
       'Reference points published ahead (defaults to delay_steps)',
       low=0, high=MAX_DELAY_STEPS, default_from='delay_steps'),
    _p('feedforward', BOOL, True, '', 'Publish x2D and x3D (false: zeros)'),
    _p('device_topic', STRING, '/master/device/joint_states', '',
       'Device mode: sensor_msgs/JointState of the master device', read_only=True),
    _p('device_force_topic', STRING, '/master/device/force', '',
       'Device mode: where the reflected force is forwarded (geometry_msgs/WrenchStamped)',
       read_only=True),
    _p('device_joint', STRING, '', '',
       'Device mode: joint name to follow (empty: the first joint)', read_only=True),
    _p('motion_scale', DOUBLE, 1.0, '', 'Device mode: slave motion per unit of master motion'),
    _p('device_offset', DOUBLE, 0.0, 'm', 'Device mode: master position mapped to x1D = 0'),
    _p('workspace_min', DOUBLE, 0.0, 'm', 'Device mode: smallest commanded depth'),
    _p('workspace_max', DOUBLE, 0.05, 'm', 'Device mode: largest commanded depth'),
    _p('velocity_limit', DOUBLE, 0.02, 'm/s', 'Device mode: largest commanded rate',
       **_POSITIVE),
    _p('device_timeout', DOUBLE, 0.1, 's',
       'Device mode: a device sample older than this is stale (the reference holds)',
       **_POSITIVE),
)

REFLECTOR_PARAMS = (
    _p('source', STRING, 'sensor', '',
       "Force to reflect: the force sensor, or the controller's disturbance estimate "
       '(sensorless)', choices=REFLECTOR_SOURCES),
    _p('force_scale', DOUBLE, 1.0, '', 'Force scaling from slave to master'),
    _p('cutoff_frequency', DOUBLE, 20.0, 'Hz', 'First-order low-pass cut-off', **_POSITIVE),
    _p('force_limit', DOUBLE, 5.0, 'N', 'Saturation of the reflected force', **_POSITIVE),
    _p('rate_limit', DOUBLE, 500.0, 'N/s', 'Slew-rate limit of the reflected force',
       **_POSITIVE),
    _p('timeout', DOUBLE, 0.05, 's', 'Input age after which the feedback fades to zero',
       **_POSITIVE),
)

RECORDER_PARAMS = (
    _p('output', STRING, '', '',
       'Bag directory to create (never overwritten); empty: '
       'pneu_teleop_YYYY_MM_DD-HH_MM_SS in the working directory', read_only=True),
    _p('topics', STRING_ARRAY, list(RECORDED_TOPICS), '',
       'Topics to record (the types of DESIGN 3 are known; others are discovered from their '
       'publishers)',
       read_only=True),
    _p('start_topic', STRING, '/slave/joint_states', '',
       'Subscribed last, once every other topic has a publisher (or after start_timeout): '
       'the plant starts on its subscribers, so nothing is missed; empty: all at once',
       read_only=True),
    _p('start_timeout', DOUBLE, 10.0, 's',
       'Longest wait for the other topics before subscribing to start_topic anyway',
       read_only=True, **_NON_NEGATIVE),
    _p('flush_period', DOUBLE, 0.05, 's',
       'Chunk close and flush period: a killed recorder loses at most this much data',
       low=0.005, high=1.0, read_only=True),
    _p('chunk_size', INTEGER, 1048576, 'bytes',
       'A chunk is closed at this size even between flushes', low=1024, high=1 << 30,
       read_only=True),
    _p('compression', STRING, 'none', '', 'Chunk compression', choices=COMPRESSIONS,
       read_only=True),
    _p('drain_period', DOUBLE, 0.005, 's',
       'How often received messages are taken from the middleware and written',
       low=0.001, high=0.1, read_only=True),
    _p('scenario_file', STRING, '', '',
       'Parameter file stored in the bag (empty: the --params-file of this process)',
       read_only=True),
)

REPLAY_PARAMS = (
    _p('bag', STRING, '', '', 'Bag directory to replay', read_only=True),
    _p('rate', DOUBLE, 1.0, '', 'Replay speed (2.0: twice as fast)', **_POSITIVE),
    _p('topics', STRING_ARRAY, [], '',
       'Topics to replay (empty: every topic but /parameter_events and /clock)',
       read_only=True),
    _p('loop', BOOL, False, '', 'Start again at the end', read_only=True),
    _p('clock', BOOL, True, '', 'Publish /clock (bag time) for use_sim_time nodes',
       read_only=True),
    _p('clock_period', DOUBLE, 0.01, 's', 'Period of /clock', low=0.001, high=1.0,
       read_only=True),
    _p('wait_for_subscribers', INTEGER, 0, '',
       'Start once every replayed topic has this many matched subscribers', low=0,
       high=100, read_only=True),
    _p('start_delay', DOUBLE, 0.5, 's',
       'Pause between the publishers being matched and the first message',
       read_only=True, **_NON_NEGATIVE),
)

# live_view: per-topic rates to the browser, by role (the 1 kHz topics at 100 Hz)
VIEW_ROLES = {'reference': 100.0, 'state': 100.0, 'command': 100.0, 'force': 100.0,
              'estimate': 100.0, 'feedback': 100.0, 'diagnostics': 0.0,
              'parameter_events': 0.0}

# the Parameters panel: the controller's gains and modes
PANEL_PARAMETERS = tuple(f'/{CONTROLLER}.{name}' for name in (
    'mode', 'c1', 'c2', 'c3', 'predictor_inputs', 'mode_switch_blend', 'safe_mode',
    'known_disturbance'))

LIVE_VIEW_PARAMS = (
    _p('host', STRING, '127.0.0.1', '',
       'Address the Foxglove WebSocket server binds to; another than 127.0.0.1 needs TLS '
       '(tls_cert, tls_key) or insecure: the panel can vent the actuator and change gains',
       read_only=True),
    _p('port', INTEGER, 8765, '', 'TCP port of the server (0: any free port)', low=0,
       high=65535, read_only=True),
    _p('tls_cert', STRING, '', '', 'PEM certificate file: serve wss:// only (with tls_key)',
       read_only=True),
    _p('tls_key', STRING, '', '', 'PEM PKCS#8 private key file of tls_cert', read_only=True),
    _p('insecure', BOOL, False, '',
       'Allow a plain ws:// server on an address other than 127.0.0.1', read_only=True),
) + tuple(
    _p(f'view_rate.{role}', DOUBLE, rate, 'Hz',
       f'Most messages per second of the {role} topic sent to clients (0: every message)',
       low=0.0, high=1e4) for role, rate in VIEW_ROLES.items()) + (
    _p('drain_period', DOUBLE, 0.01, 's',
       'How often received messages are taken from the middleware and forwarded',
       low=0.001, high=0.1, read_only=True),
    _p('message_backlog', INTEGER, 1024, 'messages',
       'Outgoing messages buffered per client; the oldest is dropped when full', low=16,
       high=1 << 20, read_only=True),
    _p('nodes', STRING_ARRAY, list(NODES), '',
       'Nodes whose parameters and services (reset_fault, enable) the panels reach',
       read_only=True),
    _p('panel_parameters', STRING_ARRAY, list(PANEL_PARAMETERS), '',
       'What the Parameters panel lists (as /node.name; any parameter of nodes can still '
       'be got and set by name); empty: every parameter of every node', read_only=True),
    _p('call_timeout', DOUBLE, 2.0, 's',
       'Longest wait for a node to answer a parameter or service request (each of two tries)',
       **_POSITIVE),
    _p('graph_period', DOUBLE, 2.0, 's', 'How often the connection graph is refreshed',
       low=0.1, high=60.0),
)

TABLE = {
    SHARED: SHARED_PARAMS,
    CONTROLLER: CONTROLLER_PARAMS,
    PLANT: PLANT_PARAMS,
    MASTER: MASTER_PARAMS,
    REFLECTOR: REFLECTOR_PARAMS,
    RECORDER: RECORDER_PARAMS,
    REPLAY: REPLAY_PARAMS,
    LIVE_VIEW: LIVE_VIEW_PARAMS,
}


def node_specs(node: str) -> dict[str, ParamSpec]:
    """
    Return the parameters a node declares: its own, then the shared ones it does not redefine.

    :param node: a node name from :data:`NODES`
    :returns: a dict from parameter name to :class:`ParamSpec`
    """
    specs = {spec.name: spec for spec in TABLE[node]}
    for spec in SHARED_PARAMS:
        specs.setdefault(spec.name, spec)
    return specs


def markdown_reference() -> str:
    """
    Render the parameter table as Markdown, for the README.

    :returns: the Markdown text
    """
    lines = []
    titles = {SHARED: 'shared (`/**`)'}
    for node, specs in TABLE.items():
        lines.append(f'#### {titles.get(node, "`" + node + "`")}')
        lines.append('')
        lines.append('| name | type | default | unit | range | read-only | description |')
        lines.append('|---|---|---|---|---|---|---|')
        for spec in specs:
            default = f'= `{spec.default_from}`' if spec.default_from else f'`{spec.default!r}`'
            default = default.replace("'", '')
            lines.append(
                f'| `{spec.name}` | {spec.kind} | {default} | {spec.unit} | '
                f'{spec.range_text()} | {"yes" if spec.read_only else ""} | '
                f'{spec.description} |')
        lines.append('')
    return '\n'.join(lines)
