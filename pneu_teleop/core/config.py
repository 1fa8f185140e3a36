"""
Scenario files: ROS 2 parameter files read into validated, typed configurations.

A scenario is an ordinary ROS 2 parameter file::

    /**:
      ros__parameters:
        delay_steps: 20
    controller:
      ros__parameters:
        mode: adaptive_predictive
    plant_simulator:
      ros__parameters:
        disturbance:
          offset: 1.0

The same file is given to ``ros2 run ... --ros-args --params-file FILE``, to the composed
graph and to the offline simulator. Every value is checked against the parameter table
(:mod:`pneu_teleop.core.parameters`); a wrong one raises :class:`ConfigError` with one line
naming the file, the parameter and the rule.
"""

from dataclasses import dataclass, field
import pathlib

from pneu_teleop.core import parameters as P
from pneu_teleop.core import ros_yaml
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.stability import stability_advisories, stability_violations


def _default(node: str, name: str):
    """Return a parameter's default from the table (lists as tuples: the configs are frozen)."""
    spec = P.node_specs(node)[name]
    if spec.default_from:
        return _default(node, spec.default_from)
    return tuple(spec.default) if isinstance(spec.default, list) else spec.default


@dataclass(frozen=True)
class ControllerConfig:
    """Slave controller settings (DESIGN section 4, ``controller``)."""

    mode: str = _default(P.CONTROLLER, 'mode')
    delay_steps: int = _default(P.CONTROLLER, 'delay_steps')
    c1: float = _default(P.CONTROLLER, 'c1')
    c2: float = _default(P.CONTROLLER, 'c2')
    c3: float = _default(P.CONTROLLER, 'c3')
    damping: float = _default(P.CONTROLLER, 'damping')
    mass: float = _default(P.CONTROLLER, 'mass')
    piston_area: float = _default(P.CONTROLLER, 'piston_area')
    known_disturbance: float = _default(P.CONTROLLER, 'known_disturbance')
    predictor_inputs: str = _default(P.CONTROLLER, 'predictor_inputs')
    pressure_min: float = _default(P.CONTROLLER, 'pressure_min')
    pressure_max: float = _default(P.CONTROLLER, 'pressure_max')
    mode_switch_blend: float = _default(P.CONTROLLER, 'mode_switch_blend')
    sample_period: float = _default(P.CONTROLLER, 'sample_period')


@dataclass(frozen=True)
class DisturbanceConfig:
    """
    Interaction force model (see :mod:`pneu_teleop.core.disturbance`).

    The layer tuples are all of one length (the number of tissue layers).
    """

    offset: float = _default(P.PLANT, 'disturbance.offset')
    stiffness: float = _default(P.PLANT, 'disturbance.stiffness')
    damping: float = _default(P.PLANT, 'disturbance.damping')
    square_amplitude: float = _default(P.PLANT, 'disturbance.square_amplitude')
    square_frequency: float = _default(P.PLANT, 'disturbance.square_frequency')
    layer_depths: tuple = _default(P.PLANT, 'disturbance.layer_depths')
    layer_stiffness: tuple = _default(P.PLANT, 'disturbance.layer_stiffness')
    layer_puncture_force: tuple = _default(P.PLANT, 'disturbance.layer_puncture_force')
    layer_cutting_force: tuple = _default(P.PLANT, 'disturbance.layer_cutting_force')
    layer_friction: tuple = _default(P.PLANT, 'disturbance.layer_friction')
    layer_viscous_friction: tuple = _default(P.PLANT, 'disturbance.layer_viscous_friction')
    friction_velocity: float = _default(P.PLANT, 'disturbance.friction_velocity')

    @property
    def layer_count(self):
        """Return the number of tissue layers of the needle model (0: the paper's model)."""
        return len(self.layer_depths)


@dataclass(frozen=True)
class PlantConfig:
    """Delayed-pressure actuator simulator settings (``plant_simulator``)."""

    mass: float = _default(P.PLANT, 'mass')
    damping: float = _default(P.PLANT, 'damping')
    piston_area: float = _default(P.PLANT, 'piston_area')
    delay_steps: int = _default(P.PLANT, 'delay_steps')
    delay_mode: str = _default(P.PLANT, 'delay_mode')
    delay_min_steps: int = _default(P.PLANT, 'delay_min_steps')
    seed: int = _default(P.PLANT, 'seed')
    integration_step: float = _default(P.PLANT, 'integration_step')
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    lockstep: bool = _default(P.PLANT, 'lockstep')
    sample_period: float = _default(P.PLANT, 'sample_period')

    @property
    def substeps(self):
        """Return the number of Euler substeps per sample."""
        return round(self.sample_period / self.integration_step)


