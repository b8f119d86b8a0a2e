"""solve_calibration: the steps of the calibration in order, from a Recording to a
CalibrationResult (paper Section IV).

check the input -> plan the grid and filters -> resample (and estimate the time offsets) ->
check the excitation -> rotations (eqn.modulerationmatrix) -> positions (eqn.imualgorithm, with
the bias, scale-factor and rate-scale extensions) -> mass, inertia and A -> the fit's floors.
"""

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from ufo_common.core.modules import ModuleSpec

from .checks import check_kept_samples, check_recording, checked_excitation
from .errors import SingularCalibrationError
from .estimators import (averaged_body_rate, body_specific_forces, estimate_positions,
                         estimate_rotations, segment_regressors)
from .extensions import (SYMMETRIC_BASIS, TIME_OFFSET_ROUNDS, estimate_positions_with_scale,
                         estimate_time_offsets, rate_scale_sensitivity)
from .fit import accel_noise_floors
from .geometry import platform_dynamics, signed_drag_ratios
from .options import CalibrationOptions
from .preprocessing import (SamplingPlan, lowpass_trimmed, noise_correlation_factor,
                            plan_sampling, resample_segments)
from .recording import Recording
from .result import CalibrationResult


@dataclass(frozen=True, eq=False)
class PositionFit:
    """What eqn.imualgorithm gave: positions (M, 3) m from the GC; accel_offsets (M, 3) m/s^2
    body-frame bias differences; scale_errors (M, 3) accelerometer scale-factor errors;
    rate_scale (3, 3) the averaged gyro's scale error G; covariance (M, 3, 3) m^2 of the
    positions; module_residuals (M,) m/s^2 RMS per module. Zeros for what was not estimated."""
    positions: np.ndarray
    accel_offsets: np.ndarray
    scale_errors: np.ndarray
    rate_scale: np.ndarray
    covariance: np.ndarray
    module_residuals: np.ndarray


def solve_calibration(recording: Recording, modules: ModuleSpec,
                      spin: Optional[Sequence[str]] = None,
                      options: Optional[CalibrationOptions] = None) -> CalibrationResult:
    """Estimate the platform's geometry, mass, inertia and configuration matrix (Section IV).

    recording: the aligned sets (:class:`Recording`: ticks, each sample's own stamp, gyro and
    accel of M = N + 1 >= 5 modules in their own frames, module 0 = control module); modules:
    the hardware the user knows; spin: 'cw'/'ccw' for modules 1..N (None = ``modules.spin``).
    Each module is resampled onto the tick grid by its own stamps, shifted by its estimated
    time offset (options.estimate_time_offsets).

    Gaps: a step between stamps longer than options.max_gap_s splits the recording into
    contiguous segments. Each is resampled onto its own uniform grid (shorter gaps are
    interpolated over), low-passed with the zero-phase filter and differentiated on its own,
    and loses one cutoff period at either end to the filter transients; segments that keep no
    sample are discarded. The rows of all kept samples are stacked for the least squares of the
    rotations, positions and biases and for the excitation check (the biases are taken as
    constant over the whole recording). ``result.segments`` and ``result.kept_duration_s``
    report what was used.

    Raises CalibrationInputError for unusable input, including fewer than options.min_samples
    kept samples (the message gives the kept duration and the numbers of segments and gaps);
    its subclass ModuleFaultError naming the module for a dead, stuck, NaN or implausible module
    IMU (checked before the solve; also for a per-module least squares that is singular) and
    SingularCalibrationError for a joint one; InsufficientExcitationError (naming the axes) when
    the RMS body rate of an axis is below options.min_excitation_rad_s. No LinAlgError escapes.
    TypeError when ``recording`` is not a Recording.

    The fit is measured, not judged: ``result.fit_ratios`` (each module's accelerometer residual
    over its noise floor); :func:`check_fit` is the verdict the tools apply.
    """
    if not isinstance(recording, Recording):
        raise TypeError(f'recording: expected a Recording, got {type(recording).__name__}')
    options = CalibrationOptions() if options is None else options
    check_recording(recording, options)
    num_imus = recording.num_imus
    drag_torque_ratios = signed_drag_ratios(modules, spin, num_imus - 1)
    plan = plan_sampling(recording.stamps, options)
    time_offsets = np.zeros(num_imus)
    segments = resample_segments(recording, plan, time_offsets)
    check_kept_samples(plan, options)
    excitation = checked_excitation([gyro for gyro, _ in segments], plan, options)
    if options.estimate_time_offsets:
        # Linearised estimate: shift, then estimate what is left.
        for _ in range(TIME_OFFSET_ROUNDS):
            time_offsets = time_offsets + estimate_time_offsets(
                [gyro for gyro, _ in segments], plan.gyro_sos, plan.rate_hz, plan.edge)
            segments = resample_segments(recording, plan, time_offsets)

    # eqn.modulerationmatrix on the low-passed gyros (the paper's 4 Hz).
    gyro_filtered = lowpass_trimmed(plan.gyro_sos, [gyro for gyro, _ in segments], plan.edge)
    rotations, gyro_offsets, module_gyro_residuals = estimate_rotations(
        gyro_filtered, options.estimate_biases)
    fit = _fit_positions(segments, rotations, plan, options)
    mass, inertia, config_matrix = platform_dynamics(fit.positions, rotations, modules,
                                                     drag_torque_ratios)
    gyro_biases = np.zeros((num_imus, 3))
    if options.estimate_biases:
        # c_i = b_0 - R_i b_i, so R_i b_i - mean_j R_j b_j = mean_j c_j - c_i.
        gyro_biases = gyro_offsets.mean(axis=0) - gyro_offsets
    return CalibrationResult(
        positions=fit.positions, rotations=rotations, mass=float(mass), inertia=inertia,
        config_matrix=config_matrix, drag_torque_ratios=drag_torque_ratios,
        max_thrust=np.full(num_imus - 1, modules.propelling.max_thrust),
        excitation_rad_s=excitation,
        position_sigma=np.sqrt(np.trace(fit.covariance, axis1=1, axis2=2)),
        accel_biases=fit.accel_offsets, gyro_biases=gyro_biases,
        accel_residual_rms=float(np.sqrt((fit.module_residuals ** 2).mean())),
        gyro_residual_rms=float(np.sqrt((module_gyro_residuals[1:] ** 2).mean())),
        segments=len(segments), kept_duration_s=plan.kept_count / plan.rate_hz,
        time_offsets_s=time_offsets, accel_scale_errors=fit.scale_errors,
        rate_scale_error=fit.rate_scale, module_accel_residuals=fit.module_residuals,
        module_accel_floors=accel_noise_floors(recording.accel, plan.accel_sos,
                                               options.min_accel_noise_std),
        module_gyro_residuals=module_gyro_residuals)


