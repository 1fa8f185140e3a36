"""
The typed configuration of every node, built from resolved parameter values.

Each dataclass takes its defaults from the parameter table
(:mod:`pneu_teleop.core.parameters`), so no default is written twice; each builder checks the
rules that span parameters and raises :class:`ConfigError` naming the parameter and the rule.
"""

from dataclasses import dataclass, field

from pneu_teleop.core import parameters as param_table
from pneu_teleop.core.errors import ConfigError, StabilityError
from pneu_teleop.core.live_view import check_address
from pneu_teleop.core.stability import stability_violations


def _default(node: str, name: str):
    """Return a parameter's default from the table (lists as tuples: the configs are frozen)."""
    spec = param_table.node_specs(node)[name]
    if spec.default_from:
        return _default(node, spec.default_from)
    return tuple(spec.default) if isinstance(spec.default, list) else spec.default


@dataclass(frozen=True)
class ControllerConfig:
    """Slave controller settings (DESIGN section 4, ``controller``)."""

    mode: str = _default(param_table.CONTROLLER, 'mode')
    delay_steps: int = _default(param_table.CONTROLLER, 'delay_steps')
    c1: float = _default(param_table.CONTROLLER, 'c1')
    c2: float = _default(param_table.CONTROLLER, 'c2')
    c3: float = _default(param_table.CONTROLLER, 'c3')
    damping: float = _default(param_table.CONTROLLER, 'damping')
    mass: float = _default(param_table.CONTROLLER, 'mass')
    piston_area: float = _default(param_table.CONTROLLER, 'piston_area')
    known_disturbance: float = _default(param_table.CONTROLLER, 'known_disturbance')
    predictor_inputs: str = _default(param_table.CONTROLLER, 'predictor_inputs')
    pressure_min: float = _default(param_table.CONTROLLER, 'pressure_min')
    pressure_max: float = _default(param_table.CONTROLLER, 'pressure_max')
    mode_switch_blend: float = _default(param_table.CONTROLLER, 'mode_switch_blend')
    safe_mode: str = _default(param_table.CONTROLLER, 'safe_mode')
    start_enabled: bool = _default(param_table.CONTROLLER, 'start_enabled')
    state_timeout: float = _default(param_table.CONTROLLER, 'state_timeout')
    reference_timeout: float = _default(param_table.CONTROLLER, 'reference_timeout')
    delay_adaptation: str = _default(param_table.CONTROLLER, 'delay_adaptation')
    delay_source: str = _default(param_table.CONTROLLER, 'delay_source')
    delay_min: int = _default(param_table.CONTROLLER, 'delay_min')
    delay_max: int = _default(param_table.CONTROLLER, 'delay_max')
    delay_window: float = _default(param_table.CONTROLLER, 'delay_window')
    delay_excitation: float = _default(param_table.CONTROLLER, 'delay_excitation')
    delay_min_confidence: float = _default(param_table.CONTROLLER, 'delay_min_confidence')
    delay_hysteresis: float = _default(param_table.CONTROLLER, 'delay_hysteresis')
    delay_confirm_time: float = _default(param_table.CONTROLLER, 'delay_confirm_time')
    delay_mismatch_time: float = _default(param_table.CONTROLLER, 'delay_mismatch_time')
    sample_period: float = _default(param_table.CONTROLLER, 'sample_period')


