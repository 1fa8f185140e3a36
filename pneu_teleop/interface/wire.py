"""
Fast CDR encoding and decoding of the control messages (DESIGN section 3).

Built as rclpy message objects, a 21-point reference window costs about 0.1 ms to build and
as much to read (one Python object per point, per array, per duration), twice the rest of the
loop. The control messages always have the same layout (joint ``insertion``, an empty
``frame_id``, one value per array), so their CDR bytes are packed and unpacked with one
precomputed :class:`struct.Struct` per layout. Each layout is derived from one field list
(:class:`Field`): the alignment, the struct, where the values are and which fields must hold
which constants. The bytes are the standard little-endian XCDR1 serialisation (checked against
``rclpy.serialization`` in the tests), so every other subscriber sees ordinary messages. A
message of any other layout is decoded by rclpy (:func:`deserialize`, the slow path); one that
cannot be decoded gives ``None``.

Layouts are immutable and every encode builds its own value list, so a codec may be shared
between threads.
"""

from dataclasses import dataclass
import functools
import importlib
import struct
from typing import Any, Sequence, TYPE_CHECKING

from pneu_teleop.core.parameters import MAX_DELAY_STEPS
from pneu_teleop.interface.stamps import NS_PER_S
from pneu_teleop.interface.topics import JOINT

if TYPE_CHECKING:
    from trajectory_msgs.msg import JointTrajectory

ENCAPSULATION = b'\x00\x01\x00\x00'  # CDR, little endian
# a window has preview_steps + 1 points; a longer one is not a reference window
MAX_WINDOW_POINTS = MAX_DELAY_STEPS + 1
_SIZES = {'i': 4, 'I': 4, 'd': 8}
# a decoded window: (stamp ns, x1D, x2D, x3D) with one value per point
StampedWindow = tuple[int, Sequence[float], Sequence[float], Sequence[float]]


@dataclass(frozen=True)
class Field:
    """
    One CDR primitive: its struct code and, if every message has the same there, the value.

    :param code: ``i`` (int32), ``I`` (uint32), ``d`` (float64) or ``<n>s`` (n bytes)
    :param constant: the value every message of the layout has, or ``None`` for a value
    """

    code: str
    constant: object = None

    @property
    def size(self) -> int:
        """Return the alignment (and size) of a primitive, 1 for bytes."""
        return _SIZES.get(self.code, 1)


def _text(value):
    """Return the fields of a CDR string: uint32 length with the terminating zero, bytes."""
    encoded = value.encode() + b'\0'
    return [Field('I', len(encoded)), Field(f'{len(encoded)}s', encoded)]


HEADER = [Field('i'), Field('I')] + _text('')  # stamp sec, nanosec, empty frame_id
ONE_JOINT = [Field('I', 1)] + _text(JOINT)    # a name sequence of joint 'insertion'
ONE_DOUBLE = [Field('I', 1), Field('d')]      # a float64 sequence of one value


class Layout:
    """
    A fixed message layout, derived from its field list.

    :param fields: the primitives in CDR order
    """

    def __init__(self, fields):
        codes, offset = ['<'], 0
        for field in fields:
            padding = (-offset) % field.size
            if padding:
                codes.append(f'{padding}x')
            codes.append(field.code)
            offset += padding + (field.size if field.code in _SIZES else int(field.code[:-1]))
        self.struct = struct.Struct(''.join(codes))
        self.size = len(ENCAPSULATION) + self.struct.size
        self.values = tuple(i for i, f in enumerate(fields) if f.constant is None)
        self.constants = tuple((i, f.constant) for i, f in enumerate(fields)
                               if f.constant is not None)
        self.template = tuple(0 if f.constant is None else f.constant for f in fields)

    def pack(self, values: Sequence[object]) -> bytes:
        """
        Serialise a full list of field values.

        :param values: one per field, in order
        :returns: the CDR bytes
        """
        return ENCAPSULATION + self.struct.pack(*values)

    def unpack(self, data: bytes) -> tuple | None:
        """
        Return the fields of bytes of this layout, or ``None`` when they are not.

        :param data: CDR bytes (DDS may add trailing padding: longer is fine)
        :returns: the field tuple
        """
        if len(data) < self.size or data[:4] != ENCAPSULATION:
            return None
        return self.struct.unpack_from(data, 4)


