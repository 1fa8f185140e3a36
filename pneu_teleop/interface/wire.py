"""
Fast CDR encoding and decoding of the reference window (``trajectory_msgs/JointTrajectory``).

A 21-point window costs about 0.1 ms to build and as much to read as rclpy message objects
(one Python object per point, per array, per duration), twice the rest of the loop. The
window the master publishes always has the same layout (joint ``insertion``, one position,
velocity and acceleration per point, no effort), so its CDR bytes are packed and unpacked
with one precomputed :class:`struct.Struct`. The bytes are the standard little-endian XCDR1
serialisation (checked against ``rclpy.serialization`` in the tests), so every other
subscriber sees an ordinary message. A window of any other layout is decoded by rclpy.
"""

import importlib
import struct


from pneu_teleop.interface.stamps import NS_PER_S
from pneu_teleop.interface.topics import JOINT

_ENCAPSULATION = b'\x00\x01\x00\x00'  # CDR, little endian


class _Layout:
    """Build a struct format, tracking CDR alignment (relative to the payload start)."""

    def __init__(self):
        self.format = ['<']
        self.offset = 0

    def align(self, size):
        padding = (-self.offset) % size
        if padding:
            self.format.append(f'{padding}x')
            self.offset += padding

    def add(self, code, size, count=1):
        self.align(size)
        self.format.append(f'{count}{code}' if count != 1 else code)
        self.offset += size * count

    def raw(self, count):
        self.format.append(f'{count}s')
        self.offset += count

    def build(self):
        return struct.Struct(''.join(self.format))


def _window_struct(points):
    layout = _Layout()
    layout.add('i', 4)  # header.stamp.sec
    layout.add('I', 4)  # header.stamp.nanosec
    layout.add('I', 4)  # frame_id length (with its terminating zero)
    layout.raw(1)       # empty frame_id: '\0'
    layout.add('I', 4)  # joint_names count
    layout.add('I', 4)  # name length
    layout.raw(len(JOINT) + 1)
    layout.add('I', 4)  # points count
    for _ in range(points):
        for _array in range(3):  # positions, velocities, accelerations: one double each
            layout.add('I', 4)
            layout.add('d', 8)
        layout.add('I', 4)  # effort: empty
        layout.add('i', 4)  # time_from_start.sec
        layout.add('I', 4)  # time_from_start.nanosec
    return layout.build()


def _all(values, expected):
    return values.count(expected) == len(values)


class WindowCodec:
    """
    Encode and decode reference windows.

    :param points: points per window this side encodes (preview_steps + 1)
    :param period_ns: T in nanoseconds (``time_from_start = i T``)
    """

    # offset of the points count in a window of joint 'insertion' with an empty frame_id
    _COUNT_OFFSET = 4 + 36

    def __init__(self, points, period_ns):
        self.points = points
        self.struct = _window_struct(points)
        self._structs = {points: self.struct}
        self._name = JOINT.encode() + b'\0'
        self._offsets = [divmod(i * period_ns, NS_PER_S) for i in range(points)]
        self._values = [0] * (8 + 9 * points)

    def encode(self, stamp_ns, x1, x2, x3):
        """
        Serialise a window of :attr:`points` points.

        :param stamp_ns: the stamp of its first point (ns)
        :param x1: x1D per point
        :param x2: x2D per point
        :param x3: x3D per point
        :returns: the CDR bytes, publishable as a serialized ``JointTrajectory``
        """
        sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
        values = self._values
        values[0:8] = (sec, nanosec, 1, b'\0', 1, len(self._name), self._name, self.points)
        index = 8
        for i in range(self.points):
            offset_sec, offset_nanosec = self._offsets[i]
            values[index:index + 9] = (1, x1[i], 1, x2[i], 1, x3[i], 0, offset_sec,
                                       offset_nanosec)
            index += 9
        return _ENCAPSULATION + self.struct.pack(*values)

    def decode(self, data):
        """
        Deserialise a window.

        :param data: CDR bytes of a ``JointTrajectory``
        :returns: (stamp ns, x1D, x2D, x3D) with one value per point, or ``None`` when it
            cannot be read as a window (no points, a point without a position, another joint)
        """
        fast = self._decode_fixed(data)
        return fast if fast is not None else self._decode_any(data)

    def _decode_fixed(self, data):
        if len(data) < self._COUNT_OFFSET + 4 or data[:4] != _ENCAPSULATION:
            return None
        count = int.from_bytes(data[self._COUNT_OFFSET:self._COUNT_OFFSET + 4], 'little')
        if not 0 < count <= 100_000:
            return None
        layout = self._structs.get(count)
        if layout is None:
            layout = self._structs[count] = _window_struct(count)
        # DDS may deliver trailing alignment padding: a longer buffer is fine
        if len(data) < 4 + layout.size:
            return None
        fields = layout.unpack_from(data, 4)
        if fields[2] == 1 and fields[4] == 1 and fields[6] == self._name and \
                _all(fields[8::9], 1) and _all(fields[10::9], 1) and \
                _all(fields[12::9], 1) and _all(fields[14::9], 0):
            return (fields[0] * NS_PER_S + fields[1],
                    fields[9::9], fields[11::9], fields[13::9])
        return None

    @staticmethod
    def _decode_any(data):
        message = deserialize(data, 'trajectory_msgs/msg/JointTrajectory')
        # not a JointTrajectory: the caller counts it as rejected
        return None if message is None else window_from_message(message)


def message_class(type_name):
    """
    Import the Python class of a message type.

    :param type_name: ``package/msg/Name``
    :returns: the class
    :raises ValueError: when it is not of that form or not installed
    """
    package, _, name = type_name.partition('/msg/')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError) as error:
        raise ValueError(f'message type {type_name!r} is not installed') from error