@dataclass(frozen=True)
class ReferenceConfig:
    """Scripted master trajectory settings (``master_reference``)."""

    trajectory: str = _default(P.MASTER, 'trajectory')
    start_time: float = _default(P.MASTER, 'start_time')
    amplitude: float = _default(P.MASTER, 'amplitude')
    velocity: float = _default(P.MASTER, 'velocity')
    frequency: float = _default(P.MASTER, 'frequency')
    waypoint_times: tuple = _default(P.MASTER, 'waypoint_times')
    waypoint_positions: tuple = _default(P.MASTER, 'waypoint_positions')
    duration: float = _default(P.MASTER, 'duration')
    preview_steps: int = _default(P.MASTER, 'preview_steps')
    feedforward: bool = _default(P.MASTER, 'feedforward')
    sample_period: float = _default(P.MASTER, 'sample_period')

    @property
    def samples(self):
        """Return the number of samples K of a run (t_k = k T for k = 0 .. K - 1)."""
        return round(self.duration / self.sample_period)


@dataclass(frozen=True)
class ReflectorConfig:
    """Force-feedback settings (``force_reflector``)."""

    source: str = _default(P.REFLECTOR, 'source')
    force_scale: float = _default(P.REFLECTOR, 'force_scale')
    cutoff_frequency: float = _default(P.REFLECTOR, 'cutoff_frequency')
    force_limit: float = _default(P.REFLECTOR, 'force_limit')
    rate_limit: float = _default(P.REFLECTOR, 'rate_limit')
    timeout: float = _default(P.REFLECTOR, 'timeout')
    sample_period: float = _default(P.REFLECTOR, 'sample_period')


@dataclass(frozen=True)
class Scenario:
    """
    One scenario: every node's configuration, plus the resolved values they came from.

    :param values: node name -> {parameter name: value}, every declared parameter resolved
    :param given: section -> {parameter name: value} as written (file, then overrides)
    :param warnings: advisory messages (e.g. c1 >= 1 / (3 N T))
    :param source: the file it was read from, or ``''``
    """

    controller: ControllerConfig
    plant: PlantConfig
    reference: ReferenceConfig
    reflector: ReflectorConfig
    values: dict
    given: dict
    warnings: tuple = ()
    source: str = ''

    @property
    def sample_period(self):
        """Return the shared sample period T (s)."""
        return self.controller.sample_period


def read_parameter_file(path):
    """
    Read a ROS 2 parameter file into flat per-node sections.

    :param path: the YAML file
    :returns: {section: {dotted name: value}}, sections as written (``/**``, ``controller``)
    :raises ConfigError: unreadable file, bad YAML or a structure that is not a parameter file
    """
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as error:
        raise ConfigError(f'{path}: cannot read scenario file: {error.strerror}') from error
    return parse_parameter_text(text, path)


def parse_parameter_text(text, path):
    """
    Parse the text of a ROS 2 parameter file into flat per-node sections.

    :param text: the YAML text
    :param path: what to name in error messages
    :returns: {section: {dotted name: value}}
    :raises ConfigError: bad YAML or a structure that is not a parameter file
    """
    try:
        document = ros_yaml.load(text)
    except ConfigError as error:
        raise ConfigError(f'{path}: {error}') from None
    if not isinstance(document, dict):
        raise ConfigError(f'{path}: a parameter file is a mapping of node names to '
                          f'"ros__parameters" sections')
    sections = {}
    for node, body in document.items():
        if not isinstance(body, dict) or set(body) != {'ros__parameters'}:
            raise ConfigError(f'{path}: section {node!r} must contain exactly one key, '
                              f'"ros__parameters"')
        params = body['ros__parameters'] or {}
        if not isinstance(params, dict):
            raise ConfigError(f'{path}: {node}.ros__parameters must be a mapping')
        sections[str(node)] = _flatten(params, '')
    return sections


def _one_line(error):
    return ' '.join(str(error).split())


def _flatten(mapping, prefix):
    flat = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def _section_node(section, source):
    if section == P.SHARED:
        return P.SHARED
    name = section[1:] if section.startswith('/') else section
    if name in P.NODES + P.TOOL_NODES:
        return name
    raise ConfigError(f'{source}: unknown node section {section!r} '
                      f'(known: /**, {", ".join(P.NODES + P.TOOL_NODES)})')


