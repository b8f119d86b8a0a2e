"""ImuAligner: nearest-sample alignment on a grid that follows the modules' phases, drop
accounting, bounded memory."""

import numpy as np
import pytest

from ufo_estimation.core.aggregator import (ImuAligner, ImuAlignerError, ModuleSampleCounts,
                                            grid_offset, missing_sets_error,
                                            module_counts_from_pairs, module_counts_to_pairs)
from ufo_estimation.core.calibration import ModuleFaultError

from . import synthetic


def on_circle(values_s, period_s=0.01):
    """values_s wrapped to [-period_s / 2, period_s / 2): phases compared on their circle."""
    return np.mod(np.asarray(values_s) + 0.5 * period_s, period_s) - 0.5 * period_s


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
    # Phases 0, 3 and 6 ms: the grid sits at 3 ms, in the middle of the arc holding them, so
    # module 2 (-4 ms) gives each tick its next sample, 3 ms after it.
    # Tick 1.003 waits for module 2's stamp 1.006; ticks 0.013 .. 0.993 are complete.
    np.testing.assert_allclose([s.stamp_s for s in sets], 0.01 * np.arange(1, 100) + 0.003,
                               atol=1e-12)
    for aligned in sets:
        np.testing.assert_allclose(aligned.stamps, aligned.stamp_s + np.array([-0.003, 0.0, 0.003]),
                                   atol=1e-12)
        np.testing.assert_array_equal(aligned.gyro[:, 0], [0.0, 1.0, 2.0])
        np.testing.assert_array_equal(aligned.gyro[:, 1], aligned.stamps)
        assert aligned.accel.shape == (3, 3)
    assert aligner.emitted == 99
    assert aligner.pop_sets() == []
    assert sum(aligner.drop_counts.values()) == 0


@pytest.mark.parametrize('phases_ms, offset_ms', [
    ([0.0, 3.0, 6.0], 3.0),
    ([8.7, 2.6, 5.1, 9.9, 1.2, 0.4], 1.9),      # across the period's boundary: 8.7 .. 5.1
    ([9.0, 1.0], 0.0),
    ([4.0], 4.0),
])
def test_the_grid_offset_is_the_middle_of_the_shortest_arc_holding_the_phases(phases_ms,
                                                                              offset_ms):
    offset = grid_offset(np.array(phases_ms) * 1e-3, 0.01)
    assert on_circle(offset - offset_ms * 1e-3) == pytest.approx(0.0, abs=1e-12)
    assert 0.0 <= offset < 0.01


def test_modules_half_a_period_off_the_fixed_grid_lose_no_set_of_their_jittered_samples():
    """Phases around 5 ms, half a period off k * 10 ms, with 0.5 ms of stamp jitter: every tick
    of the K becomes a set, each of the K samples of every module is in one."""
    rng = np.random.default_rng(4)
    count, period = 2000, 0.01
    phases = np.array([0.0045, 0.0050, 0.0055, 0.0048, 0.0052])
    jitter = np.clip(rng.normal(0.0, 0.0005, (count, phases.size)), -0.0015, 0.0015)
    stamps = 1.7e9 + np.arange(count)[:, None] * period + phases + jitter
    # The test can fail: on the fixed grid these stamps fall on both sides of a tick's middle.
    remainder = np.mod(stamps - 1.7e9, period)
    assert np.mean(remainder < 0.005) > 0.2 and np.mean(remainder > 0.005) > 0.2
    aligner = ImuAligner(phases.size, period_s=period, tolerance_s=0.5 * period, max_age_s=1.0)
    sets = []
    for k in range(count):
        for module_id in rng.permutation(phases.size):
            aligner.add(module_id, stamps[k, module_id], [k, module_id, 0.0], [0.0, 0.0, 9.81])
        sets += aligner.pop_sets()
    # One more poll decides the K-th tick (no module has overtaken it before).
    for module_id in range(phases.size):
        aligner.add(module_id, stamps[-1, module_id] + period, [count, module_id, 0.0],
                    [0.0, 0.0, 9.81])
    sets += aligner.pop_sets()
    assert len(sets) == count
    np.testing.assert_array_equal(np.stack([s.gyro[:, 0] for s in sets]),
                                  np.arange(count)[:, None].repeat(phases.size, axis=1))
    assert sum(aligner.drop_counts.values()) == 0
    assert on_circle(aligner.next_tick_s - 1.7e9 - 0.005) == pytest.approx(0.0, abs=2e-4)


