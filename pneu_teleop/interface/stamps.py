"""Times as integer nanoseconds: ``builtin_interfaces/Time`` stamps, and seconds."""

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

NS_PER_S = 1_000_000_000


def to_ns(seconds: float) -> int:
    """
    Return seconds as integer nanoseconds (rounded).

    :param seconds: the time or duration (s)
    :returns: nanoseconds
    """
    return round(seconds * NS_PER_S)


def stamp_ns(stamp: 'Time') -> int:
    """
    Return a ``builtin_interfaces/Time`` as integer nanoseconds.

    :param stamp: the stamp
    :returns: nanoseconds
    """
    return stamp.sec * NS_PER_S + stamp.nanosec


def set_stamp(header: 'Header', nanoseconds: int) -> None:
    """
    Write integer nanoseconds into a header's stamp.

    :param header: a ``std_msgs/Header``
    :param nanoseconds: the time
    """
    header.stamp.sec, header.stamp.nanosec = divmod(int(nanoseconds), NS_PER_S)
