"""Time stamps <-> seconds, ROS-free: a builtin_interfaces/Time is read by its ``sec`` and
``nanosec`` fields (an rclpy message, a rosbags one, anything with the two), so the nodes, the
bag tools and the ROS-free closed loop convert exactly alike."""

from typing import Tuple

NANOSECONDS_PER_SECOND = 1_000_000_000


def to_seconds(sec: int, nanosec: int) -> float:
    """s of a stamp's fields (sec s, nanosec ns): sec + nanosec * 1e-9, as every node reads it."""
    return sec + nanosec * 1e-9


def stamp_seconds(stamp) -> float:
    """s of a builtin_interfaces/Time (any object with ``sec`` and ``nanosec``)."""
    return to_seconds(stamp.sec, stamp.nanosec)


def stamp_nanoseconds(stamp) -> int:
    """Integer ns of a builtin_interfaces/Time (exact: no float on the way)."""
    return stamp.sec * NANOSECONDS_PER_SECOND + stamp.nanosec


def nanoseconds_to_fields(nanoseconds: int) -> Tuple[int, int]:
    """(sec, nanosec) of integer ns, nanosec in [0, 1e9)."""
    return divmod(int(nanoseconds), NANOSECONDS_PER_SECOND)


def seconds_to_fields(seconds: float) -> Tuple[int, int]:
    """(sec, nanosec) of s, rounded to the nearest ns."""
    return nanoseconds_to_fields(int(round(seconds * 1e9)))


def message_time(seconds: float) -> float:
    """``seconds`` as a node reads it back from a stamp (rounded to ns, then
    sec + nanosec * 1e-9): the ROS-free closed loop computes on the values the graph's nodes do."""
    return to_seconds(*seconds_to_fields(seconds))
