"""Core tier: the scenario loader (ROS 2 parameter files) and its error messages."""

import pathlib
import textwrap

from pneu_teleop.core.config import load_scenario, with_overrides
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.parameters import markdown_reference, node_specs, NODES, TABLE
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / 'config').rglob('*.yaml'))


@pytest.mark.parametrize('path', SHIPPED, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_shipped_file_loads(path):
    scenario = load_scenario(path)
    assert scenario.sample_period == 0.001


def test_paper_files_are_the_table_1_values():
    for name in ('baseline_step', 'adaptive_ramp', 'predictive_step',
                 'adaptive_predictive_ramp', 'robustness_ramp'):
        s = load_scenario(ROOT / 'config' / 'paper' / f'{name}.yaml')
        c = s.controller
        assert (c.c1, c.c2, c.c3, c.damping, c.mass) == (25.0, 40.0, 30.0, 10.0, 1.0)
        assert s.plant.damping == 10.0 and s.reference.duration == 3.0
    robust = load_scenario(ROOT / 'config' / 'paper' / 'robustness_ramp.yaml')
    d = robust.plant.disturbance
    assert (d.offset, d.stiffness, d.damping, d.square_amplitude, d.square_frequency) == \
        (1.0, 200.0, 10.0, 0.1, 0.5)
    assert (robust.plant.delay_mode, robust.plant.delay_min_steps,
            robust.plant.delay_steps) == ('random', 1, 20)


def write(tmp_path, text):
    path = tmp_path / 'scenario.yaml'
    path.write_text(textwrap.dedent(text))
    return path


def error_of(path, overrides=()):
    with pytest.raises(ConfigError) as info:
        load_scenario(path, overrides)
    message = str(info.value)
    assert '\n' not in message
    return message


def test_shared_values_and_dependent_defaults(tmp_path):
    path = write(tmp_path, """
        /**:
          ros__parameters:
            delay_steps: 7
        plant_simulator:
          ros__parameters:
            delay_steps: 9
    """)
    s = load_scenario(path)
    assert s.controller.delay_steps == 7 and s.reference.preview_steps == 7
    assert s.plant.delay_steps == 9
    changed = with_overrides(s, ['/**.delay_steps=3'])
    assert changed.controller.delay_steps == 3 and changed.reference.preview_steps == 3
    assert changed.plant.delay_steps == 9  # its own value wins over the shared one


def test_nested_names_and_leading_slash(tmp_path):
    path = write(tmp_path, """
        /plant_simulator:
          ros__parameters:
            disturbance:
              offset: 2.5
    """)
    assert load_scenario(path).plant.disturbance.offset == 2.5


@pytest.mark.parametrize('body, expected', [
    ('controller:\n  ros__parameters:\n    c9: 1.0\n', 'controller.c9: unknown parameter'),
    ('controller:\n  ros__parameters:\n    c1: 25\n', 'controller.c1: expects a double'),
    ('controller:\n  ros__parameters:\n    mode: fuzzy\n',
     "controller.mode: 'fuzzy' is not one of"),
    ('controller:\n  ros__parameters:\n    c1: -1.0\n', 'controller.c1: -1.0 is outside > 0'),
    ('controller:\n  ros__parameters:\n    c2: 1200.0\n', 'c2 T < 1 (Eq. 10)'),
    ('controller:\n  ros__parameters:\n    c2: 600.0\n    c3: 500.0\n', '(c2 + c3) T < 1'),
    ('controller:\n  ros__parameters:\n    c3: .nan\n', 'controller.c3: must be finite'),
    ('controller:\n  ros__parameters:\n    pressure_min: 3.0\n    pressure_max: 1.0\n',
     'pressure_min < pressure_max'),
    ('plant_simulator:\n  ros__parameters:\n    integration_step: 3.0e-4\n',
     'whole multiple of integration_step'),
    ('plant_simulator:\n  ros__parameters:\n    delay_mode: random\n    delay_min_steps: 30\n',
     'delay_min_steps <= delay_steps'),
    ('plant_simulator:\n  ros__parameters:\n    disturbance:\n      layer_depths: [0.01]\n',
     'one entry per layer'),
    ('master_reference:\n  ros__parameters:\n    trajectory: waypoints\n',
     'needs at least one waypoint'),
    ('robot:\n  ros__parameters:\n    c1: 1.0\n', "unknown node section 'robot'"),
    ('controller:\n  c1: 1.0\n', 'exactly one key, "ros__parameters"'),
    ('controller: [1, 2\n', 'not valid YAML'),
])
def test_bad_files_fail_with_one_line_naming_file_parameter_and_rule(tmp_path, body, expected):
    path = write(tmp_path, body)
    message = error_of(path)
    assert str(path) in message
    assert expected in message


def test_missing_file(tmp_path):
    assert 'cannot read scenario file' in error_of(tmp_path / 'nope.yaml')


def test_overrides_and_their_errors(tmp_path):
    path = write(tmp_path, 'controller:\n  ros__parameters:\n    mode: baseline\n')
    s = load_scenario(path, ['controller.c1=15', 'plant_simulator.disturbance.offset=1'])
    assert s.controller.c1 == 15.0 and s.plant.disturbance.offset == 1.0
    assert 'expected node.param=value' in error_of(path, ['c1=15'])
    assert 'controller.c1: -3.0 is outside' in error_of(path, ['controller.c1=-3'])


def test_advisory_is_a_warning_not_an_error():
    s = load_scenario(ROOT / 'config' / 'paper' / 'predictive_step.yaml')
    assert any('c1 < 1 / (3 N T)' in w for w in s.warnings)
    assert not with_overrides(s, ['controller.c1=15.0']).warnings


def test_table_drives_the_readme_reference():
    text = markdown_reference()
    for node in NODES:
        for name in node_specs(node):
            assert f'`{name}`' in text
    for specs in TABLE.values():
        for spec in specs:
            assert f'`{spec.name}`' in text
    readme = (ROOT / 'README.md').read_text()
    assert text in readme, 'README parameter reference is stale: paste `pneu-teleop params`'


def test_broken_stability_conditions_raise_the_specific_error():
    from pneu_teleop.core.errors import StabilityError
    with pytest.raises(StabilityError, match=r'c2 T < 1 \(Eq. 10\)'):
        load_scenario(None, ['controller.c2=1200.0'])
    with pytest.raises(ConfigError) as caught:  # saturation order: a rule, not stability
        load_scenario(None, ['controller.pressure_min=3.0', 'controller.pressure_max=1.0'])
    assert not isinstance(caught.value, StabilityError)
