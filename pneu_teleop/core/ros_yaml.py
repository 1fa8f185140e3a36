"""
Parameter YAML typed as the ROS 2 parser types it (``rcl_yaml_param_parser``).

PyYAML follows YAML 1.1: it reads ``1e-5`` as a string and ``~`` as null. ``ros2 run ...
--params-file`` reads scalars with rcl's own rules (``get_value`` in rcl's ``parse.c``):

1. a quoted scalar, or one tagged ``!!str``, is a string;
2. ``y Y yes Yes YES true True TRUE on On ON`` is true, ``n N no No NO false False FALSE off
   Off OFF`` false;
3. what C ``strtol(s, &end, 0)`` reads whole without overflow is an integer (so ``0x1F`` is
   31 and ``010`` is 8);
4. what ``strtod`` reads whole without a range error is a double (``1e-5``, ``5.``,
   ``.inf``, ``nan``, ``0x1p3``; ``08`` is 8.0; ``1e400`` and ``1e-310`` are strings);
5. anything else is a string (``~``, ``null``, ``1_000``).

An empty plain value is an error, a sequence must hold scalars of one type (``[1, 2.0]`` is
an error), and other tags are ignored. ``test_config.py`` checks these rules against the real
parser through rclpy.
"""

import fractions
import math
import re
import sys

from pneu_teleop.core.errors import ConfigError
import yaml

TRUE_WORDS = frozenset('Y y yes Yes YES true True TRUE on On ON'.split())
FALSE_WORDS = frozenset('N n no No NO false False FALSE off Off OFF'.split())
STR_TAG = 'tag:yaml.org,2002:str'
PLAIN_TAG = '!pneu_teleop/untagged'
INT64_MIN, INT64_MAX = -2 ** 63, 2 ** 63 - 1

# strtol with base 0: hexadecimal, octal (a leading 0) or decimal
_INTEGER = re.compile(r'[+-]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)')
# strtod: decimal and hexadecimal floating point, infinity and NaN (C locale)
_DECIMAL = re.compile(r'[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?')
_HEXADECIMAL = re.compile(r'[+-]?0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)'
                          r'([pP][+-]?[0-9]+)?')
_SPECIAL = re.compile(r'[+-]?(inf|infinity|nan(\([0-9A-Za-z_]*\))?)', re.IGNORECASE)
_YAML_SPECIAL = re.compile(r'[+-]?\.(inf|Inf|INF)|\.(nan|NaN|NAN)')


def _integer(text):
    if not _INTEGER.fullmatch(text):
        return None
    body = text.lstrip('+-')
    if body[:2] in ('0x', '0X'):
        value = int(body, 16)
    elif len(body) > 1 and body[0] == '0':
        value = int(body, 8)
    else:
        value = int(body)
    value = -value if text.startswith('-') else value
    return value if INT64_MIN <= value <= INT64_MAX else None  # ERANGE: try strtod


def _double(text):
    if _YAML_SPECIAL.fullmatch(text):
        text = text.replace('.', '', 1)  # rcl hands '-.inf' to strtod as '-inf'
    if _SPECIAL.fullmatch(text):
        return float(text.partition('(')[0])
    if _HEXADECIMAL.fullmatch(text):
        exact = _hex_fraction(text)
        try:
            value = float.fromhex(text)
        except OverflowError:
            return None  # ERANGE
    elif _DECIMAL.fullmatch(text):
        exact = fractions.Fraction(text)
        value = float(text)
    else:
        return None
    return None if _range_error(value, exact) else value


def _hex_fraction(text):
    sign = -1 if text.startswith('-') else 1
    body = text.lstrip('+-')[2:]
    mantissa, _, exponent = body.replace('P', 'p').partition('p')
    whole, _, part = mantissa.partition('.')
    digits = int((whole + part) or '0', 16)
    power = int(exponent or 0) - 4 * len(part)
    scale = fractions.Fraction(2) ** power
    return sign * digits * scale


