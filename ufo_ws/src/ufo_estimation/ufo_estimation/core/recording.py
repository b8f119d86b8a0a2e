"""The module IMU streams of a bag, checked and aligned into the calibration's
:class:`~ufo_estimation.core.calibration.Recording`.

The offline calibration (``calibrate_bag``) reads each module's stream from a bag and aligns
them here with the aggregator's own :class:`ImuAligner`, so an offline result sees the same sets
the imu_aggregator node would have sent the calibration node.

Units: s, rad/s, m/s^2 (specific force); each module's samples in its own frame.
"""

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ufo_common.core.arrays import freeze_array_fields

from .aggregator import ImuAligner
from .calibration import Recording


class RecordingError(ValueError):
    """A module stream is unusable (empty, non-finite, stamps not increasing, misshapen); the
    message names the module and the problem."""


@dataclass(frozen=True, eq=False)
class ModuleStream:
    """One module's IMU samples as recorded: stamps (K,) s, gyro (K, 3) rad/s, accel (K, 3)
    m/s^2, module frame. ``name`` (e.g. the topic) is what error messages call it."""
    name: str
    stamps: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray

    def __post_init__(self):
        freeze_array_fields(self)


def check_stream(stream: ModuleStream) -> None:
    """RecordingError naming ``stream.name`` if it has no sample, a shape mismatch, a non-finite
    value or a stamp that is not later than the one before (the message gives the sample index)."""
    stamps, gyro, accel = stream.stamps, stream.gyro, stream.accel
    if stamps.ndim != 1 or stamps.size == 0:
        raise RecordingError(f'{stream.name}: no samples')
    for key, values in (('gyro', gyro), ('accel', accel)):
        if values.shape != (stamps.size, 3):
            raise RecordingError(f'{stream.name}: {key} of shape {values.shape}, expected '
                                 f'({stamps.size}, 3)')
    for key, values in (('stamp', stamps), ('angular velocity', gyro),
                        ('linear acceleration', accel)):
        finite = np.isfinite(values.reshape(stamps.size, -1)).all(axis=1)
        if not finite.all():
            index = int(np.argmin(finite))
            raise RecordingError(f'{stream.name}: non-finite {key} in sample {index}')
    steps = np.diff(stamps)
    if np.any(steps <= 0.0):
        index = int(np.argmax(steps <= 0.0)) + 1
        verb = 'goes backwards' if steps[index - 1] < 0.0 else 'repeats'
        raise RecordingError(f'{stream.name}: stamp {verb} at sample {index} '
                             f'({stamps[index - 1]:.6f} s then {stamps[index]:.6f} s)')


def align_streams(streams: Sequence[ModuleStream], period_s: float = None) -> Recording:
    """Check each stream and align them into the sets of a :class:`Recording` with
    :class:`ImuAligner`: its stamps the ticks (on the aligner's grid, which follows the modules'
    sampling phases), its module_stamps each chosen sample's own stamp.

    streams: module 0 (control module) first, then 1..N. period_s: the tick, s; None = module
    0's sample period (the slope of its stamps against their sample numbers). The samples are
    offered to the aligner in stamp order, as they would arrive, so these are the sets the
    imu_aggregator node makes of the same samples: its grid follows the modules' sampling
    phases, and a tick becomes a set when every module has a sample within period_s / 2 of it,
    each sample in one set at most. RecordingError for a bad stream or when no set could be
    formed.
    """
    if len(streams) == 0:
        raise RecordingError('streams: no module stream given')
    for stream in streams:
        check_stream(stream)
    if period_s is None:
        steps = np.diff(streams[0].stamps)
        if steps.size == 0:
            raise RecordingError(f'{streams[0].name}: a single sample, no sample period')
        # The median step is off by the stamp jitter's round-off; a line through the stamps
        # against their sample numbers is exact to ~1e-8 s, so the grid does not drift
        # against the samples over minutes.
        numbers = np.r_[0.0, np.cumsum(np.maximum(np.round(steps / np.median(steps)), 1.0))]
        period_s = float(np.polyfit(numbers, streams[0].stamps, 1)[0])
    duration = max(s.stamps[-1] for s in streams) - min(s.stamps[0] for s in streams)
    aligner = ImuAligner(len(streams), period_s=period_s, tolerance_s=0.5 * period_s,
                         max_age_s=max(1.0, 20.0 * period_s),
                         max_pending_sets=int(duration / period_s) + 10)
    module_ids = np.concatenate([np.full(s.stamps.size, i) for i, s in enumerate(streams)])
    stamps = np.concatenate([s.stamps for s in streams])
    rows = np.concatenate([np.arange(s.stamps.size) for s in streams])
    for k in np.lexsort((module_ids, stamps)):
        stream = streams[module_ids[k]]
        aligner.add(int(module_ids[k]), float(stamps[k]), stream.gyro[rows[k]],
                    stream.accel[rows[k]])
    sets = aligner.pop_sets()
    if not sets:
        raise RecordingError('streams: no tick had a sample of every module within '
                             f'{0.5 * period_s:.4g} s; the streams do not overlap in time')
    return Recording.from_sets(sets)
