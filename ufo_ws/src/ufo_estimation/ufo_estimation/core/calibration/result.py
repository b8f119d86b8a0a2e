"""CalibrationResult: what solve_calibration estimated (geometry, dynamics, A, the IMU errors
and the fit)."""

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ufo_common.core.arrays import freeze_array_fields


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """Estimated geometry and dynamics of the platform (read-only arrays).

    positions (M, 3) m: IMU positions relative to the GC of all M IMUs (sum zero), body axes.
    rotations (M, 3, 3): module i frame -> body frame; rotations[0] = I.
    mass kg; inertia (3, 3) kg m^2 about the estimated CM (= the GC), body axes.
    config_matrix (4, N): A = diag(m, I)^-1 A_u, column k = propelling module k + 1.
    drag_torque_ratios (N,) m, signed by spin; max_thrust (N,) N.
    excitation_rad_s (3,): RMS body rate per body axis (module 0's low-passed gyro).
    position_sigma (M,) m: predicted 1-sigma error of each position (root of the trace of its
        least-squares covariance).
    accel_biases (M, 3) m/s^2, gyro_biases (M, 3) rad/s: constant offsets of each module in body
        axes relative to their mean over modules (only differences are observable; the accel
        offsets also take up the constant part of scale-factor errors on gravity); zeros when
        not estimated.
    accel_residual_rms m/s^2, gyro_residual_rms rad/s: RMS residuals of eqn.imualgorithm and
        eqn.modulerationmatrix.
    segments: number of contiguous segments (between gaps > max_gap_s) that gave samples;
    kept_duration_s s: samples used by the least squares times the grid spacing, over all
        segments. Both None for a result not solved from a recording (e.g. built by hand).
    time_offsets_s (M,) s: each module's estimated time offset to module 0 (a sample stamped t
        measured the motion at t - offset); accel_scale_errors (M, 3): each accelerometer's
        estimated scale-factor error per module axis (reading = (1 + e) truth + bias);
        rate_scale_error (3, 3): the averaged gyro's estimated scale error G, w_bar = (I + G) w,
        body axes. Zeros when not estimated, None for a result not solved from a recording.
    module_accel_residuals (M,) m/s^2: each module's RMS residual of eqn.imualgorithm (over its
        samples and axes, after the low-pass); module_accel_floors (M,) m/s^2: what white
        accelerometer noise alone would leave there (:func:`accel_noise_floors`), so
        ``fit_ratios`` near 1 say the rigid-body model fits to the noise; module_gyro_residuals
        (M,) rad/s: each module's RMS residual of eqn.modulerationmatrix (0 for module 0, the
        reference). None for a result not solved from a recording.
    """
    positions: np.ndarray
    rotations: np.ndarray
    mass: float
    inertia: np.ndarray
    config_matrix: np.ndarray
    drag_torque_ratios: np.ndarray
    max_thrust: np.ndarray
    excitation_rad_s: np.ndarray
    position_sigma: np.ndarray
    accel_biases: np.ndarray
    gyro_biases: np.ndarray
    accel_residual_rms: float
    gyro_residual_rms: float
    segments: Optional[int] = None
    kept_duration_s: Optional[float] = None
    time_offsets_s: Optional[np.ndarray] = None
    accel_scale_errors: Optional[np.ndarray] = None
    rate_scale_error: Optional[np.ndarray] = None
    module_accel_residuals: Optional[np.ndarray] = None
    module_accel_floors: Optional[np.ndarray] = None
    module_gyro_residuals: Optional[np.ndarray] = None

    def __post_init__(self):
        freeze_array_fields(self)

    @property
    def fit_ratios(self) -> Optional[np.ndarray]:
        """(M,) each module's accelerometer residual over its noise floor (None if unknown)."""
        if self.module_accel_residuals is None:
            return None
        return self.module_accel_residuals / self.module_accel_floors
