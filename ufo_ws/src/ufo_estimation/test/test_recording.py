"""align_streams and check_stream (ufo_estimation.core.recording) on hand-made streams."""

import numpy as np
import pytest

from ufo_estimation.core.aggregator import ImuAligner
from ufo_estimation.core.recording import ModuleStream, RecordingError, align_streams, check_stream


def jittered_streams(rng, phases_s, count=6000, period_s=0.01, jitter_s=0.0005, start_s=12.3):
    """One stream per phase: stamps start + k period + phase + clipped Gaussian jitter; the
    gyro x axis carries the sample's own index so a test can see which sample a set took."""
    streams = []
    for module, phase in enumerate(phases_s):
        noise = np.clip(rng.normal(0.0, jitter_s, count), -3 * jitter_s, 3 * jitter_s)
        stamps = start_s + np.arange(count) * period_s + phase + noise
        gyro = np.column_stack([np.arange(count), np.zeros(count), np.full(count, module)])
        streams.append(ModuleStream(f'/ufo/module_{module}/imu', stamps, gyro,
                                    np.zeros((count, 3))))
    return streams


def test_modules_sampling_six_ms_apart_with_jittered_stamps_lose_no_set():
    rng = np.random.default_rng(1)
    # Phases across the grid's period boundary: on the unmoved grid 0.0051 would lose sets.
    phases = np.array([0.0087, 0.0026, 0.0051, 0.0099, 0.0012, 0.0004])
    recording = align_streams(jittered_streams(rng, phases))
    # The ticks follow module 0's sample period (their grid's offset follows the phases).
    ticks = np.round((recording.stamps - recording.stamps[0]) / 0.01)
    assert np.polyfit(ticks, recording.stamps, 1)[0] == pytest.approx(0.01, abs=1e-8)
    # Every tick but those at the two ends, where a module has not started or has stopped.
    assert recording.stamps.size >= 5998
    distance = np.abs(recording.module_stamps - recording.stamps[:, None])
    assert distance.max() <= 0.005
    assert np.all(np.diff(recording.module_stamps, axis=0) > 0.0)
    np.testing.assert_array_equal(recording.gyro[:, :, 2], np.arange(6)[None, :].repeat(
        recording.stamps.size, axis=0))
    # The same sample index for all modules in a set: each took its own nearest sample.
    assert np.ptp(recording.gyro[:, :, 0], axis=1).max() <= 1


def test_the_online_aligner_keeps_every_set_of_the_offline_alignment():
    """The same samples, once as the imu_aggregator node and the closed loop get them (poll by
    poll, modules in any order, the node's settings) and once through align_streams: the same
    sets, each of the same samples. Phases half a period off the grid k * 10 ms."""
    rng = np.random.default_rng(5)
    streams = jittered_streams(rng, [0.0042, 0.0049, 0.0055, 0.0061, 0.0047], count=2000,
                               start_s=1.7e9)
    offline = align_streams(streams)
    aligner = ImuAligner(len(streams), period_s=0.01, tolerance_s=0.005, max_age_s=10.0)
    online = []
    for k in range(2000):
        for module in rng.permutation(len(streams)):
            aligner.add(module, streams[module].stamps[k], streams[module].gyro[k],
                        streams[module].accel[k])
        online += aligner.pop_sets()
    # All but the last tick, which no module has overtaken.
    assert offline.stamps.size == len(online) == 1999
    np.testing.assert_array_equal(np.stack([s.gyro for s in online]), offline.gyro)
    np.testing.assert_array_equal(np.stack([s.stamps for s in online]), offline.module_stamps)


def test_a_lost_sample_costs_one_set_and_no_sample_is_used_twice():
    rng = np.random.default_rng(2)
    streams = jittered_streams(rng, np.zeros(5), count=500, jitter_s=0.0)
    keep = np.ones(500, dtype=bool)
    keep[200] = False
    streams[3] = ModuleStream(streams[3].name, streams[3].stamps[keep], streams[3].gyro[keep],
                              streams[3].accel[keep])
    recording = align_streams(streams)
    assert recording.stamps.size == 499
    assert np.all(np.diff(recording.module_stamps, axis=0) > 0.0)


@pytest.mark.parametrize('key, index, value, message', [
    ('stamps', 7, 0.05, 'stamp goes backwards at sample 7'),
    ('stamps', 7, 0.06, 'stamp repeats at sample 7'),
    ('gyro', (9, 1), np.inf, 'non-finite angular velocity in sample 9'),
    ('accel', (4, 2), np.nan, 'non-finite linear acceleration in sample 4'),
])
def test_bad_streams_are_named_with_the_sample(key, index, value, message):
    arrays = {'stamps': np.arange(20) * 0.01, 'gyro': np.zeros((20, 3)),
              'accel': np.zeros((20, 3))}
    arrays[key][index] = value
    with pytest.raises(RecordingError, match=f'/ufo/module_2/imu: {message}'):
        check_stream(ModuleStream('/ufo/module_2/imu', **arrays))


def test_empty_or_disjoint_streams_are_refused():
    with pytest.raises(RecordingError, match='no samples'):
        check_stream(ModuleStream('m', np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))))
    first = ModuleStream('a', np.arange(100) * 0.01, np.zeros((100, 3)), np.zeros((100, 3)))
    later = ModuleStream('b', 50.0 + np.arange(100) * 0.01, np.zeros((100, 3)),
                         np.zeros((100, 3)))
    with pytest.raises(RecordingError, match='do not overlap'):
        align_streams([first, later])
