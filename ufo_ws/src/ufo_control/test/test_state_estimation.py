"""Tests of the mocap tracker: line-fit velocity, staleness, dropped samples."""

import math

import numpy as np
import pytest

from ufo_control.core.state_estimation import MocapInputError, MocapTracker, NoMocapSampleError

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def feed_line(tracker, stamps, origin, velocity):
    for stamp in stamps:
        assert tracker.add(stamp, origin + velocity * stamp, IDENTITY)


def test_velocity_of_a_line_is_exact():
    rng = np.random.default_rng(2)
    stamps = np.cumsum(rng.uniform(0.8, 1.6, 20) / 75.0)    # 75 Hz with jitter
    origin, velocity = np.array([0.2, -0.4, 0.8]), np.array([0.5, -0.25, 0.1])
    tracker = MocapTracker(window=5)
    feed_line(tracker, stamps, origin, velocity)
    t_now = stamps[-1] + 0.2                                  # 200 ms latency
    position, estimated_velocity, age = tracker.estimate(t_now)
    np.testing.assert_allclose(estimated_velocity, velocity, rtol=1e-9)
    np.testing.assert_allclose(position, origin + velocity * stamps[-1], atol=1e-12)
    assert age == pytest.approx(0.2)


def test_latency_compensation_extrapolates_to_now():
    stamps = np.arange(10) / 75.0
    origin, velocity = np.array([0.0, 0.0, 0.5]), np.array([0.3, 0.0, -0.2])
    tracker = MocapTracker(window=4, latency_compensation=True)
    feed_line(tracker, stamps, origin, velocity)
    position, _, _ = tracker.estimate(stamps[-1] + 0.15)
    np.testing.assert_allclose(position, origin + velocity * (stamps[-1] + 0.15), atol=1e-12)


def test_fit_uses_only_the_window():
    tracker = MocapTracker(window=3)
    feed_line(tracker, np.arange(5) / 75.0, np.zeros(3), np.array([1.0, 0.0, 0.0]))
    # a kink: the last three samples lie on a line of slope -2
    kink = 4 / 75.0
    for n in range(1, 4):
        tracker.add(kink + n / 75.0, np.array([kink - 2.0 * n / 75.0, 0.0, 0.0]), IDENTITY)
    np.testing.assert_allclose(tracker.estimate(kink + 0.1)[1], [-2.0, 0.0, 0.0], rtol=1e-9)


def test_fit_does_not_span_a_dropout():
    tracker = MocapTracker(window=5, max_age_s=0.5)
    feed_line(tracker, np.arange(5) / 75.0, np.zeros(3), np.array([1.0, 0.0, 0.0]))
    tracker.add(2.0, np.array([0.0, 1.0, 0.0]), IDENTITY)       # after a 1.9 s gap
    np.testing.assert_array_equal(tracker.estimate(2.1)[1], 0.0)
    tracker.add(2.1, np.array([0.0, 1.05, 0.0]), IDENTITY)
    np.testing.assert_allclose(tracker.estimate(2.2)[1], [0.0, 0.5, 0.0], rtol=1e-9)


def test_stale():
    tracker = MocapTracker()
    assert tracker.is_stale(0.0, 0.5)
    with pytest.raises(NoMocapSampleError):
        tracker.estimate(0.0)
    tracker.add(1.0, np.zeros(3), IDENTITY)
    assert not tracker.is_stale(1.4, 0.5)
    assert tracker.is_stale(1.6, 0.5)
    assert tracker.estimate(1.6)[2] == pytest.approx(0.6)


def test_out_of_order_and_non_finite_samples_are_dropped_and_counted():
    tracker = MocapTracker(window=5)
    feed_line(tracker, [0.0, 0.1, 0.2], np.zeros(3), np.array([0.0, 0.0, 1.0]))
    assert not tracker.add(0.15, np.array([9.0, 9.0, 9.0]), IDENTITY)    # late delivery
    assert not tracker.add(0.2, np.array([9.0, 9.0, 9.0]), IDENTITY)     # duplicate stamp
    assert not tracker.add(0.3, np.array([math.nan, 0.0, 0.3]), IDENTITY)
    assert not tracker.add(0.3, np.array([0.0, 0.0, 0.3]), np.zeros(4))
    assert not tracker.add(math.inf, np.array([0.0, 0.0, 0.3]), IDENTITY)
    assert (tracker.dropped_out_of_order, tracker.dropped_non_finite) == (2, 3)
    position, velocity, _ = tracker.estimate(0.3)
    np.testing.assert_allclose(position, [0.0, 0.0, 0.2])
    np.testing.assert_allclose(velocity, [0.0, 0.0, 1.0])


def test_quaternion_is_normalised():
    tracker = MocapTracker()
    with pytest.raises(NoMocapSampleError):
        tracker.latest_quaternion()
    tracker.add(0.0, np.zeros(3), [0.0, 0.0, 2.0, 2.0])
    np.testing.assert_allclose(tracker.latest_quaternion(), [0.0, 0.0, 2 ** -0.5, 2 ** -0.5])


def test_argument_validation():
    with pytest.raises(MocapInputError, match='window'):
        MocapTracker(window=1)
    with pytest.raises(MocapInputError, match='max_age_s'):
        MocapTracker(max_age_s=0.0)
    tracker = MocapTracker()
    with pytest.raises(MocapInputError, match='position'):
        tracker.add(0.0, np.zeros(2), IDENTITY)
    with pytest.raises(MocapInputError, match='quaternion'):
        tracker.add(0.0, np.zeros(3), np.zeros(3))