@dataclass(frozen=True)
class DisturbanceConfig:
    """
    Interaction force model (see :mod:`pneu_teleop.core.disturbance`).

    The layer tuples are all of one length (the number of tissue layers).
    """

    offset: float = _default(param_table.PLANT, 'disturbance.offset')
    stiffness: float = _default(param_table.PLANT, 'disturbance.stiffness')
    damping: float = _default(param_table.PLANT, 'disturbance.damping')
    square_amplitude: float = _default(param_table.PLANT, 'disturbance.square_amplitude')
    square_frequency: float = _default(param_table.PLANT, 'disturbance.square_frequency')
    layer_depths: tuple = _default(param_table.PLANT, 'disturbance.layer_depths')
    layer_stiffness: tuple = _default(param_table.PLANT, 'disturbance.layer_stiffness')
    layer_puncture_force: tuple = _default(param_table.PLANT, 'disturbance.layer_puncture_force')
    layer_cutting_force: tuple = _default(param_table.PLANT, 'disturbance.layer_cutting_force')
    layer_friction: tuple = _default(param_table.PLANT, 'disturbance.layer_friction')
    layer_viscous_friction: tuple = _default(param_table.PLANT,
                                             'disturbance.layer_viscous_friction')
    friction_velocity: float = _default(param_table.PLANT, 'disturbance.friction_velocity')

    @property
    def layer_count(self) -> int:
        """Return the number of tissue layers of the needle model (0: the paper's model)."""
        return len(self.layer_depths)


@dataclass(frozen=True)
class PlantConfig:
    """Delayed-pressure actuator simulator settings (``plant_simulator``)."""

    mass: float = _default(param_table.PLANT, 'mass')
    damping: float = _default(param_table.PLANT, 'damping')
    piston_area: float = _default(param_table.PLANT, 'piston_area')
    delay_steps: int = _default(param_table.PLANT, 'delay_steps')
    delay_mode: str = _default(param_table.PLANT, 'delay_mode')
    delay_min_steps: int = _default(param_table.PLANT, 'delay_min_steps')
    delay_schedule: tuple = _default(param_table.PLANT, 'delay_schedule')
    delay_schedule_interpolation: str = _default(param_table.PLANT,
                                                 'delay_schedule_interpolation')
    seed: int = _default(param_table.PLANT, 'seed')
    integration_step: float = _default(param_table.PLANT, 'integration_step')
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    wait_for_subscribers: int = _default(param_table.PLANT, 'wait_for_subscribers')
    command_timeout: float = _default(param_table.PLANT, 'command_timeout')
    safe_pressure: float = _default(param_table.PLANT, 'safe_pressure')
    clock_every: int = _default(param_table.PLANT, 'clock_every')
    lockstep: bool = _default(param_table.PLANT, 'lockstep')
    sample_period: float = _default(param_table.PLANT, 'sample_period')

    @property
    def substeps(self) -> int:
        """Return the number of Euler substeps per sample."""
        return round(self.sample_period / self.integration_step)


@dataclass(frozen=True)
class DeviceConfig:
    """The master device mode's settings (``trajectory: device``)."""

    topic: str = _default(param_table.MASTER, 'device_topic')
    force_topic: str = _default(param_table.MASTER, 'device_force_topic')
    joint: str = _default(param_table.MASTER, 'device_joint')
    motion_scale: float = _default(param_table.MASTER, 'motion_scale')
    offset: float = _default(param_table.MASTER, 'device_offset')
    workspace_min: float = _default(param_table.MASTER, 'workspace_min')
    workspace_max: float = _default(param_table.MASTER, 'workspace_max')
    velocity_limit: float = _default(param_table.MASTER, 'velocity_limit')
    timeout: float = _default(param_table.MASTER, 'device_timeout')


@dataclass(frozen=True)
class ReferenceConfig:
    """Scripted master trajectory settings (``master_reference``)."""

    trajectory: str = _default(param_table.MASTER, 'trajectory')
    start_time: float = _default(param_table.MASTER, 'start_time')
    amplitude: float = _default(param_table.MASTER, 'amplitude')
    velocity: float = _default(param_table.MASTER, 'velocity')
    frequency: float = _default(param_table.MASTER, 'frequency')
    waypoint_times: tuple = _default(param_table.MASTER, 'waypoint_times')
    waypoint_positions: tuple = _default(param_table.MASTER, 'waypoint_positions')
    duration: float = _default(param_table.MASTER, 'duration')
    preview_steps: int = _default(param_table.MASTER, 'preview_steps')
    feedforward: bool = _default(param_table.MASTER, 'feedforward')
    sample_period: float = _default(param_table.MASTER, 'sample_period')
    device: DeviceConfig = field(default_factory=DeviceConfig)

    @property
    def samples(self) -> int:
        """Return the number of samples K of a run (t_k = k T for k = 0 .. K - 1)."""
        return round(self.duration / self.sample_period)