def parse_override(text):
    """
    Parse a ``--set`` override ``node.param=value`` (``/**.param=value`` for shared values).

    :param text: the override as typed
    :returns: (node, parameter name, value parsed as a YAML scalar)
    :raises ConfigError: when it is not of that form
    """
    key, sep, raw = text.partition('=')
    node, dot, name = key.strip().partition('.')
    if not sep or not dot or not name:
        raise ConfigError(f'--set {text!r}: expected node.param=value '
                          f'(e.g. controller.c1=15.0)')
    try:
        value = ros_yaml.load(raw) if raw.strip() else ''
    except ConfigError as error:
        raise ConfigError(f'--set {text!r}: {error}') from None
    return node, name, value


def load_scenario(path=None, overrides=(), sections=None):
    """
    Read, override, validate and resolve a scenario.

    :param path: a ROS 2 parameter file, or ``None`` for the built-in defaults
    :param overrides: ``node.param=value`` strings, applied after the file
    :param sections: already-read sections (instead of ``path``), as from
        :func:`read_parameter_file`
    :returns: a :class:`Scenario`
    :raises ConfigError: naming the file, the parameter and the rule
    """
    source = str(path) if path is not None else '<defaults>'
    if sections is None:
        sections = read_parameter_file(path) if path is not None else {}
    given = {node: {} for node in (P.SHARED,) + P.NODES + P.TOOL_NODES}
    for section, params in sections.items():
        given[_section_node(section, source)].update(params)
    return _scenario(_overridden(given, overrides), source)


def with_overrides(scenario, overrides):
    """
    Return a copy of a scenario with ``node.param=value`` overrides applied and re-validated.

    Defaults that follow another value (``preview_steps`` follows ``delay_steps``) follow
    the overridden value too.

    :param scenario: the scenario to copy
    :param overrides: ``node.param=value`` strings
    :returns: the new :class:`Scenario`
    :raises ConfigError: as :func:`load_scenario`
    """
    return _scenario(_overridden(scenario.given, overrides), scenario.source)


def _overridden(given, overrides):
    given = {node: dict(params) for node, params in given.items()}
    for text in overrides:
        node, name, value = parse_override(text)
        node = _section_node(node, f'--set {text}')
        given[node][name] = _as_declared(node, name, value)
    return given


def _as_declared(node, name, value):
    """Let a command-line override write 15 for the double 15.0 (files must be exact)."""
    nodes = P.NODES if node == P.SHARED else (node,)
    specs = [P.node_specs(n)[name] for n in nodes if name in P.node_specs(n)]
    if not specs or isinstance(value, bool):
        return value
    if specs[0].kind == P.DOUBLE and isinstance(value, int):
        return float(value)
    if specs[0].kind == P.DOUBLE_ARRAY and isinstance(value, list):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                for v in value]
    return value


def _scenario(given, source):
    values = resolve_values(given, source)
    return scenario_from_values(values, given, source)


def resolve_values(given, source):
    """
    Check every given value against the table and fill in defaults.

    :param given: {node or ``/**``: {name: value}} as written
    :param source: what to name in error messages
    :returns: {node: {name: value}} for each node, every declared parameter present
    :raises ConfigError: unknown name, wrong type or out-of-range value
    """
    given = {node: {name: value for name, value in params.items() if not ros_owned(name)}
             for node, params in given.items()}
    shared = given.get(P.SHARED, {})
    _check_shared(shared, source)
    return {node: _resolve_node(node, given.get(node, {}), shared, source)
            for node in P.NODES + tuple(n for n in P.TOOL_NODES if n in given)}


def _check_shared(shared, source):
    shared_specs = {spec.name: spec for spec in P.SHARED_PARAMS}
    for name, value in shared.items():
        if not any(name in P.node_specs(node) for node in P.NODES):
            raise ConfigError(f'{source}: /**.{name}: unknown parameter')
        if name in shared_specs:
            _checked(shared_specs[name], value, source, P.SHARED)


def _resolve_node(node, own, shared, source):
    """One node's values: its own, else the shared ones (``/**``), else the table's."""
    specs = P.node_specs(node)
    for name in own:
        if name not in specs:
            raise ConfigError(f'{source}: {node}.{name}: unknown parameter '
                              f'(see "pneu-teleop params")')
    resolved = {}
    following = []
    for name, spec in specs.items():
        if name in own:
            resolved[name] = _checked(spec, own[name], source, node)
        elif name in shared:
            resolved[name] = _checked(spec, shared[name], source, P.SHARED)
        elif spec.default_from:
            following.append(spec)
        else:
            resolved[name] = _copy(spec.default)
    for spec in following:  # defaults that follow another value (preview_steps)
        resolved[spec.name] = _checked(spec, resolved[spec.default_from], source, node)
    return resolved


