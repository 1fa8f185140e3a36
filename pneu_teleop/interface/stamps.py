"""Times as integer nanoseconds: ``builtin_interfaces/Time`` stamps, and seconds."""

NS_PER_S = 1_000_000_000


def to_ns(seconds: float) -> int:
    """
    Return seconds as integer nanoseconds (rounded).

    :param seconds: the time or duration (s)
    :returns: nanoseconds
    """
    return round(seconds * NS_PER_S)


def stamp_ns(stamp):
    """
    Return a ``builtin_interfaces/Time`` as integer nanoseconds.

    :param stamp: the stamp
    :returns: nanoseconds
    """
    return stamp.sec * NS_PER_S + stamp.nanosec


def set_stamp(header, nanoseconds):
    """
    Write integer nanoseconds into a header's stamp.

    :param header: a ``std_msgs/Header``
    :param nanoseconds: the time
    """
    header.stamp.sec, header.stamp.nanosec = divmod(int(nanoseconds), NS_PER_S)