@dataclass(frozen=True)
class ReflectorConfig:
    """Force-feedback settings (``force_reflector``)."""

    source: str = _default(param_table.REFLECTOR, 'source')
    force_scale: float = _default(param_table.REFLECTOR, 'force_scale')
    cutoff_frequency: float = _default(param_table.REFLECTOR, 'cutoff_frequency')
    force_limit: float = _default(param_table.REFLECTOR, 'force_limit')
    rate_limit: float = _default(param_table.REFLECTOR, 'rate_limit')
    timeout: float = _default(param_table.REFLECTOR, 'timeout')
    sample_period: float = _default(param_table.REFLECTOR, 'sample_period')


@dataclass(frozen=True)
class RunSettings:
    """What every node reads beside its own settings: the shared run parameters (``/**``)."""

    sample_period: float = _default(param_table.CONTROLLER, 'sample_period')
    lockstep: bool = _default(param_table.CONTROLLER, 'lockstep')
    lockstep_timeout: float = _default(param_table.CONTROLLER, 'lockstep_timeout')
    stats_window: int = _default(param_table.CONTROLLER, 'stats_window')
    executor: str = _default(param_table.CONTROLLER, 'executor')
    intra_process: bool = _default(param_table.CONTROLLER, 'intra_process')
    realtime_priority: int = _default(param_table.CONTROLLER, 'realtime_priority')


def run_settings(node_values: dict) -> RunSettings:
    """
    Build the shared run settings of a node.

    :param node_values: the node's resolved parameters
    :returns: the settings
    """
    return _build(RunSettings, node_values)


def _build(cls, node_values, **extra):
    names = {f.name for f in cls.__dataclass_fields__.values()}
    kwargs = {name: node_values[name] for name in names if name in node_values}
    kwargs.update(extra)
    return cls(**kwargs)


def controller_config(node_values: dict, source: str = '') -> ControllerConfig:
    """
    Build a :class:`ControllerConfig` and check the rules that span its parameters.

    :param node_values: the controller's resolved parameters
    :param source: what to name in error messages
    :returns: the configuration
    :raises StabilityError: a stability condition (Eqs. 10, 15, 35) is broken
    :raises ConfigError: the saturation order is broken
    """
    config = _build(ControllerConfig, node_values)
    problems = stability_violations(config.c1, config.c2, config.c3, config.sample_period)
    if problems:
        raise StabilityError(f'{source}: controller: gains break the stability condition '
                             f'{problems[0]}')
    if not config.delay_min <= config.delay_max:
        raise ConfigError(f'{source}: controller.delay_min: delay_min <= delay_max is '
                          f'required, got {config.delay_min} > {config.delay_max}')
    if config.delay_adaptation != 'off' and \
            not config.delay_min <= config.delay_steps <= config.delay_max:
        raise ConfigError(f'{source}: controller.delay_steps: delay_min <= delay_steps <= '
                          f'delay_max is required with delay_adaptation '
                          f'{config.delay_adaptation}, got {config.delay_steps} outside '
                          f'[{config.delay_min}, {config.delay_max}]')
    if not config.pressure_min < config.pressure_max:
        raise ConfigError(f'{source}: controller.pressure_min: pressure_min < pressure_max '
                          f'is required, got {config.pressure_min:g} >= '
                          f'{config.pressure_max:g}')
    return config


