"""The fit of the rigid-body model: each module's accelerometer residual of eqn.imualgorithm
against the noise floor estimated from the recording, and the verdict on it (check_fit)."""

import numpy as np
from scipy.signal import sosfiltfilt

from .errors import PoorFitError, module_name
from .result import CalibrationResult


def accel_noise_floors(accel: np.ndarray, accel_sos: np.ndarray,
                       min_noise_std: float) -> np.ndarray:
    """(M,) m/s^2: the RMS residual of eqn.imualgorithm that white accelerometer noise alone
    leaves for each module, estimated from the recording itself.

    accel (K, M, 3) m/s^2 as recorded; accel_sos the low-pass the residual passes. Each module's
    white noise sigma_i (m/s^2 per sample) comes from its third differences, whose variance is
    20 sigma^2 for white noise while 0.05-3 Hz hand motion sampled at 100 Hz adds under 1e-4 of
    it (robust: 1.4826 x their median absolute value); at least ``min_noise_std``. From the
    data rather than a configured figure because the node and the tool do not know the IMUs,
    and the estimate takes in every white error of the readings (sampling jitter too). The
    floor: the filter passes a fraction sum h^2 of white noise's variance (h its impulse
    response), and the residual of module i is its noise minus the mean over the M modules:
    variance sigma_i^2 (1 - 2/M) + mean_j sigma_j^2 / M per axis. (The gyros' noise enters W
    through w_bar, averaged over M gyros: about a tenth of this for MPU9250-class gyros on
    0.2 m arms, left out.)
    """
    num_imus = accel.shape[1]
    third = np.diff(accel, n=3, axis=0)
    sigma_axes = 1.4826 * np.median(np.abs(third), axis=0) / np.sqrt(20.0)      # (M, 3)
    variance = np.maximum((sigma_axes ** 2).mean(axis=1), min_noise_std ** 2)   # (M,)
    impulse = np.zeros(201)
    impulse[100] = 1.0
    gain = float((sosfiltfilt(accel_sos, impulse) ** 2).sum())
    return np.sqrt(gain * (variance * (1.0 - 2.0 / num_imus) + variance.mean() / num_imus))


# The worst module's accelerometer residual over its noise floor above which a calibration is
# refused (check_fit). Good recordings (the tests' synthetic ones, the sim's A-F and random
# platforms with the hardware error model) stay below 1.7; model errors give tens to hundreds,
# and even unmodelled 5 ms read delays about 6 (docs/calibration.md).
MAX_FIT_RATIO = 4.0


def check_fit(result: CalibrationResult, max_ratio: float = MAX_FIT_RATIO) -> None:
    """PoorFitError naming the worst module when its accelerometer residual exceeds
    ``max_ratio`` times its noise floor (result.fit_ratios): the rigid-body model of
    eqn.imualgorithm does not describe the recording, so the geometry cannot be trusted."""
    ratios = result.fit_ratios
    worst = int(np.argmax(ratios))
    if ratios[worst] > max_ratio:
        raise PoorFitError(
            f'poor fit: {module_name(worst)}: accelerometer residual '
            f'{result.module_accel_residuals[worst]:.3g} m/s^2 RMS, {ratios[worst]:.1f} x its '
            f'noise floor {result.module_accel_floors[worst]:.2g} m/s^2 (limit {max_ratio:g} x): '
            f'the rigid-body model does not fit (a loose or flexing mount, a wrong axis map, '
            f'swapped modules?)', worst, float(ratios[worst]), result)
