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

from dataclasses import dataclass
import pathlib
from typing import Iterable

from pneu_teleop.core import parameters as param_table
from pneu_teleop.core import ros_yaml
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.node_configs import (
    controller_config, ControllerConfig, plant_config, PlantConfig, reference_config,
    ReferenceConfig, reflector_config, ReflectorConfig)
from pneu_teleop.core.stability import stability_advisories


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
    def sample_period(self) -> float:
        """Return the shared sample period T (s)."""
        return self.controller.sample_period


def read_parameter_file(path: str | pathlib.Path) -> dict[str, dict]:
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


def parse_parameter_text(text: str, path: str | pathlib.Path) -> dict[str, dict]:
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
    if section == param_table.SHARED:
        return param_table.SHARED
    name = section[1:] if section.startswith('/') else section
    if name in param_table.NODES + param_table.TOOL_NODES:
        return name
    raise ConfigError(f'{source}: unknown node section {section!r} '
                      f'(known: /**, {", ".join(param_table.NODES + param_table.TOOL_NODES)})')


def parse_override(text: str) -> tuple[str, str, object]:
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


def load_scenario(path: str | pathlib.Path | None = None, overrides: Iterable[str] = (),
                  sections: dict[str, dict] | None = None) -> Scenario:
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
    given = {node: {} for node in
             (param_table.SHARED,) + param_table.NODES + param_table.TOOL_NODES}
    for section, params in sections.items():
        given[_section_node(section, source)].update(params)
    return _scenario(_overridden(given, overrides), source)


def load_scenarios(paths: Iterable[str | pathlib.Path],
                   overrides: Iterable[str] = ()) -> Scenario:
    """
    Read several parameter files into one scenario, later files overriding earlier ones.

    As repeated ``--params-file`` arguments do in ROS 2: a parameter a later file sets for a
    section replaces what an earlier file set for the same section. Each file is checked
    alone first (unknown names, types, ranges), so an error names the file that holds the
    value; rules that span parameters are checked on the merged result.

    :param paths: the files, in order (one file: the same as :func:`load_scenario`)
    :param overrides: ``node.param=value`` strings, applied after every file
    :returns: a :class:`Scenario` whose ``source`` names every file, joined by ``' + '``
    :raises ConfigError: naming the file, the parameter and the rule
    """
    paths = [str(path) for path in paths]
    if len(paths) == 1:
        return load_scenario(paths[0], overrides)
    merged = {node: {} for node in
              (param_table.SHARED,) + param_table.NODES + param_table.TOOL_NODES}
    for path in paths:
        given = {node: {} for node in merged}
        for section, params in read_parameter_file(path).items():
            given[_section_node(section, path)].update(params)
        resolve_values(given, path)
        for node, params in given.items():
            merged[node].update(params)
    return _scenario(_overridden(merged, overrides), ' + '.join(paths))


def with_overrides(scenario: Scenario, overrides: Iterable[str]) -> Scenario:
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
    nodes = param_table.NODES if node == param_table.SHARED else (node,)
    specs = [param_table.node_specs(n)[name] for n in nodes if name in param_table.node_specs(n)]
    if not specs or isinstance(value, bool):
        return value
    if specs[0].kind == param_table.DOUBLE and isinstance(value, int):
        return float(value)
    if specs[0].kind == param_table.DOUBLE_ARRAY and isinstance(value, list):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                for v in value]
    return value


def _scenario(given, source):
    values = resolve_values(given, source)
    return scenario_from_values(values, given, source)


def resolve_values(given: dict[str, dict], source: str) -> dict[str, dict]:
    """
    Check every given value against the table and fill in defaults.

    :param given: {node or ``/**``: {name: value}} as written
    :param source: what to name in error messages
    :returns: {node: {name: value}} for each node, every declared parameter present
    :raises ConfigError: unknown name, wrong type or out-of-range value
    """
    given = {node: {name: value for name, value in params.items() if not ros_owned(name)}
             for node, params in given.items()}
    shared = given.get(param_table.SHARED, {})
    _check_shared(shared, source)
    return {node: _resolve_node(node, given.get(node, {}), shared, source)
            for node in param_table.NODES + tuple(n for n in param_table.TOOL_NODES if n in given)}


def _check_shared(shared, source):
    shared_specs = {spec.name: spec for spec in param_table.SHARED_PARAMS}
    for name, value in shared.items():
        if not any(name in param_table.node_specs(node) for node in param_table.NODES):
            raise ConfigError(f'{source}: /**.{name}: unknown parameter')
        if name in shared_specs:
            _checked(shared_specs[name], value, source, param_table.SHARED)


def _resolve_node(node, own, shared, source):
    """One node's values: its own, else the shared ones (``/**``), else the table's."""
    specs = param_table.node_specs(node)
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
            resolved[name] = _checked(spec, shared[name], source, param_table.SHARED)
        elif spec.default_from:
            following.append(spec)
        else:
            resolved[name] = _copy(spec.default)
    for spec in following:  # defaults that follow another value (preview_steps)
        resolved[spec.name] = _checked(spec, resolved[spec.default_from], source, node)
    return resolved


# parameters every rclpy node declares itself: a parameter file may set them for any node
ROS_PARAMETERS = ('use_sim_time', 'start_type_description_service')


def ros_owned(name: str) -> bool:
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


def scenario_from_values(values: dict[str, dict], given: dict[str, dict],
                         source: str = '') -> Scenario:
    """
    Build and cross-check the typed configuration from resolved values.

    :param values: {node: {name: value}} as from :func:`resolve_values`
    :param given: the values as written, kept for :func:`with_overrides`
    :param source: what to name in error messages
    :returns: a :class:`Scenario`
    :raises ConfigError: when a rule that spans parameters is broken
    """
    periods = {values[node]['sample_period'] for node in param_table.NODES}
    if len(periods) != 1:
        raise ConfigError(f'{source}: sample_period: must be the same for every node, '
                          f'got {sorted(periods)} (set it once under /**)')
    controller = controller_config(values[param_table.CONTROLLER], source)
    plant = plant_config(values[param_table.PLANT], source)
    reference = reference_config(values[param_table.MASTER], source)
    reflector = reflector_config(values[param_table.REFLECTOR], source)
    if controller.delay_adaptation == 'follow' and \
            reference.preview_steps < controller.delay_max:
        raise ConfigError(f'{source}: master_reference.preview_steps: preview_steps >= '
                          f'controller.delay_max is required with delay_adaptation follow '
                          f'(the preview must cover the largest N in use), got '
                          f'{reference.preview_steps} < {controller.delay_max}')
    warnings = tuple(stability_advisories(controller.c1, controller.delay_steps,
                                          controller.sample_period))
    return Scenario(controller, plant, reference, reflector, values, given, warnings, source)


def parameter_file_text(scenario: Scenario, extra: dict | None = None,
                        node_extra: dict[str, dict] | None = None) -> str:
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
        if section == param_table.SHARED:
            merged.update(extra)
        merged.update(node_extra.get(section, {}))
        if merged:
            document[section] = {'ros__parameters': _nested(merged)}
    for section, params in node_extra.items():
        if section not in document and params:
            document[section] = {'ros__parameters': _nested(params)}
    document.setdefault(param_table.SHARED, {'ros__parameters': _nested(extra)})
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