def plant_config(node_values: dict, source: str = '') -> PlantConfig:
    """
    Build a :class:`PlantConfig` and check the rules that span its parameters.

    :param node_values: the plant's resolved parameters
    :param source: what to name in error messages
    :returns: the configuration
    :raises ConfigError: substep, delay or needle-layer rule broken
    """
    prefix = 'disturbance.'
    disturbance_values = {name[len(prefix):]: value for name, value in node_values.items()
                          if name.startswith(prefix)}
    layers = {name: tuple(value) for name, value in disturbance_values.items()
              if name.startswith('layer_')}
    disturbance = _build(DisturbanceConfig, disturbance_values, **layers)
    config = _build(PlantConfig, node_values, disturbance=disturbance,
                    delay_schedule=tuple(node_values.get('delay_schedule', ())))
    _check_schedule(config, source)
    ratio = config.sample_period / config.integration_step
    if abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise ConfigError(f'{source}: plant_simulator.integration_step: sample_period must be '
                          f'a whole multiple of integration_step, got '
                          f'{config.sample_period:g} / {config.integration_step:g} = {ratio:g}')
    if config.delay_mode == 'random' and config.delay_min_steps > config.delay_steps:
        raise ConfigError(f'{source}: plant_simulator.delay_min_steps: delay_min_steps <= '
                          f'delay_steps is required in random mode, got '
                          f'{config.delay_min_steps} > {config.delay_steps}')
    lengths = {name: len(value) for name, value in layers.items()}
    if len(set(lengths.values())) > 1:
        listed = ', '.join(f'{name} has {count}' for name, count in sorted(lengths.items()))
        raise ConfigError(f'{source}: plant_simulator.disturbance.layer_depths: every layer_* '
                          f'list must have one entry per layer, but {listed}')
    depths = disturbance.layer_depths
    if any(b <= a for a, b in zip(depths, depths[1:])):
        raise ConfigError(f'{source}: plant_simulator.disturbance.layer_depths: must be '
                          f'strictly increasing, got {list(depths)}')
    return config


def _check_schedule(config, source):
    schedule = config.delay_schedule
    name = f'{source}: plant_simulator.delay_schedule'
    if not schedule:
        return
    if config.delay_mode != 'fixed':
        raise ConfigError(f'{name}: a schedule needs delay_mode fixed (the random delay of '
                          f'Figure 9 has none)')
    if len(schedule) % 2:
        raise ConfigError(f'{name}: must be pairs t, D (an even count), got {len(schedule)} '
                          f'values')
    times, delays = schedule[0::2], schedule[1::2]
    if any(b <= a for a, b in zip(times, times[1:])):
        raise ConfigError(f'{name}: times must be strictly increasing, got {list(times)}')
    if any(d != int(d) or not 0 <= d <= param_table.MAX_DELAY_STEPS for d in delays):
        raise ConfigError(f'{name}: delays must be whole numbers in [0, '
                          f'{param_table.MAX_DELAY_STEPS}], got {list(delays)}')


def reference_config(node_values: dict, source: str = '') -> ReferenceConfig:
    """
    Build a :class:`ReferenceConfig` and check the rules that span its parameters.

    :param node_values: the master's resolved parameters
    :param source: what to name in error messages
    :returns: the configuration
    :raises ConfigError: waypoint or duration rule broken
    """
    device = DeviceConfig(**{name: node_values.get(f'device_{name}', node_values.get(name))
                             for name in DeviceConfig.__dataclass_fields__})
    config = _build(ReferenceConfig, node_values, device=device,
                    waypoint_times=tuple(node_values['waypoint_times']),
                    waypoint_positions=tuple(node_values['waypoint_positions']))
    times, positions = config.waypoint_times, config.waypoint_positions
    if len(times) != len(positions):
        raise ConfigError(f'{source}: master_reference.waypoint_positions: needs one position '
                          f'per waypoint time, got {len(positions)} for {len(times)}')
    if config.trajectory == 'waypoints' and not times:
        raise ConfigError(f'{source}: master_reference.waypoint_times: trajectory "waypoints" '
                          f'needs at least one waypoint')
    if any(b <= a for a, b in zip(times, times[1:])):
        raise ConfigError(f'{source}: master_reference.waypoint_times: must be strictly '
                          f'increasing, got {list(times)}')
    if not node_values['workspace_min'] < node_values['workspace_max']:
        raise ConfigError(f'{source}: master_reference.workspace_min: workspace_min < '
                          f'workspace_max is required, got {node_values["workspace_min"]:g} '
                          f'>= {node_values["workspace_max"]:g}')
    if config.samples < 1:
        raise ConfigError(f'{source}: master_reference.duration: must cover at least one '
                          f'sample, got {config.duration:g} s')
    return config