# parameters every rclpy node declares itself: a parameter file may set them for any node
ROS_PARAMETERS = ('use_sim_time', 'start_type_description_service')


def ros_owned(name):
    """
    Tell whether a parameter belongs to rclpy rather than to this package.

    :param name: the parameter name
    :returns: True for ``use_sim_time`` and the like, and ``qos_overrides.*``
    """
    return name in ROS_PARAMETERS or name.startswith('qos_overrides.')


def _copy(value):
    return list(value) if isinstance(value, list) else value


def _checked(spec, value, source, node):
    try:
        return spec.check(value)
    except ConfigError as error:
        raise ConfigError(f'{source}: {node}.{spec.name}: {error}') from None


def scenario_from_values(values, given, source=''):
    """
    Build and cross-check the typed configuration from resolved values.

    :param values: {node: {name: value}} as from :func:`resolve_values`
    :param given: the values as written, kept for :func:`with_overrides`
    :param source: what to name in error messages
    :returns: a :class:`Scenario`
    :raises ConfigError: when a rule that spans parameters is broken
    """
    periods = {values[node]['sample_period'] for node in P.NODES}
    if len(periods) != 1:
        raise ConfigError(f'{source}: sample_period: must be the same for every node, '
                          f'got {sorted(periods)} (set it once under /**)')
    controller = controller_config(values[P.CONTROLLER], source)
    plant = plant_config(values[P.PLANT], source)
    reference = reference_config(values[P.MASTER], source)
    reflector = reflector_config(values[P.REFLECTOR], source)
    warnings = tuple(stability_advisories(controller.c1, controller.delay_steps,
                                          controller.sample_period))
    return Scenario(controller, plant, reference, reflector, values, given, warnings, source)


def _build(cls, node_values, **extra):
    names = {f.name for f in cls.__dataclass_fields__.values()}
    kwargs = {name: node_values[name] for name in names if name in node_values}
    kwargs.update(extra)
    return cls(**kwargs)


def controller_config(node_values, source=''):
    """
    Build a :class:`ControllerConfig` and check the rules that span its parameters.

    :param node_values: the controller's resolved parameters
    :param source: what to name in error messages
    :returns: the configuration
    :raises ConfigError: a stability condition or the saturation order is broken
    """
    config = _build(ControllerConfig, node_values)
    problems = stability_violations(config.c1, config.c2, config.c3, config.sample_period)
    if problems:
        raise ConfigError(f'{source}: controller: gains break the stability condition '
                          f'{problems[0]}')
    if not config.pressure_min < config.pressure_max:
        raise ConfigError(f'{source}: controller.pressure_min: pressure_min < pressure_max '
                          f'is required, got {config.pressure_min:g} >= '
                          f'{config.pressure_max:g}')
    return config


def plant_config(node_values, source=''):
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
    config = _build(PlantConfig, node_values, disturbance=disturbance)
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


def reference_config(node_values, source=''):
    """
    Build a :class:`ReferenceConfig` and check the rules that span its parameters.

    :param node_values: the master's resolved parameters
    :param source: what to name in error messages
    :returns: the configuration
    :raises ConfigError: waypoint or duration rule broken
    """
    config = _build(ReferenceConfig, node_values,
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


def reflector_config(node_values, source=''):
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


def recorder_config(node_values, source=''):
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


def replay_config(node_values, source=''):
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


def parameter_file_text(scenario, extra=None, node_extra=None):
    """
    Write a scenario (file and overrides as given) as the text of one ROS 2 parameter file.

    :param scenario: the :class:`Scenario`
    :param extra: {parameter: value} for every node (``/**``: run settings such as lockstep)
    :param node_extra: {node: {parameter: value}} for single nodes
    :returns: the YAML text
    """
    document = {}
    extra = extra or {}
    node_extra = node_extra or {}
    for section, params in scenario.given.items():
        merged = dict(params)
        if section == P.SHARED:
            merged.update(extra)
        merged.update(node_extra.get(section, {}))
        if merged:
            document[section] = {'ros__parameters': _nested(merged)}
    for section, params in node_extra.items():
        if section not in document and params:
            document[section] = {'ros__parameters': _nested(params)}
    document.setdefault(P.SHARED, {'ros__parameters': _nested(extra)})
    return ros_yaml.dump(document)


def _nested(flat):
    tree = {}
    for name, value in flat.items():
        node = tree
        parts = name.split('.')
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return tree