def test_the_sets_do_not_depend_on_how_the_module_streams_interleave():
    """The same samples in stamp order and as a host delivers them (each module's stream in
    order, up to 0.3 s behind the others in bursts): the same sets, sample for sample."""
    rng = np.random.default_rng(6)
    count, period = 1500, 0.01
    phases = np.array([0.0030, 0.0058, 0.0049, 0.0071])
    # Late readings of a loaded host: most on time, a few by up to 4 ms.
    lateness = rng.exponential(0.0007, (count, phases.size)).clip(max=0.004)
    stamps = 50.0 + np.arange(count)[:, None] * period + phases + lateness
    delivery = stamps + np.maximum.accumulate(
        rng.uniform(0.0, 0.3, (count, phases.size)) * (rng.random((count, phases.size)) < 0.02),
        axis=0)
    delivery = np.maximum.accumulate(delivery, axis=0)     # each stream stays in order

    def align(order):
        aligner = ImuAligner(phases.size, period_s=period, tolerance_s=0.5 * period,
                             max_age_s=1.0)
        sets = []
        for flat in order:
            k, module_id = divmod(int(flat), phases.size)
            assert aligner.add(module_id, stamps[k, module_id], [k, module_id, 0.0],
                               [0.0, 0.0, 9.81]) == 'accepted'
            sets += aligner.pop_sets()
        return sets
    in_stamp_order = align(np.argsort(stamps, axis=None, kind='stable'))
    as_delivered = align(np.argsort(delivery, axis=None, kind='stable'))
    assert len(in_stamp_order) == len(as_delivered) == count - 1
    np.testing.assert_array_equal(np.stack([s.stamps for s in as_delivered]),
                                  np.stack([s.stamps for s in in_stamp_order]))
    np.testing.assert_array_equal([s.stamp_s for s in as_delivered],
                                  [s.stamp_s for s in in_stamp_order])


def test_the_grid_glides_after_a_module_whose_phase_moves():
    """Module 1's phase steps from 1 ms to 6 ms (a restarted driver): the grid moves at most
    MAX_SHIFT_PER_TICK of a period a tick from 0.5 ms to the new middle, 8 ms (the arc 6 .. 10
    ms), and sets are lost only while it moves."""
    aligner = ImuAligner(2, period_s=0.01, tolerance_s=0.005, max_age_s=1.0)
    sets = []
    for k in range(600):
        aligner.add(*sample(0, 0.01 * k))
        aligner.add(*sample(1, 0.01 * k + (0.001 if k < 300 else 0.006)))
        sets += aligner.pop_sets()
    ticks = np.array([s.stamp_s for s in sets])
    steps = np.diff(ticks)
    assert np.all(steps >= 0.0095 - 1e-12) and np.all(steps <= 0.02 + 1e-12)
    assert on_circle(ticks[10] - 0.0005) == pytest.approx(0.0, abs=1e-9)
    assert on_circle(ticks[-1] - 0.008) == pytest.approx(0.0, abs=2e-4)
    assert len(sets) >= 590


def test_a_tick_missing_one_module_is_skipped_and_the_next_emitted():
    aligner = ImuAligner(2)
    for k in range(10):
        aligner.add(*sample(0, 0.01 * k))
        if k != 4:
            aligner.add(*sample(1, 0.01 * k + 0.001))
    # The grid sits between the phases 0 and 1 ms; tick 9 waits for module 0's next sample.
    ticks = [round((s.stamp_s - 0.0005) / 0.01, 6) for s in aligner.pop_sets()]
    assert ticks == [0, 1, 2, 3, 5, 6, 7, 8]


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
    # per module: the same drops less the unknown modules', and the newest accepted stamps
    counts = aligner.module_counts()
    assert [c.dropped for c in counts] == [{'non_finite': 3, 'duplicate': 2, 'stale': 0},
                                          {'non_finite': 0, 'duplicate': 0, 'stale': 2}]
    assert [c.accepted for c in counts] == [21, 20]
    assert [c.newest_stamp_s for c in counts] == [0.60, 0.19]
    assert [c.received for c in counts] == [26, 22]