def reflector_config(node_values: dict, source: str = '') -> ReflectorConfig:
    """
    Build a :class:`ReflectorConfig` (its rules are all per parameter).

    :param node_values: the force reflector's resolved parameters
    :param source: what to name in error messages (unused: no cross-parameter rule)
    :returns: the configuration
    """
    return _build(ReflectorConfig, node_values)


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's settings (see the parameter table)."""

    output: str
    topics: tuple
    start_topic: str
    start_timeout: float
    flush_period: float
    chunk_size: int
    compression: str
    drain_period: float
    scenario_file: str


def recorder_config(node_values: dict, source: str = '') -> RecorderConfig:
    """
    Build a :class:`RecorderConfig` and check the rules that span its parameters.

    :param node_values: the recorder's resolved parameters
    :param source: what to name in error messages
    :returns: the configuration
    :raises ConfigError: a topic name is not absolute, or start_topic is not recorded
    """
    prefix = f'{source}: ' if source else ''
    topics = tuple(node_values['topics'])
    if not topics:
        raise ConfigError(f'{prefix}recorder.topics: must name at least one topic')
    for topic in topics:
        if not topic.startswith('/') or len(set(topics)) != len(topics):
            raise ConfigError(f'{prefix}recorder.topics: names must be absolute (start with '
                              f'"/") and distinct, got {list(topics)}')
    start = node_values['start_topic']
    if start and start not in topics:
        raise ConfigError(f'{prefix}recorder.start_topic: {start!r} must be one of the '
                          f'recorded topics (or empty)')
    if node_values['drain_period'] > node_values['flush_period']:
        raise ConfigError(f'{prefix}recorder.drain_period: must not exceed flush_period '
                          f'({node_values["drain_period"]} > {node_values["flush_period"]})')
    return _build(RecorderConfig, node_values, topics=topics)


@dataclass(frozen=True)
class ReplayConfig:
    """The replay node's settings (see the parameter table)."""

    bag: str
    rate: float
    topics: tuple
    loop: bool
    clock: bool
    clock_period: float
    wait_for_subscribers: int
    start_delay: float


def replay_config(node_values: dict, source: str = '') -> ReplayConfig:
    """
    Build a :class:`ReplayConfig`.

    :param node_values: the replay node's resolved parameters
    :param source: what to name in error messages
    :returns: the configuration
    :raises ConfigError: when no bag is given
    """
    prefix = f'{source}: ' if source else ''
    if not node_values['bag']:
        raise ConfigError(f'{prefix}replay.bag: the bag directory to replay is required')
    return _build(ReplayConfig, node_values, topics=tuple(node_values['topics']))


@dataclass(frozen=True)
class LiveViewConfig:
    """The live view's settings (see the parameter table)."""

    host: str
    port: int
    tls_cert: str
    tls_key: str
    insecure: bool
    view_rates: dict
    drain_period: float
    message_backlog: int
    nodes: tuple
    panel_parameters: tuple
    call_timeout: float
    graph_period: float


def live_view_config(node_values: dict, source: str = '') -> LiveViewConfig:
    """
    Build a :class:`LiveViewConfig` and check its address rule.

    :param node_values: the live view's resolved parameters
    :param source: what to name in error messages
    :returns: the configuration
    :raises ConfigError: a non-loopback address without TLS or ``insecure``
    """
    prefix = f'{source}: ' if source else ''
    try:
        check_address(node_values['host'], node_values['tls_cert'], node_values['tls_key'],
                      node_values['insecure'])
    except ConfigError as error:
        raise ConfigError(f'{prefix}{error}') from None
    rates = {role: node_values[f'view_rate.{role}'] for role in param_table.VIEW_ROLES}
    return _build(LiveViewConfig, node_values, view_rates=rates,
                  nodes=tuple(node_values['nodes']),
                  panel_parameters=tuple(node_values['panel_parameters']))
