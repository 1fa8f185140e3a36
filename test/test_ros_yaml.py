"""
Scalars typed as ``ros2 run --params-file`` types them (DESIGN 4).

Two tiers: the rules of rcl's ``get_value`` (``parse.c``) written out by hand, and the same
forms given to the real parser through rclpy (a node with
``automatically_declare_parameters_from_overrides`` reports type and value), so the loader
and ROS can never disagree on a file.
"""

import math
import textwrap

from pneu_teleop.core import ros_yaml
from pneu_teleop.core.config import load_scenario, parameter_file_text, parse_override
from pneu_teleop.core.errors import ConfigError
import pytest

# (text in the file, the value rcl reads); the table of the issue first
HAND_DERIVED = [
    ('1e-5', 1e-05), ('2.5E3', 2500.0), ('.inf', math.inf), ('25', 25), ('yes', True),
    ("'yes'", 'yes'),
    # strtol base 0: hexadecimal and octal; 08 is no octal, so strtod reads 8.0
    ('0x1F', 31), ('0X1f', 31), ('010', 8), ('08', 8.0), ('+5', 5), ('-0', 0),
    # strtod: every form it reads whole
    ('5.', 5.0), ('.5', 0.5), ('-1e-5', -1e-05), ('1.5E+3', 1500.0), ('0x1p3', 8.0),
    ('inf', math.inf), ('Infinity', math.inf), ('-.INF', -math.inf), ('+.inf', math.inf),
    # ERANGE: overflow, and an inexact subnormal, stay strings
    ('1e400', '1e400'), ('1e-310', '1e-310'), ('1e-400', '1e-400'),
    # beyond int64, strtol fails and strtod reads it
    ('9223372036854775808', 9.223372036854776e+18), ('9223372036854775807', 2 ** 63 - 1),
    # the eleven words each way; other spellings are strings
    ('y', True), ('ON', True), ('True', True), ('n', False), ('Off', False),
    ('FALSE', False), ('tRue', 'tRue'),
    # neither YAML 1.1 nor 1.2 rules: no null, no underscores, no 0b / 0o
    ('~', '~'), ('null', 'null'), ('1_000', '1_000'), ('0b101', '0b101'), ('0o17', '0o17'),
    ('2.5e', '2.5e'), ('+.nan', '+.nan'), ("'.inf'", '.inf'), ('"5"', '5'),
    # only !!str counts among tags
    ('!!str 5', '5'), ('!!str yes', 'yes'), ('!!float 5', 5), ('!!int 5.0', 5.0),
    # lists, each of one type
    ('[1, 2]', [1, 2]), ('[1e-5, 2.0]', [1e-05, 2.0]), ('[.inf, -.inf]', [math.inf, -math.inf]),
    ('[0x10, 010]', [16, 8]), ('[y, no]', [True, False]), ("[a, 'b']", ['a', 'b']),
    ('[!!str 1, a]', ['1', 'a']),
]
REJECTED = ['', '[1, 2.0]', "[1, '2']", '[yes, 1]']


def _same(a, b):
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return type(a) is type(b) and a == b


@pytest.mark.parametrize('text, expected', HAND_DERIVED)
def test_scalars_are_typed_as_rcl_types_them(text, expected):
    assert _same(ros_yaml.load(f'p: {text}')['p'], expected)


@pytest.mark.parametrize('text', ['.nan', '.NaN', 'nan', '-nan', 'NAN'])
def test_nan_forms(text):
    value = ros_yaml.load(f'p: {text}')['p']
    assert isinstance(value, float) and math.isnan(value)


@pytest.mark.parametrize('text', REJECTED)
def test_what_rcl_rejects_is_rejected_with_the_line(text):
    with pytest.raises(ConfigError, match='line 2'):
        ros_yaml.load(f'q: 1\np: {text}\n')


def test_a_file_in_exponent_form_loads(tmp_path):
    path = tmp_path / 'exponent.yaml'
    path.write_text(textwrap.dedent("""\
        plant_simulator:
          ros__parameters:
            integration_step: 1e-5
            disturbance:
              stiffness: 2.5E2
        controller:
          ros__parameters:
            pressure_max: .inf
    """))
    scenario = load_scenario(path)
    assert scenario.plant.integration_step == 1e-5
    assert scenario.plant.disturbance.stiffness == 250.0
    assert scenario.controller.pressure_max == math.inf


def test_an_integer_for_a_double_is_still_refused_in_files(tmp_path):
    path = tmp_path / 'int.yaml'
    path.write_text('controller:\n  ros__parameters:\n    c1: 25\n')
    with pytest.raises(ConfigError, match='controller.c1'):
        load_scenario(path)


def test_overrides_are_typed_like_ros_args():
    assert parse_override('plant_simulator.integration_step=1e-5')[2] == 1e-5
    assert parse_override('master_reference.feedforward=no')[2] is False
    assert parse_override("controller.mode='yes'")[2] == 'yes'


@pytest.mark.parametrize('value', ['yes', '1e-5', '08', '0x10', '', 'null', 'plain text',
                                   '.inf', 'Off'])
def test_written_strings_read_back_as_strings(value):
    assert ros_yaml.load(ros_yaml.dump({'p': value}))['p'] == value


def test_a_written_scenario_reads_back_the_same():
    scenario = load_scenario(None, ['controller.pressure_max=1e5',
                                    'plant_simulator.integration_step=1e-5'])
    again = ros_yaml.load(parameter_file_text(scenario))
    assert again['controller']['ros__parameters']['pressure_max'] == 1e5
    assert again['plant_simulator']['ros__parameters']['integration_step'] == 1e-5


# --- the real parser ------------------------------------------------------------------------

def _rcl_reads(tmp_path, texts):
    """Give the texts to rcl's parser; return {index: value} as a node declares them."""
    import rclpy
    path = tmp_path / 'forms.yaml'
    path.write_text('probe:\n  ros__parameters:\n' +
                    ''.join(f'    p{i}: {text}\n' for i, text in enumerate(texts)))
    context = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path)], context=context)
    try:
        node = rclpy.create_node('probe', context=context,
                                 automatically_declare_parameters_from_overrides=True)
        values = {i: node.get_parameter(f'p{i}').value for i in range(len(texts))}
        node.destroy_node()
        return values
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.ros
def test_the_loader_agrees_with_the_ros_2_parser(tmp_path):
    texts = [text for text, _ in HAND_DERIVED] + ['.nan', '.NaN', 'nan', '-nan']
    by_rcl = _rcl_reads(tmp_path, texts)
    ours = ros_yaml.load('probe:\n  ros__parameters:\n' +
                         ''.join(f'    p{i}: {t}\n' for i, t in enumerate(texts)))
    ours = ours['probe']['ros__parameters']
    for index, text in enumerate(texts):
        rcl = by_rcl[index]
        assert _same(ours[f'p{index}'], list(rcl) if isinstance(rcl, (list, tuple)) or
                     type(rcl).__name__ == 'array' else rcl), text


@pytest.mark.ros
@pytest.mark.parametrize('text', REJECTED)
def test_the_ros_2_parser_rejects_the_same(tmp_path, text):
    import rclpy
    path = tmp_path / 'bad.yaml'
    path.write_text(f'probe:\n  ros__parameters:\n    p: {text}\n')
    context = rclpy.Context()
    with pytest.raises(RuntimeError, match="Couldn't parse params file"):
        rclpy.init(args=['--ros-args', '--params-file', str(path)], context=context)
    rclpy.try_shutdown(context=context)