class FixedCodec:
    """
    A message of one fixed layout: a header, then the values of :attr:`FIELDS`.

    Subclasses give :attr:`TYPE_NAME`, :attr:`FIELDS` (after the header) and
    :meth:`_from_message` (the values of a message of another layout, or ``None``).
    """

    TYPE_NAME = ''
    FIELDS = ()

    def __init__(self):
        self.layout = Layout(HEADER + list(self.FIELDS))
        self._positions = self.layout.values[2:]  # after the stamp's sec and nanosec

    def encode(self, stamp_ns: int, *values: float) -> bytes:
        """
        Serialise a message.

        :param stamp_ns: header stamp (ns)
        :param values: the message's values, in :attr:`FIELDS` order
        :returns: the CDR bytes, publishable as a serialized message of :attr:`TYPE_NAME`
        """
        fields = list(self.layout.template)
        fields[0], fields[1] = divmod(int(stamp_ns), NS_PER_S)
        for position, value in zip(self._positions, values):
            fields[position] = value
        return self.layout.pack(fields)

    def decode(self, data: bytes) -> tuple[int | float, ...] | None:
        """
        Deserialise a message.

        :param data: CDR bytes
        :returns: (stamp ns, values...) or ``None`` when it is not a well-formed message of
            the expected content
        """
        fields = self.layout.unpack(data)
        if fields is not None and all(fields[i] == value for i, value in self.layout.constants):
            return (fields[0] * NS_PER_S + fields[1],) + tuple(fields[i] for i in self._positions)
        message = deserialize(data, self.TYPE_NAME)
        values = None if message is None else self._from_message(message)
        if values is None:
            return None
        stamp = message.header.stamp
        return (stamp.sec * NS_PER_S + stamp.nanosec,) + tuple(values)


class StateCodec(FixedCodec):
    """``sensor_msgs/JointState`` of joint ``insertion``: (x1, x2, effort)."""

    TYPE_NAME = 'sensor_msgs/msg/JointState'
    FIELDS = ONE_JOINT + ONE_DOUBLE * 3  # position, velocity, effort

    @staticmethod
    def _from_message(message):
        # every array as long as the names (effort may be empty), as sensor_msgs defines
        joints = len(message.name) or len(message.position)
        if not joints or len(message.position) != joints or \
                len(message.velocity) != joints or len(message.effort) not in (0, joints):
            return None
        try:
            index = list(message.name).index(JOINT) if message.name else 0
        except ValueError:
            return None
        return (message.position[index], message.velocity[index],
                message.effort[index] if message.effort else 0.0)


class PressureCodec(FixedCodec):
    """``sensor_msgs/FluidPressure``: (fluid_pressure, variance)."""

    TYPE_NAME = 'sensor_msgs/msg/FluidPressure'
    FIELDS = [Field('d'), Field('d')]

    @staticmethod
    def _from_message(message):
        return message.fluid_pressure, message.variance


class WrenchCodec(FixedCodec):
    """``geometry_msgs/WrenchStamped``: (force x, y, z, torque x, y, z)."""

    TYPE_NAME = 'geometry_msgs/msg/WrenchStamped'
    FIELDS = [Field('d')] * 6

    @staticmethod
    def _from_message(message):
        force, torque = message.wrench.force, message.wrench.torque
        return force.x, force.y, force.z, torque.x, torque.y, torque.z


class Vector3Codec(FixedCodec):
    """``geometry_msgs/Vector3Stamped``: (x, y, z); the delay estimate's topic."""

    TYPE_NAME = 'geometry_msgs/msg/Vector3Stamped'
    FIELDS = [Field('d')] * 3

    @staticmethod
    def _from_message(message):
        vector = message.vector
        return vector.x, vector.y, vector.z


# one point of a window: positions, velocities, accelerations of one value, no effort,
# then time_from_start (sec, nanosec)
POINT = ONE_DOUBLE * 3 + [Field('I', 0), Field('i'), Field('I')]
_WINDOW_PREFIX = HEADER + ONE_JOINT
# where the points count starts: after the prefix, aligned as a uint32
_COUNT_OFFSET = Layout(_WINDOW_PREFIX + [Field('I')]).size - 4
# within a point's fields: x1D, x2D, x3D, time_from_start sec, nanosec
_X1, _X2, _X3, _SEC, _NANOSEC = (i for i, f in enumerate(POINT) if f.constant is None)
_POINT_CONSTANTS = tuple((i, f.constant) for i, f in enumerate(POINT) if f.constant is not None)


@functools.lru_cache(maxsize=8)
def window_layout(points: int) -> Layout:
    """
    Return the layout of a window of a number of points (a few are kept: the graph uses one).

    :param points: the points count
    :returns: a :class:`Layout`
    """
    return Layout(_WINDOW_PREFIX + [Field('I', points)] + POINT * points)


def _max_window_bytes():
    """
    Return the most bytes a window of ``MAX_WINDOW_POINTS`` points can take.

    The layout this side encodes grows by a fixed step per point; a sender may add one
    effort per point (16 bytes at most: count, padding, a double) and names and a frame id
    (1 KiB allowed).
    """
    per_point = window_layout(2).size - window_layout(1).size
    return window_layout(1).size + (MAX_WINDOW_POINTS - 1) * per_point + \
        MAX_WINDOW_POINTS * 16 + 1024


