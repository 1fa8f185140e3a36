"""
Resolve Foxglove message paths against ``ros2msg`` schema text, as the app does.

A path is ``/topic.field[0].sub{key=="x"}.value``: the topic (names hold no dots), then
fields, indices (``[0]``, ``[:]``) and filters (``{field==value}``). A schema is the text a
channel advertises (or a bag carries): the root definition, then ``===`` separators and
``MSG: pkg/msg/Name`` headers for every nested type.
"""

import re

PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
              'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}
BUILTINS = {'time': 'builtin_interfaces/msg/Time', 'duration': 'builtin_interfaces/msg/Duration'}
_TOKEN = re.compile(r'\.(\w+)|\[(\d+|:|\d*:\d*)\]|\{(\w+)==([^}]+)\}')


def parse_schema(root_type, text):
    """
    Parse a ros2msg schema into its types' fields.

    :param root_type: e.g. ``sensor_msgs/msg/JointState``
    :param text: the schema text
    :returns: {type name: {field: (type, is_array)}}
    """
    types = {}
    current, package = root_type, root_type.split('/')[0]
    types[current] = {}
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        if line.startswith('==='):
            continue
        if line.startswith('MSG:'):
            current = _full(line.split()[1], package)
            package = current.split('/')[0]
            types[current] = {}
            continue
        kind, name = line.split()[:2]
        if '=' in name or '=' in kind:
            continue  # a constant
        array = '[' in kind
        base = re.sub(r'\[.*\]', '', kind).split('<=')[0]
        if base not in PRIMITIVES:
            base = BUILTINS.get(base, _full(base, package))
        types[current][name] = (base, array)
    return types


def _full(name, package):
    if name == 'Header':
        return 'std_msgs/msg/Header'
    parts = name.split('/')
    if len(parts) == 1:
        return f'{package}/msg/{name}'
    if len(parts) == 2:
        return f'{parts[0]}/msg/{parts[1]}'
    return name


def resolve(path, schemas):
    """
    Resolve a message path.

    :param path: e.g. ``/slave/joint_states.position[0]``
    :param schemas: {topic: (type name, {type: fields})}
    :returns: the leaf's type (a primitive name, or a message type)
    :raises KeyError: naming the part that does not resolve
    """
    topic, dot, rest = path.partition('.')
    if topic not in schemas:
        raise KeyError(f'{path}: no topic {topic}')
    kind, types = schemas[topic]
    array = False
    position = len(topic)
    rest = dot + rest
    while rest:
        match = _TOKEN.match(rest)
        if match is None:
            raise KeyError(f'{path}: cannot read {rest!r}')
        field, index, filter_field, _ = match.groups()
        if field is not None:
            if array:
                raise KeyError(f'{path}: .{field} of an array (index it first)')
            fields = types.get(kind)
            if fields is None or field not in fields:
                raise KeyError(f'{path}: {kind} has no field {field!r}')
            kind, array = fields[field]
        elif index is not None:
            if not array:
                raise KeyError(f'{path}: [{index}] of a non-array')
            array = False
        else:
            if array:
                raise KeyError(f'{path}: a filter applies to an element')
            if filter_field not in types.get(kind, {}):
                raise KeyError(f'{path}: filter on {filter_field!r}, not a field of {kind}')
        position += match.end()
        rest = rest[match.end():]
    return kind