def deserialize(data, type_name):
    """
    Decode CDR bytes of any layout with rclpy (imported here only: the slow path).

    :param data: the CDR bytes
    :param type_name: ``package/msg/Name``
    :returns: the message, or ``None`` when the bytes are not such a message
    """
    from rclpy.serialization import deserialize_message
    try:
        return deserialize_message(data, message_class(type_name))
    except (RuntimeError, ValueError, TypeError):
        return None


def window_from_message(message):
    """
    Read a reference window from a ``JointTrajectory`` message.

    :param message: the message
    :returns: (stamp ns, x1D, x2D, x3D) lists, or ``None`` when it is not a window of joint
        ``insertion`` (no points, a point without a position, another joint); missing
        velocities and accelerations read as 0
    """
    names = list(message.joint_names)
    if (names and names != [JOINT]) or not message.points:
        return None
    x1, x2, x3 = [], [], []
    for point in message.points:
        if len(point.positions) < 1:
            return None
        x1.append(point.positions[0])
        x2.append(point.velocities[0] if len(point.velocities) else 0.0)
        x3.append(point.accelerations[0] if len(point.accelerations) else 0.0)
    stamp = message.header.stamp
    return stamp.sec * NS_PER_S + stamp.nanosec, x1, x2, x3


def _header(layout):
    layout.add('i', 4)  # header.stamp.sec
    layout.add('I', 4)  # header.stamp.nanosec
    layout.add('I', 4)  # frame_id length (with its terminating zero)
    layout.raw(1)       # empty frame_id


class _FixedCodec:
    """
    A message of one fixed layout: a header with an empty frame_id, then doubles.

    Subclasses give the layout (:meth:`_layout`), the constant fields the decoder checks
    (``_constants``: {field index: value}), where the doubles are (``_doubles``), the message
    type (``TYPE_NAME``) and how to read the doubles from a message (:meth:`_from_message`).
    """

    TYPE_NAME = ''

    def __init__(self):
        self.struct = self._layout()
        self.size = len(_ENCAPSULATION) + self.struct.size
        self._template = [0] * len(self._fields())

    def _fields(self):
        return self.struct.unpack(bytes(self.struct.size))

    def encode(self, stamp_ns, *doubles):
        """
        Serialise a message.

        :param stamp_ns: header stamp (ns)
        :param doubles: the message's values, in layout order
        :returns: the CDR bytes, publishable as a serialized message of :attr:`TYPE_NAME`
        """
        sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
        values = self._template
        values[0], values[1] = sec, nanosec
        for index, (position, value) in enumerate(zip(self._doubles, doubles)):
            values[position] = value
        for position, value in self._constants.items():
            values[position] = value
        return _ENCAPSULATION + self.struct.pack(*values)

    def decode(self, data):
        """
        Deserialise a message.

        :param data: CDR bytes
        :returns: (stamp ns, doubles...) or ``None`` when it is not a well-formed message of
            the expected content
        """
        if len(data) >= self.size and data[:4] == _ENCAPSULATION:
            fields = self.struct.unpack_from(data, 4)
            if all(fields[i] == value for i, value in self._constants.items()):
                return (fields[0] * NS_PER_S + fields[1],) + \
                    tuple(fields[i] for i in self._doubles)
        message = deserialize(data, self.TYPE_NAME)
        doubles = None if message is None else self._from_message(message)
        if doubles is None:
            return None
        stamp = message.header.stamp
        return (stamp.sec * NS_PER_S + stamp.nanosec,) + tuple(doubles)


class StateCodec(_FixedCodec):
    """``sensor_msgs/JointState`` of joint ``insertion``: (x1, x2, effort)."""

    TYPE_NAME = 'sensor_msgs/msg/JointState'

    def _layout(self):
        layout = _Layout()
        _header(layout)
        layout.add('I', 4)  # name count
        layout.add('I', 4)  # name length
        layout.raw(len(JOINT) + 1)
        for _array in range(3):  # position, velocity, effort: one double each
            layout.add('I', 4)
            layout.add('d', 8)
        self._constants = {2: 1, 3: b'\0', 4: 1, 5: len(JOINT) + 1, 6: JOINT.encode() + b'\0',
                           7: 1, 9: 1, 11: 1}
        self._doubles = (8, 10, 12)
        return layout.build()

    @staticmethod
    def _from_message(message):
        try:
            index = list(message.name).index(JOINT) if message.name else 0
            return (message.position[index], message.velocity[index],
                    message.effort[index] if len(message.effort) > index else 0.0)
        except (ValueError, IndexError):
            return None


class PressureCodec(_FixedCodec):
    """``sensor_msgs/FluidPressure``: (fluid_pressure, variance)."""

    TYPE_NAME = 'sensor_msgs/msg/FluidPressure'

    def _layout(self):
        layout = _Layout()
        _header(layout)
        layout.add('d', 8)
        layout.add('d', 8)
        self._constants = {2: 1, 3: b'\0'}
        self._doubles = (4, 5)
        return layout.build()

    @staticmethod
    def _from_message(message):
        return message.fluid_pressure, message.variance


class WrenchCodec(_FixedCodec):
    """``geometry_msgs/WrenchStamped``: (force x, y, z, torque x, y, z)."""

    TYPE_NAME = 'geometry_msgs/msg/WrenchStamped'

    def _layout(self):
        layout = _Layout()
        _header(layout)
        layout.add('d', 8, 6)
        self._constants = {2: 1, 3: b'\0'}
        self._doubles = (4, 5, 6, 7, 8, 9)
        return layout.build()

    @staticmethod
    def _from_message(message):
        force, torque = message.wrench.force, message.wrench.torque
        return force.x, force.y, force.z, torque.x, torque.y, torque.z
