"""
Foxglove parameters and services as ROS 2 values and schemas, for the live view's bridge.

A Foxglove parameter is named ``/<node>.<parameter>`` (as ``foxglove_bridge`` names them);
values convert between rcl ``ParameterValue`` and native Python; a service's Foxglove schema
is its ``ros2msg`` text with CDR payloads.
"""

import importlib

from foxglove import MessageSchema, Parameter, ParameterType as FoxgloveType, Schema, \
    ServiceSchema
from pneu_teleop.interface.topics import SERVICE_DEFINITIONS
from rcl_interfaces.msg import ParameterType, ParameterValue

SEPARATOR = '.'
_VALUE_FIELDS = {
    ParameterType.PARAMETER_BOOL: 'bool_value',
    ParameterType.PARAMETER_INTEGER: 'integer_value',
    ParameterType.PARAMETER_DOUBLE: 'double_value',
    ParameterType.PARAMETER_STRING: 'string_value',
    ParameterType.PARAMETER_BYTE_ARRAY: 'byte_array_value',
    ParameterType.PARAMETER_BOOL_ARRAY: 'bool_array_value',
    ParameterType.PARAMETER_INTEGER_ARRAY: 'integer_array_value',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array_value',
    ParameterType.PARAMETER_STRING_ARRAY: 'string_array_value',
}
_HINTS = {ParameterType.PARAMETER_DOUBLE: FoxgloveType.Float64,
          ParameterType.PARAMETER_DOUBLE_ARRAY: FoxgloveType.Float64Array,
          ParameterType.PARAMETER_BYTE_ARRAY: FoxgloveType.ByteArray}


def split_name(full_name):
    """
    Split a Foxglove parameter name into node and parameter.

    :param full_name: ``/controller.c1`` (node names hold no dots; parameters may)
    :returns: (``controller``, ``c1``)
    :raises ValueError: for a name without node
    """
    node, dot, name = full_name.lstrip('/').partition(SEPARATOR)
    if not (node and dot and name):
        raise ValueError(f'{full_name!r}: a parameter is named /<node>.<parameter>')
    return node, name


def to_foxglove(full_name, value):
    """
    Convert an rcl ParameterValue to a Foxglove parameter.

    :param full_name: ``/node.name``
    :param value: the :class:`rcl_interfaces.msg.ParameterValue`
    :returns: the :class:`foxglove.Parameter`, or ``None`` for an unset one
    """
    field = _VALUE_FIELDS.get(value.type)
    if field is None:
        return None
    native = getattr(value, field)
    if value.type == ParameterType.PARAMETER_BYTE_ARRAY:
        native = bytes(b[0] if isinstance(b, bytes) else b for b in native)
    elif not isinstance(native, (bool, int, float, str)):
        native = list(native)
    return Parameter(full_name, value=native, type=_HINTS.get(value.type))


def to_ros(value, kind):
    """
    Convert a native value to an rcl ParameterValue of the parameter's current type.

    A whole number for a double (a panel edits ``15`` for ``15.0``) becomes that double; any
    other mismatch keeps the value's own type, so the node rejects it with its reason.

    :param value: bool, int, float, str or a list of them
    :param kind: the parameter's current :class:`ParameterType` constant
    :returns: the :class:`rcl_interfaces.msg.ParameterValue`
    """
    if kind == ParameterType.PARAMETER_DOUBLE and isinstance(value, int) and \
            not isinstance(value, bool):
        value = float(value)
    elif kind == ParameterType.PARAMETER_DOUBLE_ARRAY and isinstance(value, list):
        value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                 for v in value]
    kind = _kind_of(value)
    result = ParameterValue(type=kind)
    setattr(result, _VALUE_FIELDS[kind], value)
    return result


def _kind_of(value):
    if isinstance(value, bool):
        return ParameterType.PARAMETER_BOOL
    if isinstance(value, int):
        return ParameterType.PARAMETER_INTEGER
    if isinstance(value, float):
        return ParameterType.PARAMETER_DOUBLE
    if isinstance(value, str):
        return ParameterType.PARAMETER_STRING
    if isinstance(value, bytes):
        return ParameterType.PARAMETER_BYTE_ARRAY
    kinds = {_kind_of(item) for item in value} or {ParameterType.PARAMETER_STRING}
    if kinds == {ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_DOUBLE}:
        kinds = {ParameterType.PARAMETER_DOUBLE}
    return {ParameterType.PARAMETER_BOOL: ParameterType.PARAMETER_BOOL_ARRAY,
            ParameterType.PARAMETER_INTEGER: ParameterType.PARAMETER_INTEGER_ARRAY,
            ParameterType.PARAMETER_DOUBLE: ParameterType.PARAMETER_DOUBLE_ARRAY}.get(
        kinds.pop() if len(kinds) == 1 else None, ParameterType.PARAMETER_STRING_ARRAY)


def service_class(type_name):
    """
    Import the Python class of a service type.

    :param type_name: ``package/srv/Name``
    :returns: the class
    """
    package, _, name = type_name.partition('/srv/')
    return getattr(importlib.import_module(f'{package}.srv'), name)


def service_schema(type_name):
    """
    Return the Foxglove schema of a service type (ros2msg text, CDR payloads).

    :param type_name: e.g. ``std_srvs/srv/Trigger``
    :returns: the :class:`foxglove.ServiceSchema`
    """
    request, response = SERVICE_DEFINITIONS[type_name]

    def part(suffix, text):
        return MessageSchema(encoding='cdr', schema=Schema(
            name=f'{type_name}_{suffix}', encoding='ros2msg', data=text.encode()))
    return ServiceSchema(name=type_name, request=part('Request', request),
                         response=part('Response', response))
