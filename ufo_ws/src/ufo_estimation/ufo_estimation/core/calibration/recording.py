"""Recording: the calibration's input, one frozen type for every path that makes one.

The calibration node builds it from the /ufo/imu_set messages of its window, the closed loop
(ufo_sim) and ``calibrate_bag`` (through ``core.recording.align_streams``) from the aggregator's
sets (:meth:`Recording.from_sets`).
"""

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from ufo_common.core.arrays import freeze_array_fields

from .errors import CalibrationInputError


@dataclass(frozen=True, eq=False)
class Recording:
    """K aligned sets of one sample per module IMU (read-only float arrays).

    stamps (K,) s: the sets' ticks (strictly increasing; gaps allowed). gyro (K, M, 3) rad/s
    angular rate and accel (K, M, 3) m/s^2 specific force (about +9.81 on the up axis at rest),
    module i (0 = control module, 1..N propelling) in its own frame. module_stamps (K, M) s: each
    sample's own stamp, strictly increasing per module (an aggregated set holds samples up to
    half a tick off its tick); None = ``stamps`` for every module. CalibrationInputError naming
    the array whose shape does not fit the others; the values are checked by the solve.
    """
    stamps: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    module_stamps: Optional[np.ndarray] = None

    def __post_init__(self):
        stamps = np.asarray(self.stamps, dtype=float)
        gyro = np.asarray(self.gyro, dtype=float)
        accel = np.asarray(self.accel, dtype=float)
        if stamps.ndim != 1:
            raise CalibrationInputError(f'stamps: expected shape (K,), got {stamps.shape}')
        if gyro.ndim != 3 or gyro.shape[0] != stamps.size or gyro.shape[2] != 3:
            raise CalibrationInputError(f'gyro: expected shape (K={stamps.size}, M, 3), '
                                        f'got {gyro.shape}')
        if accel.shape != gyro.shape:
            raise CalibrationInputError(f'accel: expected the shape of gyro {gyro.shape}, '
                                        f'got {accel.shape}')
        if self.module_stamps is None:
            module_stamps = np.repeat(stamps[:, None], gyro.shape[1], axis=1)
        else:
            module_stamps = np.asarray(self.module_stamps, dtype=float)
        if module_stamps.shape != gyro.shape[:2]:
            raise CalibrationInputError(f'module_stamps: expected shape {gyro.shape[:2]}, '
                                        f'got {module_stamps.shape}')
        for name, value in (('stamps', stamps), ('gyro', gyro), ('accel', accel),
                            ('module_stamps', module_stamps)):
            object.__setattr__(self, name, value)
        freeze_array_fields(self)

    @property
    def num_imus(self) -> int:
        """M, the module IMUs in every set (N + 1)."""
        return self.gyro.shape[1]

    @classmethod
    def from_sets(cls, sets: Sequence) -> 'Recording':
        """The recording of aggregated sets, oldest first: each with ``stamp_s`` (the tick, s),
        ``stamps`` (M,) s, ``gyro`` (M, 3) rad/s and ``accel`` (M, 3) m/s^2, as
        ``core.aggregator.ImuSetSample``. CalibrationInputError when there is none."""
        if len(sets) == 0:
            raise CalibrationInputError('sets: no IMU set')
        return cls(stamps=np.array([imu_set.stamp_s for imu_set in sets]),
                   gyro=np.stack([imu_set.gyro for imu_set in sets]),
                   accel=np.stack([imu_set.accel for imu_set in sets]),
                   module_stamps=np.stack([imu_set.stamps for imu_set in sets]))