def module_counts_of(seconds=3.0, nan=(), silent=(), sparse=(), stopped=()):
    """Counts of a 5-module window at 100 Hz: the modules ``nan`` NaN throughout, ``silent``
    sending nothing, ``sparse`` NaN in 9 samples of 10, ``stopped`` stopping after a third."""
    aligner = ImuAligner(5, period_s=0.01, tolerance_s=0.005, max_age_s=0.1)
    stamps = 1.0 + 0.01 * np.arange(int(round(seconds / 0.01)))
    for k, t in enumerate(stamps):
        for module_id in range(5):
            if module_id in silent or (module_id in stopped and k >= stamps.size // 3):
                continue
            bad = module_id in nan or (module_id in sparse and k % 10)
            aligner.add(module_id, t, [np.nan if bad else 0.0, 0.0, 0.0], [0.0, 0.0, 9.81])
    return aligner.module_counts()


def test_a_nan_and_a_silent_module_are_named_with_what_became_of_their_samples():
    counts = module_counts_of(nan=(2,), silent=(3,))
    assert [(c.accepted, c.received) for c in counts] == [(300, 300), (300, 300), (0, 300),
                                                          (0, 0), (300, 300)]
    assert counts[2].dropped['non_finite'] == 300 and counts[3].newest_stamp_s is None
    error = missing_sets_error(counts, ' (0 sets)')
    assert isinstance(error, ModuleFaultError) and error.module == 2
    assert str(error) == ('module 2: 0 of 300 samples usable (300 non-finite): no set can be '
                          'made without it; module 3: no sample received (a silent IMU or a '
                          'wrong topic module_3/imu?) (0 sets)')
    error = missing_sets_error(module_counts_of(silent=(0,)))
    assert error.module == 0 and str(error).startswith('module 0 (control module): no sample')


def test_mostly_dropped_and_stopped_modules_are_named_and_modules_alike_are_not():
    counts = module_counts_of(sparse=(1,), stopped=(4,))
    assert [(c.accepted, c.received) for c in counts] == [(300, 300), (30, 300), (300, 300),
                                                          (300, 300), (100, 100)]
    error = missing_sets_error(counts)
    assert error.module == 1
    first, second = str(error).split('; ')
    assert first == ("module 1: 30 of 300 samples usable (270 non-finite), far fewer than the "
                     "median module's 300: a set needs a sample of every module")
    assert second == ("module 4: 100 of 100 samples usable, far fewer than the median module's "
                      "300 (its newest sample is 2.0 s older than the others': it stopped?): a "
                      "set needs a sample of every module")
    # every module alike, or nothing received at all: the cause is not a module
    assert missing_sets_error(module_counts_of()) is None
    assert missing_sets_error(module_counts_of(silent=range(5))) is None
    everyone_nan = missing_sets_error(module_counts_of(nan=range(5)))
    assert everyone_nan.module == 0 and str(everyone_nan).count('no set can be made') == 5


def test_the_counts_go_through_key_value_pairs_and_a_window_is_their_difference():
    faults = {'nan': (2,), 'silent': (3,), 'sparse': (1,), 'stopped': (4,)}
    counts = module_counts_of(**faults)
    pairs = dict(module_counts_to_pairs(counts))
    assert pairs['module_2_dropped_non_finite'] == '300'
    assert pairs['module_3_newest_stamp'] == 'none' and pairs['module_0_newest_stamp'] == '3.99'
    assert module_counts_from_pairs({**pairs, 'sets_emitted': '0'}) == counts
    earlier = module_counts_from_pairs(dict(module_counts_to_pairs(
        module_counts_of(1.0, **faults))))
    window = [now.since(then) for now, then in zip(counts, earlier)]
    assert [(c.accepted, c.received) for c in window] == [(200, 200), (20, 200), (0, 200),
                                                          (0, 0), (67, 67)]
    # counts that went down: the aggregator restarted, its counts are the window's
    assert earlier[0].since(counts[0]) == earlier[0]
    with pytest.raises(ImuAlignerError, match='module_1_dropped_stale: missing'):
        module_counts_from_pairs({k: v for k, v in pairs.items() if k != 'module_1_dropped_stale'})
    with pytest.raises(ImuAlignerError, match="module_0_accepted: malformed value '-3'"):
        module_counts_from_pairs({**pairs, 'module_0_accepted': '-3'})
    assert ModuleSampleCounts(0, {'non_finite': 0, 'duplicate': 0, 'stale': 0}, None).received == 0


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
    # The grid follows the jittered phases' estimate, well within the jitter of the stamps.
    np.testing.assert_allclose([s.stamp_s for s in sets], recording.stamps[:len(sets)],
                               atol=0.001)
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
    ({'num_modules': 3, 'phase_window': 0}, 'phase_window'),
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