class WindowCodec:
    """
    Encode and decode reference windows (``trajectory_msgs/JointTrajectory``).

    :param points: points per window this side encodes (preview_steps + 1)
    :param period_ns: T in nanoseconds (``time_from_start = i T``)
    """

    def __init__(self, points, period_ns):
        self.points = points
        self.layout = window_layout(points)
        self._first = len(_WINDOW_PREFIX) + 1  # the first point's first field
        template = list(self.layout.template)
        offsets = [divmod(i * period_ns, NS_PER_S) for i in range(points)]
        template[self._first + _SEC::len(POINT)] = [sec for sec, _ in offsets]
        template[self._first + _NANOSEC::len(POINT)] = [nanosec for _, nanosec in offsets]
        self._template = tuple(template)

    def encode(self, stamp_ns: int, x1: Sequence[float], x2: Sequence[float],
               x3: Sequence[float]) -> bytes:
        """
        Serialise a window of :attr:`points` points.

        :param stamp_ns: the stamp of its first point (ns)
        :param x1: x1D per point
        :param x2: x2D per point
        :param x3: x3D per point
        :returns: the CDR bytes, publishable as a serialized ``JointTrajectory``
        """
        fields = list(self._template)
        fields[0], fields[1] = divmod(int(stamp_ns), NS_PER_S)
        first, step, end = self._first, len(POINT), self._first + len(POINT) * self.points
        fields[first + _X1:end:step] = x1
        fields[first + _X2:end:step] = x2
        fields[first + _X3:end:step] = x3
        return self.layout.pack(fields)

    def decode(self, data: bytes) -> StampedWindow | None:
        """
        Deserialise a window.

        :param data: CDR bytes of a ``JointTrajectory``
        :returns: (stamp ns, x1D, x2D, x3D) with one value per point, or ``None`` when it
            cannot be read as a window (no points, a point without a position, another joint,
            more bytes than ``MAX_WINDOW_BYTES``)
        """
        if len(data) > MAX_WINDOW_BYTES:
            return None  # longer than any window: refused unread (rclpy would take ms)
        fast = self._decode_fixed(data)
        return fast if fast is not None else self._decode_any(data)

    def _decode_fixed(self, data):
        if len(data) < _COUNT_OFFSET + 4 or data[:4] != ENCAPSULATION:
            return None
        count = int.from_bytes(data[_COUNT_OFFSET:_COUNT_OFFSET + 4], 'little')
        if not 0 < count <= MAX_WINDOW_POINTS:
            return None
        layout = self.layout if count == self.points else window_layout(count)
        fields = layout.unpack(data)
        if fields is None or not _prefix_matches(fields):
            return None
        first, step = self._first, len(POINT)
        points = fields[first:]
        for index, value in _POINT_CONSTANTS:
            if points[index::step].count(value) != count:
                return None
        return (fields[0] * NS_PER_S + fields[1], points[_X1::step], points[_X2::step],
                points[_X3::step])

    @staticmethod
    def _decode_any(data):
        message = deserialize(data, 'trajectory_msgs/msg/JointTrajectory')
        # not a JointTrajectory: the caller counts it as rejected
        return None if message is None else window_from_message(message)


MAX_WINDOW_BYTES = _max_window_bytes()


def _prefix_matches(fields):
    return all(fields[i] == value for i, value in window_layout(1).constants
               if i < len(_WINDOW_PREFIX))


def message_class(type_name: str) -> type:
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


def deserialize(data: bytes, type_name: str) -> Any:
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


def window_from_message(message: 'JointTrajectory') -> StampedWindow | None:
    """
    Read a reference window from a ``JointTrajectory`` message.

    :param message: the message
    :returns: (stamp ns, x1D, x2D, x3D) lists, or ``None`` when it is not a window of joint
        ``insertion`` (no points or more than ``MAX_WINDOW_POINTS``, a point without exactly
        one position, another joint); missing
        velocities and accelerations read as 0
    """
    names = list(message.joint_names)
    if (names and names != [JOINT]) or not 0 < len(message.points) <= MAX_WINDOW_POINTS:
        return None
    x1, x2, x3 = [], [], []
    for point in message.points:
        # one joint: one position, and one or no velocity and acceleration
        if len(point.positions) != 1 or len(point.velocities) > 1 or \
                len(point.accelerations) > 1:
            return None
        x1.append(point.positions[0])
        x2.append(point.velocities[0] if len(point.velocities) else 0.0)
        x3.append(point.accelerations[0] if len(point.accelerations) else 0.0)
    stamp = message.header.stamp
    return stamp.sec * NS_PER_S + stamp.nanosec, x1, x2, x3