def _fit_positions(segments, rotations: np.ndarray, plan: SamplingPlan,
                   options: CalibrationOptions) -> PositionFit:
    """eqn.imualgorithm, one regression over the rows of all segments [(gyro, accel) (G_s, M,
    3)], with the extensions options turns on; SingularCalibrationError for non-finite
    positions."""
    num_imus = rotations.shape[0]
    correlation = noise_correlation_factor(plan.accel_sos, 20 * plan.edge + 1)
    body_accel = np.concatenate([body_specific_forces(accel, rotations, plan.accel_sos, plan.edge)
                                 for _, accel in segments])
    body_rates = [averaged_body_rate(gyro, rotations) for gyro, _ in segments]
    regressor = segment_regressors(body_rates, np.eye(3), plan.accel_sos, plan.rate_hz,
                                   plan.edge)
    positions, accel_offsets, covariance, module_residuals = estimate_positions(
        regressor, body_accel, options.estimate_biases, correlation)
    scale_errors = np.zeros((num_imus, 3))
    rate_scale = np.zeros((3, 3))
    if options.estimate_scale_factors:
        module_accel = np.einsum('mji,kmj->kmi', rotations, body_accel)   # R_i^T R_i a_i
        extra = None
        if options.estimate_rate_scale:
            # One Gauss-Newton step from G = 0 about the positions just found.
            extra = rate_scale_sensitivity(body_rates, regressor, positions, plan.accel_sos,
                                           plan.rate_hz, plan.edge)
        positions, accel_offsets, scale_errors, covariance, module_residuals, weights = \
            estimate_positions_with_scale(regressor, body_accel, module_accel, rotations,
                                          options.estimate_biases, correlation,
                                          options.scale_factor_sigma,
                                          float((module_residuals ** 2).mean()), extra)
        if extra is not None:
            # The columns are W's change for the rates corrected by I - gamma_k basis_k.
            rate_scale = np.einsum('k,kij->ij', weights, SYMMETRIC_BASIS)
    # The r_i sum to zero by construction (the targets do); re-centre against round-off.
    positions = positions - positions.mean(axis=0)
    if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(covariance))):
        raise SingularCalibrationError('eqn.imualgorithm: the least squares gave non-finite '
                                       'positions (a degenerate recording)')
    return PositionFit(positions, accel_offsets, scale_errors, rate_scale, covariance,
                       module_residuals)
