"""The player's timing core: due times under --rate, loops, /clock ticks, topic selection, QoS."""

import pytest

from ufo_common.core.playback import (CLOCK, LATCHED_DEPTH, MESSAGE, MIN_PASS_NS, NS_PER_S,
                                      STREAM_DEPTH, OfferedQos, Playback, PlaybackError,
                                      PlaybackQos,
                                      check_clock_hz, events, offered_qos_from_names,
                                      playback_qos, progress_text, select_topics)

START_NS = 5 * NS_PER_S
MESSAGES = [(START_NS, 'a'), (START_NS + NS_PER_S // 2, 'b'), (START_NS + 2 * NS_PER_S, 'c')]


def read_pass():
    return iter(MESSAGES)


@pytest.mark.parametrize('rate', [0.5, 1.0, 4.0])
def test_due_times_are_the_bag_offsets_divided_by_the_rate(rate):
    playback = Playback.of_bag(MESSAGES[0][0], MESSAGES[-1][0], rate)
    played = [event for event in events(read_pass, playback) if event.kind == MESSAGE]
    assert [event.item for event in played] == ['a', 'b', 'c']
    assert [event.due_s for event in played] == pytest.approx([0.0, 0.5 / rate, 2.0 / rate])
    assert playback.eta_s(0.5 / rate) == pytest.approx(1.5 / rate)


def test_a_start_offset_shifts_the_origin_and_must_lie_in_the_bag():
    playback = Playback.of_bag(START_NS, START_NS + 2 * NS_PER_S, 2.0, start_offset_s=0.5)
    assert playback.due_s(START_NS + 2 * NS_PER_S) == pytest.approx(0.75)
    for offset in (-1.0, 2.5, float('nan')):
        with pytest.raises(PlaybackError, match='--start-offset'):
            Playback.of_bag(START_NS, START_NS + 2 * NS_PER_S, start_offset_s=offset)


def test_a_loop_repeats_the_bag_one_pass_after_the_other():
    playback = Playback.of_bag(MESSAGES[0][0], MESSAGES[-1][0], 2.0, loop=True)
    stream = events(read_pass, playback)
    played = [next(stream) for _ in range(7)]
    assert [event.item for event in played] == ['a', 'b', 'c', 'a', 'b', 'c', 'a']
    assert [event.pass_index for event in played] == [0, 0, 0, 1, 1, 1, 2]
    # Pass 1's first message is due when pass 0's last was (2 s of bag at x2).
    assert [event.due_s for event in played] == pytest.approx([0, 0.25, 1, 1, 1.25, 2, 2])
    assert playback.bag_time_at(1.25) == (1, START_NS + NS_PER_S // 2)
    assert playback.eta_s(1.0) is None


def test_a_bag_of_one_instant_loops_with_a_pause():
    playback = Playback.of_bag(START_NS, START_NS, loop=True)
    stream = events(lambda: iter([(START_NS, 'x')]), playback)
    assert [next(stream).due_s for _ in range(3)] == pytest.approx(
        [0.0, MIN_PASS_NS / NS_PER_S, 2 * MIN_PASS_NS / NS_PER_S])


def test_clock_ticks_carry_the_bag_time_at_the_clock_rate_and_end_at_the_bag_end():
    playback = Playback.of_bag(MESSAGES[0][0], MESSAGES[-1][0], 2.0)
    played = list(events(read_pass, playback, clock_hz=4.0))
    clock = [event for event in played if event.kind == CLOCK]
    # Every 0.25 s of wall time = 0.5 s of bag at x2, up to the last message at 1 s wall.
    assert [event.due_s for event in clock] == pytest.approx([0, 0.25, 0.5, 0.75, 1.0, 1.0])
    assert [event.bag_time_ns for event in clock] == [
        START_NS + k * NS_PER_S // 2 for k in range(5)] + [MESSAGES[-1][0]]
    assert [event.due_s for event in played] == sorted(event.due_s for event in played)


@pytest.mark.parametrize('rate', [0, -1, 'abc', float('nan'), float('inf'), 1e6])
def test_a_bad_rate_is_refused_naming_the_option(rate):
    with pytest.raises(PlaybackError, match='--rate'):
        Playback.of_bag(0, NS_PER_S, rate)


@pytest.mark.parametrize('hz', [0, -5, 'x', float('nan'), 1e9])
def test_a_bad_clock_rate_is_refused(hz):
    with pytest.raises(PlaybackError, match='--clock'):
        check_clock_hz(hz)


def test_the_topics_filter_keeps_the_bag_order_and_names_an_unknown_topic():
    topics = ['/ufo/module_0/imu', '/ufo/module_1/imu', '/ufo/config_matrix']
    assert select_topics(topics, None) == topics
    assert select_topics(topics, ['/ufo/config_matrix', '/ufo/module_0/imu']) == [
        '/ufo/module_0/imu', '/ufo/config_matrix']
    with pytest.raises(PlaybackError, match=r'--topics: /ufo/imu is not in the bag \(its '
                                            r'topics: /ufo/module_0/imu, '):
        select_topics(topics, ['/ufo/module_0/imu', '/ufo/imu'])


def test_qos_follows_the_recorded_offers_else_reliable_and_latched_by_name():
    assert playback_qos('/ufo/imu', []) == PlaybackQos('reliable', 'volatile', STREAM_DEPTH)
    latched = playback_qos('/uav1/config_matrix', [])
    assert (latched.reliability, latched.durability, latched.depth) == (
        'reliable', 'transient_local', LATCHED_DEPTH)
    best_effort = playback_qos('/ufo/imu', [OfferedQos('best_effort', 'volatile', 5)] * 2)
    assert (best_effort.reliability, best_effort.depth) == ('best_effort', STREAM_DEPTH)
    kept = playback_qos('/ufo/flight_events', [OfferedQos('reliable', 'transient_local', 100)])
    assert (kept.durability, kept.depth) == ('transient_local', 100)
    mixed = playback_qos('/ufo/imu', [OfferedQos('best_effort', 'volatile', 5),
                                      OfferedQos('reliable', 'volatile', 5)])
    assert (mixed.reliability, mixed.durability) == ('reliable', 'volatile')
    assert offered_qos_from_names([('system_default', 'volatile', 1),
                                   ('reliable', 'transient_local', 1)]) == [
        OfferedQos('reliable', 'transient_local', 1)]


def test_progress_says_the_bag_time_the_total_and_the_eta():
    playback = Playback.of_bag(START_NS, START_NS + 10 * NS_PER_S, 2.0)
    text = progress_text(playback, 2.0, 42)
    assert 'bag time     4.0 / 10.0 s' in text and 'x2' in text and '42 messages' in text
    assert text.endswith('ETA 3.0 s')
