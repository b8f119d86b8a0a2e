"""CalibrationOptions: the settings of solve_calibration (filters, grid, gaps, which of our
extensions over the paper's equations are on)."""

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .errors import CalibrationInputError


@dataclass(frozen=True)
class CalibrationOptions:
    """Settings of :func:`solve_calibration`.

    gyro_lowpass_hz: cutoff of the zero-phase Butterworth low-pass on the gyros (paper: 4 Hz).
    accel_lowpass_hz: cutoff for the accelerometers and the regressor of eqn.imualgorithm;
        None = gyro_lowpass_hz, so both sides of that equation see the same filter.
    filter_order: Butterworth order (applied forward and backward, so the attenuation doubles).
    sample_rate_hz: rate of the uniform grid the samples are interpolated onto; None = the
        inverse of the median stamp spacing.
    min_excitation_rad_s: the RMS body rate each body axis must reach, rad/s.
    estimate_biases: solve for constant gyro/accel bias differences (our extension).
    estimate_scale_factors: solve for each accelerometer's per-axis scale-factor error jointly
        with the positions and biases (our extension).
    scale_factor_sigma: prior 1-sigma of those scale-factor errors, fraction; it pins the one
        direction the data cannot see (a common isotropic scale, which looks like a scaled
        geometry) and steadies the weakly seen ones.
    estimate_time_offsets: estimate each module's time offset to module 0 from the gyros and
        shift its stamps before resampling (our extension).
    estimate_rate_scale: estimate the scale error of the averaged gyro rate w_bar (a symmetric
        3 x 3 in body axes: the modules' mean gyro scale errors) jointly with the positions, one
        Gauss-Newton step (our extension; needs estimate_scale_factors).
    :meth:`paper` gives all extensions off: the paper's plain equations.
    min_samples: fewest samples accepted (the paper used more than 200 per IMU), both as
        recorded and as kept for the least squares (on the uniform grid, after splitting at
        gaps and trimming the filter transients).
    max_gap_s: longest gap between consecutive stamps that is interpolated over, s; a longer
        gap splits the recording into segments that are processed separately.
    min_accel_noise_std: the least white noise per sample assumed for an accelerometer, m/s^2,
        when its noise floor is estimated from the data (see :func:`accel_noise_floors`): a
        noise-free (simulated) recording would otherwise have a floor of zero. 0.002 m/s^2 is
        about the quantisation of a 16-bit +-16 g accelerometer (0.0048 m/s^2 / sqrt(12)).
    """
    gyro_lowpass_hz: float = 4.0
    accel_lowpass_hz: Optional[float] = None
    filter_order: int = 2
    sample_rate_hz: Optional[float] = None
    min_excitation_rad_s: float = 0.3
    estimate_biases: bool = True
    min_samples: int = 200
    max_gap_s: float = 0.1
    estimate_scale_factors: bool = True
    scale_factor_sigma: float = 0.02
    estimate_time_offsets: bool = True
    estimate_rate_scale: bool = True
    min_accel_noise_std: float = 0.002

    @classmethod
    def paper(cls, **overrides) -> 'CalibrationOptions':
        """The paper's plain equations: no bias, scale-factor or time-offset terms."""
        return cls(**{'estimate_biases': False, 'estimate_scale_factors': False,
                      'estimate_time_offsets': False, 'estimate_rate_scale': False, **overrides})

    def __post_init__(self):
        for name in ('gyro_lowpass_hz', 'accel_lowpass_hz', 'sample_rate_hz',
                     'min_excitation_rad_s', 'max_gap_s', 'scale_factor_sigma',
                     'min_accel_noise_std'):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0.0):
                raise CalibrationInputError(f'options.{name}: must be a positive number, '
                                            f'got {value!r}')
        for name in ('filter_order', 'min_samples'):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise CalibrationInputError(f'options.{name}: must be a positive integer, '
                                            f'got {value!r}')
