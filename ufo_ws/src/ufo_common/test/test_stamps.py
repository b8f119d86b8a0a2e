"""Tests of the stamp <-> seconds conversions (ufo_common.core.stamps, ufo_common.stamps)."""

from types import SimpleNamespace

from builtin_interfaces.msg import Time

from ufo_common.core.stamps import (message_time, nanoseconds_to_fields, seconds_to_fields,
                                    stamp_nanoseconds, stamp_seconds, to_seconds)
from ufo_common.stamps import time_msg, time_msg_from_nanoseconds


def test_seconds_round_to_the_nearest_nanosecond_with_nanosec_in_range():
    assert seconds_to_fields(1.5) == (1, 500_000_000)
    assert seconds_to_fields(2.0000000004) == (2, 0)
    assert seconds_to_fields(2.9999999996) == (3, 0)
    assert seconds_to_fields(-0.25) == (-1, 750_000_000)
    assert nanoseconds_to_fields(12_000_000_007) == (12, 7)


def test_a_message_and_any_object_with_the_fields_read_alike():
    msg = time_msg(1765.123456789)
    assert (msg.sec, msg.nanosec) == (1765, 123456789)
    duck = SimpleNamespace(sec=1765, nanosec=123456789)
    assert stamp_seconds(msg) == stamp_seconds(duck) == to_seconds(1765, 123456789)
    assert stamp_nanoseconds(msg) == 1_765_123_456_789
    assert time_msg_from_nanoseconds(1_765_123_456_789) == msg
    assert isinstance(msg, Time)


def test_message_time_is_what_a_node_reads_back():
    for seconds in (0.0, 0.01, 12.345678901234, 60.006666666666):
        msg = time_msg(seconds)
        assert message_time(seconds) == msg.sec + msg.nanosec * 1e-9
        assert abs(message_time(seconds) - seconds) <= 0.5e-9 + 1e-15 * seconds
