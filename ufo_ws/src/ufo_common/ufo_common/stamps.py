"""builtin_interfaces/Time messages of seconds (the ROS side of ufo_common.core.stamps)."""

from builtin_interfaces.msg import Time

from ufo_common.core.stamps import nanoseconds_to_fields, seconds_to_fields


def time_msg(seconds: float) -> Time:
    """The Time of ``seconds`` s, rounded to the nearest ns."""
    sec, nanosec = seconds_to_fields(seconds)
    return Time(sec=sec, nanosec=nanosec)


def time_msg_from_nanoseconds(nanoseconds: int) -> Time:
    """The Time of integer ``nanoseconds``."""
    sec, nanosec = nanoseconds_to_fields(nanoseconds)
    return Time(sec=sec, nanosec=nanosec)
