"""ImuAligner: nearest-sample alignment on the tick grid, drop accounting, bounded memory."""

import numpy as np
import pytest

from ufo_estimation.core.aggregator import ImuAligner, ImuAlignerError

from . import synthetic


def sample(module_id, stamp):
    """A sample whose values encode where it came from: gyro = [id, stamp, 0]."""
    return module_id, stamp, [float(module_id), stamp, 0.0], [0.0, 0.0, 9.81]


def test_sets_hold_each_modules_nearest_sample_within_tolerance():
    offsets = np.array([0.0, 0.003, -0.004])
    aligner = ImuAligner(3, period_s=0.01, tolerance_s=0.005)
    for k in range(1, 101):
        for module_id in (2, 0, 1):
            assert aligner.add(*sample(module_id, 0.01 * k + offsets[module_id])) == 'accepted'
    sets = aligner.pop_sets()
    # Tick 100 waits for module 2's stamp 0.996 to be overtaken; ticks 1..99 are complete.
    assert [round(s.stamp_s / 0.01) for s in sets] == list(range(1, 100))
    for aligned in sets:
        np.testing.assert_allclose(aligned.stamps, aligned.stamp_s + offsets, atol=1e-12)
        np.testing.assert_array_equal(aligned.gyro[:, 0], [0.0, 1.0, 2.0])
        np.testing.assert_array_equal(aligned.gyro[:, 1], aligned.stamps)
        assert aligned.accel.shape == (3, 3)
    assert aligner.emitted == 99
    assert aligner.pop_sets() == []
    assert sum(aligner.drop_counts.values()) == 0


def test_a_tick_missing_one_module_is_skipped_and_the_next_emitted():
    aligner = ImuAligner(2)
    for k in range(10):
        aligner.add(*sample(0, 0.01 * k))
        if k != 4:
            aligner.add(*sample(1, 0.01 * k + 0.001))
    ticks = [round(s.stamp_s / 0.01) for s in aligner.pop_sets()]
    assert ticks == [0, 1, 2, 3, 5, 6, 7, 8, 9]


def test_every_drop_reason_is_returned_and_counted():
    aligner = ImuAligner(2, period_s=0.01, tolerance_s=0.005, max_age_s=0.1)
    for k in range(20):
        aligner.add(*sample(0, 0.01 * k))
        aligner.add(*sample(1, 0.01 * k))
    assert aligner.emitted == 20
    results = [
        aligner.add(*sample(2, 0.5)),                                   # unknown_module
        aligner.add(*sample(-1, 0.5)),                                  # unknown_module
        aligner.add(0, 0.2, [np.nan, 0.0, 0.0], [0.0, 0.0, 9.81]),      # non_finite
        aligner.add(0, 0.2, [0.0, 0.0, 0.0], [0.0, np.inf, 9.81]),      # non_finite
        aligner.add(*sample(0, np.nan)),                                # non_finite
        aligner.add(*sample(0, 0.19)),                                  # duplicate: same stamp
        aligner.add(*sample(0, 0.10)),                                  # duplicate: older
        # stale: after module 1's last stamp, but too far from tick 0.20, the next undecided
        aligner.add(*sample(1, 0.193)),
    ]
    assert aligner.add(*sample(0, 0.60)) == 'accepted'
    results.append(aligner.add(*sample(1, 0.45)))                      # stale: 0.15 s behind
    assert results == ['unknown_module', 'unknown_module', 'non_finite', 'non_finite',
                       'non_finite', 'duplicate', 'duplicate', 'stale', 'stale']
    assert aligner.drop_counts == {'non_finite': 3, 'duplicate': 2, 'stale': 2,
                                   'unknown_module': 2}
    assert aligner.emitted == 20


def test_memory_stays_bounded_while_a_module_is_silent_and_sets_go_unread():
    aligner = ImuAligner(3, max_age_s=0.1)
    for k in range(5000):
        aligner.add(*sample(0, 0.01 * k))
        aligner.add(*sample(1, 0.01 * k))
    assert aligner.emitted == 0
    assert aligner.buffered_samples <= 2 * 11
    unread = ImuAligner(2, max_pending_sets=10)
    for k in range(100):
        unread.add(*sample(0, 0.01 * k))
        unread.add(*sample(1, 0.01 * k))
    assert unread.emitted == 100
    assert unread.discarded_sets == 90
    assert [round(s.stamp_s / 0.01) for s in unread.pop_sets()] == list(range(90, 100))


def test_recording_through_the_aligner_reproduces_every_sample():
    platform = synthetic.random_platform(np.random.default_rng(1), 4)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(2), duration_s=5.0)
    rng = np.random.default_rng(3)
    jitter = rng.uniform(-0.002, 0.002, recording.gyro.shape[:2])
    aligner = ImuAligner(5)
    sets = []
    for k, stamp in enumerate(recording.stamps):
        for module_id in rng.permutation(5):
            aligner.add(module_id, stamp + jitter[k, module_id], recording.gyro[k, module_id],
                        recording.accel[k, module_id])
        sets += aligner.pop_sets()
    assert len(sets) >= recording.stamps.size - 1
    np.testing.assert_allclose([s.stamp_s for s in sets], recording.stamps[:len(sets)],
                               atol=1e-12)
    np.testing.assert_array_equal(np.stack([s.gyro for s in sets]),
                                  recording.gyro[:len(sets)])
    np.testing.assert_array_equal(np.stack([s.accel for s in sets]),
                                  recording.accel[:len(sets)])


@pytest.mark.parametrize('kwargs, message', [
    ({'num_modules': 0}, 'num_modules'),
    ({'num_modules': 3, 'period_s': 0.0}, 'period_s'),
    ({'num_modules': 3, 'tolerance_s': 0.006}, 'tolerance_s'),
    ({'num_modules': 3, 'max_age_s': 0.005}, 'max_age_s'),
    ({'num_modules': 3, 'max_pending_sets': 0}, 'max_pending_sets'),
])
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(ImuAlignerError, match=message):
        ImuAligner(**kwargs)


def test_malformed_samples_raise_naming_the_argument():
    aligner = ImuAligner(2)
    with pytest.raises(ImuAlignerError, match='gyro'):
        aligner.add(0, 0.0, [0.0, 0.0], [0.0, 0.0, 9.81])
    with pytest.raises(ImuAlignerError, match='accel'):
        aligner.add(0, 0.0, [0.0, 0.0, 0.0], np.zeros((3, 1)))