def _range_error(value, exact):
    """Tell whether glibc's strtod sets ERANGE: overflow, or an inexact tiny result."""
    if math.isinf(value):
        return True
    if abs(value) >= sys.float_info.min:
        return False
    return fractions.Fraction(value) != exact


def scalar_value(text: str, quoted: bool = False,
                 tag: str | None = None) -> bool | int | float | str:
    """
    Type one scalar as rcl's parameter parser does.

    :param text: the scalar as YAML read it
    :param quoted: single- or double-quoted in the file
    :param tag: its explicit or resolved tag (only ``!!str`` counts)
    :returns: a bool, int, float or str
    """
    if quoted or tag == STR_TAG:
        return text
    if text in TRUE_WORDS:
        return True
    if text in FALSE_WORDS:
        return False
    for reader in (_integer, _double):
        value = reader(text)
        if value is not None:
            return value
    return text


def ros_type_name(value: object) -> str:
    """
    Return the ROS 2 parameter type name of a value as read (for messages).

    :param value: a scalar or a list
    :returns: ``bool``, ``integer``, ``double``, ``string`` or ``array``
    """
    if isinstance(value, bool):
        return 'bool'
    if isinstance(value, int):
        return 'integer'
    if isinstance(value, float):
        return 'double'
    return 'array' if isinstance(value, list) else 'string'


def _scalar(node):
    quoted = node.style in ("'", '"')
    if not quoted and node.value == '' and node.tag != STR_TAG:
        raise ConfigError(f'line {node.start_mark.line + 1}: no value (the ROS 2 parser '
                          f"rejects an empty value; write '' for an empty string)")
    return scalar_value(node.value, quoted, node.tag)


def _sequence(node):
    values = []
    for item in node.value:
        if not isinstance(item, yaml.ScalarNode):
            raise ConfigError(f'line {item.start_mark.line + 1}: a parameter list holds '
                              f'scalars only')
        values.append(_scalar(item))
    kinds = {ros_type_name(value) for value in values}
    if len(kinds) > 1:
        raise ConfigError(f'line {node.start_mark.line + 1}: a list must hold one type '
                          f'(the ROS 2 parser rejects {" and ".join(sorted(kinds))} mixed)')
    return values


def _convert(node):
    if isinstance(node, yaml.MappingNode):
        return {_key(key): _convert(value) for key, value in node.value}
    if isinstance(node, yaml.SequenceNode):
        return _sequence(node)
    return _scalar(node)


def _key(node):
    if not isinstance(node, yaml.ScalarNode):
        raise ConfigError(f'line {node.start_mark.line + 1}: a key must be a name')
    return node.value


def load(text: str) -> object:
    """
    Read parameter YAML, typing every scalar as the ROS 2 parser does.

    :param text: the YAML text
    :returns: nested dicts and lists of bool, int, float and str (``None`` when empty)
    :raises ConfigError: YAML that is not valid, or that the ROS 2 parser rejects
    """
    try:
        node = yaml.compose(text, Loader=_Loader)
    except yaml.YAMLError as error:
        raise ConfigError(f'not valid YAML: {" ".join(str(error).split())}') from error
    return None if node is None else _convert(node)


class _Loader(yaml.SafeLoader):
    """Compose only: a scalar keeps its text and style; only an explicit tag is kept."""

    def resolve(self, kind: type, value: str | None, implicit: bool | tuple[bool, bool]) -> str:
        if kind is yaml.ScalarNode:
            return PLAIN_TAG
        return super().resolve(kind, value, implicit)


class _Dumper(yaml.SafeDumper):
    """Quote every string that the ROS 2 parser would read as another type."""


def _represent_str(dumper, value):
    as_read = scalar_value(value)
    plain = value != '' and isinstance(as_read, str) and as_read == value
    return dumper.represent_scalar(STR_TAG, value, style=None if plain else "'")


_Dumper.add_representer(str, _represent_str)


def dump(document: dict) -> str:
    """
    Write parameter YAML that the ROS 2 parser reads back with the same types.

    :param document: nested dicts and lists
    :returns: the YAML text
    """
    return yaml.dump(document, Dumper=_Dumper, sort_keys=False)
