"""IMU-based geometry calibration of a ufo platform (paper Section IV).

While the user turns the assembled platform by hand, every module's IMU records its angular
rate and specific force. From these we estimate the modules' rotations R_i (module i frame ->
body frame, body = module 0's frame), the IMU positions r_i relative to the geometric centre (GC)
of all M = N + 1 IMUs, and from those and the known module hardware (:class:`ModuleSpec`) the
mass, the inertia tensor and the 4 x N configuration matrix A.

Units: s, rad/s, m/s^2 (specific force, about +9.81 on the up axis at rest), m, kg, kg m^2.
Input arrays are indexed (sample k, module i, axis), each module in its own frame.

Measurement model (what real MPU9250-class IMUs read by a host do). Module i's sample stamped
t_ik measured the motion at t_ik - tau_i (a constant read delay relative to module 0, plus
jitter that stays noise), and reads
    w_i = (I + G_i) R_i^T w + g_i + noise,    a_i = (I + E_i) R_i^T f_i + b_i + noise,
with w the body rate, f_i = R^T (a_GC - g) + (w x w x + w_dot x) r_i the specific force at the
IMU (eqn.imu0), b_i, g_i constant biases (module frame), E_i = diag(e_i) and G_i per-axis
scale-factor errors. The paper's equations have none of tau_i, b_i, g_i, E_i, G_i.

Extensions over the paper (``CalibrationOptions``; :meth:`CalibrationOptions.paper` turns all
off and solves the paper's plain equations):
(1) Time: each module is resampled onto the set grid by its own stamps (``module_stamps``;
    aggregated sets hold samples up to half a tick apart), shifted by tau_i, which is estimated
    from the gyros first (``estimate_time_offsets``: w_0(t) = L_i w_i(t) + c_i + tau_i w_0'(t),
    linear least squares, two linearised rounds).
(2) Gyro biases: a constant column in eqn.modulerationmatrix (``estimate_biases``). The relative
    gyro scale errors stay in the 3 x 3 least-squares solution, whose polar factor (the SO(3)
    projection) is R_i to second order in them.
(3) Accelerometer biases and scale factors: d_i = R_i b_i and e_i are solved jointly with the
    r_i in eqn.imualgorithm (``estimate_biases``, ``estimate_scale_factors``); a common
    isotropic scale error of all accelerometers cannot be told from a scaled geometry and is
    fixed at zero, the e_i carry a prior of ``scale_factor_sigma``.
(3b) The averaged rate's scale: w_bar = mean_i R_i w_i carries the modules' mean gyro scale
    error G (symmetric, body axes), which no gyro-to-gyro comparison sees; W's two terms scale
    differently with it (w x w x twice, w_dot x once), so eqn.imualgorithm sees it. Its six
    elements join the joint least squares through the derivative of W r_i, one Gauss-Newton
    step from G = 0 (``estimate_rate_scale``; on platform C with 1.5 % scale factors it took
    the position error from 1.5 to 0.2 mm).
(4) Gaps: aggregated IMU sets get lost in bursts (DDS on a busy host, a Raspberry Pi reading 9
    IMUs), so the recording is split at gaps longer than ``CalibrationOptions.max_gap_s`` and
    each contiguous segment is resampled, filtered and differentiated on its own; the regression
    rows of all segments are stacked.
Filtering and differentiation: zero-phase Butterworth low-pass (the paper's 4 Hz) on the gyros;
the regressor W of eqn.imualgorithm is built from the unfiltered averaged rates and then passes
the accelerometers' filter, so both sides see one linear filter; w_bar_dot by fourth-order
central differences; one cutoff period trimmed at each segment end.
Checks: every module's IMU before the solve (dead, stuck, NaN, implausible: ModuleFaultError
naming the module); after it, each module's accelerometer residual against the noise floor
estimated from the data (``CalibrationResult.fit_ratios``, judged by :func:`check_fit`).
Left: the accelerometers' common isotropic scale error (about sigma / sqrt(3 M)), which scales
the whole geometry and no relative measurement sees: up to about 1 mm for 2 % scale errors
(docs/calibration.md).
"""

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.signal import butter, sosfiltfilt

from ufo_common.core.arrays import freeze_array_fields
from ufo_common.core.modules import ModuleSpec, ModuleSpecError, parse_spin

AXES = ('x', 'y', 'z')
MIN_IMUS = 5
# Beyond the full scale of any MEMS IMU (gyros reach +-4000 deg/s = 70 rad/s, high-g
# accelerometers +-200 g): such a reading is corrupted, not motion.
MAX_PLAUSIBLE_RATE_RAD_S = 100.0
MAX_PLAUSIBLE_ACCEL_M_S2 = 2000.0
TIME_OFFSET_ROUNDS = 2
SYMMETRIC_BASIS = np.array([np.diag([1.0, 0.0, 0.0]), np.diag([0.0, 1.0, 0.0]),
                            np.diag([0.0, 0.0, 1.0]),
                            [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
                            [[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
                            [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]])


class CalibrationInputError(ValueError):
    """The recording, the spin list or the options are unusable; the message names which."""


class ModuleFaultError(CalibrationInputError):
    """One module's IMU is unusable (dead, stuck, NaN, missing); ``module`` is its index as in
    /ufo/module_<i>/imu (0 = control module), the message names it and what is wrong."""

    def __init__(self, module: int, problem: str):
        super().__init__(f'{module_name(module)}: {problem}')
        self.module = module


class SingularCalibrationError(CalibrationInputError):
    """A least squares of the calibration had no unique solution (a degenerate recording the
    input checks did not catch); the message names the equation and, when known, the module."""


class PoorFitError(ValueError):
    """The rigid-body model (eqn.imualgorithm) does not fit the recording: some module's
    accelerometer residual is far above its noise floor (a loose or flexing mount, a wrong axis
    map, swapped modules, a faulty IMU model). ``module`` is the worst module, ``ratio`` its
    residual over its floor; ``result`` the calibration that was refused."""

    def __init__(self, message: str, module: int, ratio: float, result):
        super().__init__(message)
        self.module, self.ratio, self.result = module, ratio, result


def module_name(module: int) -> str:
    """'module 0 (control module)', 'module 3': the index as in /ufo/module_<i>/imu."""
    return 'module 0 (control module)' if module == 0 else f'module {module}'


class InsufficientExcitationError(ValueError):
    """The hand motion did not rotate the platform enough about every body axis.

    ``axes`` lists the axis names ('x', 'y', 'z') that fell short, ``excitation_rad_s`` (3,) is
    the measured RMS body rate per axis.
    """

    def __init__(self, message: str, axes: tuple, excitation_rad_s: np.ndarray):
        super().__init__(message)
        self.axes = axes
        self.excitation_rad_s = excitation_rad_s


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


def skew(vectors: np.ndarray) -> np.ndarray:
    """Cross-product matrices: (..., 3) -> (..., 3, 3), skew(a) @ b = a x b."""
    x, y, z = vectors[..., 0], vectors[..., 1], vectors[..., 2]
    zero = np.zeros_like(x)
    return np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1),
                     np.stack([-y, x, zero], -1)], -2)


def project_to_so3(matrices: np.ndarray) -> np.ndarray:
    """Nearest rotations (Frobenius norm) to (..., 3, 3) matrices: SVD with det = +1."""
    u, _, vt = np.linalg.svd(matrices)
    column_signs = np.ones(matrices.shape[:-1])
    column_signs[..., -1] = np.sign(np.linalg.det(u @ vt))
    return (u * column_signs[..., None, :]) @ vt


def parallel_axis(inertia: np.ndarray, mass: float, offset: np.ndarray) -> np.ndarray:
    """Inertia (3, 3) kg m^2 about a point, from the inertia about the CM and the CM's
    ``offset`` (3,) m from that point: I + m (|d|^2 E - d d^T)."""
    return inertia + mass * (offset @ offset * np.eye(3) - np.outer(offset, offset))


def polygon_inertia(vertices: np.ndarray, mass: float):
    """Thin flat uniform polygon (the payload model of Section IV-C).

    vertices (V, 3) m in boundary order (V >= 3), mass kg. The polygon is fanned into triangles
    from the vertex mean; each triangle (a, b, c) of area A has the second moment
    A/12 (a a^T + b b^T + c c^T + s s^T), s = a + b + c, and the mass is spread by area.
    Returns (centroid (3,) m, inertia (3, 3) kg m^2 about the centroid, in the vertices' axes).
    """
    vertices = np.asarray(vertices, dtype=float)
    apex = vertices.mean(axis=0)
    a = vertices - apex
    b = np.roll(a, -1, axis=0)
    areas = 0.5 * np.linalg.norm(np.cross(a, b), axis=1)
    density = mass / areas.sum()
    # Triangles (apex, a, b) with the apex at the origin of this local frame.
    centroid_local = (areas[:, None] * (a + b) / 3.0).sum(axis=0) / areas.sum()
    s = a + b
    second_moment = density * np.einsum('t,tij->ij', areas / 12.0,
                                        np.einsum('ti,tj->tij', a, a)
                                        + np.einsum('ti,tj->tij', b, b)
                                        + np.einsum('ti,tj->tij', s, s))
    about_apex = np.trace(second_moment) * np.eye(3) - second_moment
    # Parallel axis theorem backwards: from the apex to the polygon's own centroid.
    inertia = parallel_axis(about_apex, -mass, centroid_local)
    return apex + centroid_local, inertia


def central_derivative(samples: np.ndarray, step_s: float) -> np.ndarray:
    """Time derivative of uniformly sampled (K, ...) data, K >= 5: fourth-order central
    differences (f(-2) - 8 f(-1) + 8 f(1) - f(2)) / 12h inside, second order at the two samples
    at either end. Units: those of the samples per second."""
    derivative = np.gradient(samples, step_s, axis=0, edge_order=2)
    derivative[2:-2] = (samples[:-4] - 8.0 * samples[1:-3] + 8.0 * samples[3:-1]
                        - samples[4:]) / (12.0 * step_s)
    return derivative


def _checked_recording(stamps, gyro, accel, module_stamps, options: CalibrationOptions):
    stamps = np.asarray(stamps, dtype=float)
    gyro = np.asarray(gyro, dtype=float)
    accel = np.asarray(accel, dtype=float)
    if stamps.ndim != 1:
        raise CalibrationInputError(f'stamps: expected shape (K,), got {stamps.shape}')
    if gyro.ndim != 3 or gyro.shape[0] != stamps.size or gyro.shape[2] != 3:
        raise CalibrationInputError(f'gyro: expected shape (K={stamps.size}, M, 3), '
                                    f'got {gyro.shape}')
    if accel.shape != gyro.shape:
        raise CalibrationInputError(f'accel: expected the shape of gyro {gyro.shape}, '
                                    f'got {accel.shape}')
    if gyro.shape[1] < MIN_IMUS:
        raise CalibrationInputError(f'gyro: {gyro.shape[1]} IMUs; the calibration needs at '
                                    f'least {MIN_IMUS} (a control module and 4 propelling)')
    if stamps.size < options.min_samples:
        raise CalibrationInputError(f'stamps: {stamps.size} samples, fewer than '
                                    f'options.min_samples = {options.min_samples}')
    if module_stamps is None:
        module_stamps = np.repeat(stamps[:, None], gyro.shape[1], axis=1)
    module_stamps = np.asarray(module_stamps, dtype=float)
    if module_stamps.shape != gyro.shape[:2]:
        raise CalibrationInputError(f'module_stamps: expected shape {gyro.shape[:2]}, '
                                    f'got {module_stamps.shape}')
    if not np.all(np.isfinite(stamps)):
        first = np.argwhere(~np.isfinite(stamps))[0]
        raise CalibrationInputError(f'stamps: non-finite value at index {tuple(first)}')
    _check_modules(gyro, accel, module_stamps, options.min_excitation_rad_s)
    for name, values in (('stamps', stamps[:, None]), ('module_stamps', module_stamps)):
        steps = np.diff(values, axis=0)
        if np.any(steps <= 0.0):
            k, i = np.argwhere(steps <= 0.0)[0]
            where = f'index {k + 1}' if name == 'stamps' else f'index {k + 1} of module {i}'
            raise CalibrationInputError(f'{name}: not strictly increasing at {where} '
                                        f'({values[k, i]!r} then {values[k + 1, i]!r})')
    return stamps, gyro, accel, module_stamps


def _check_modules(gyro: np.ndarray, accel: np.ndarray, module_stamps: np.ndarray,
                   min_excitation_rad_s: float) -> None:
    """ModuleFaultError naming the first module whose IMU cannot be calibrated.

    gyro, accel (K, M, 3), module_stamps (K, M). Per module: non-finite samples (a NaN IMU, or
    one missing from the sets), readings beyond any IMU's range (corrupted bytes), a gyro or
    accelerometer reading exactly zero or one constant
    value throughout (dead or stuck), a gyro that stays still while the others turn, and an
    accelerometer whose mean magnitude is far from the others' (about g for all of them: a
    hand-held platform's mean acceleration is small). Run before the solve so that a dead
    module is named instead of making the least squares singular, and so that a dead control
    module (the body-rate reference) is not reported as too little rotation.
    """
    count, num_imus, _ = gyro.shape
    sensors = (('gyro', gyro), ('accelerometer', accel))
    for i in range(num_imus):
        bad = {name: np.flatnonzero(~np.isfinite(values[:, i]).all(axis=-1)) for name, values in
               (*sensors, ('stamp', module_stamps[:, :, None]))}
        unusable = np.zeros(count, dtype=bool)
        for rows in bad.values():
            unusable[rows] = True
        if unusable.all():
            which = ', '.join(name for name, rows in bad.items() if rows.size)
            raise ModuleFaultError(i, f'no finite sample in any of the {count} sets ({which} '
                                      f'non-finite: a failed or missing IMU?)')
        for name, rows in bad.items():
            if rows.size:
                raise ModuleFaultError(i, f'non-finite {name} in {rows.size} of {count} sets '
                                          f'(first at set {rows[0]})')
    for name, values, limit, unit in (('gyro', gyro, MAX_PLAUSIBLE_RATE_RAD_S, 'rad/s'),
                                      ('accelerometer', accel, MAX_PLAUSIBLE_ACCEL_M_S2,
                                       'm/s^2')):
        beyond = np.argwhere(np.abs(values).max(axis=2) > limit)               # (n, [k, i])
        if beyond.size:
            k, i = beyond[np.argmin(beyond[:, 1])]
            raise ModuleFaultError(int(i), f'{name} reads {np.abs(values[k, i]).max():.3g} '
                                           f'{unit} in set {k}, beyond any IMU\'s range of '
                                           f'{limit:g} {unit} (a corrupted reading?)')
    # A still, noise-free (simulated) recording has every gyro at exactly zero and every
    # reading constant: a sensor is dead or stuck when it is so while another module's is not.
    # An accelerometer always reads gravity, so all zero is dead even if all modules do it.
    zero = {name: ~values.any(axis=(0, 2)) for name, values in sensors}            # (M,)
    flat = {name: ~np.ptp(values, axis=0).any(axis=1) for name, values in sensors}
    for i in range(num_imus):
        dead = [name for name, _ in sensors
                if zero[name][i] and (name == 'accelerometer' or not zero[name].all())]
        if dead:
            raise ModuleFaultError(i, f'{" and ".join(dead)} read{"" if len(dead) > 1 else "s"} '
                                      f'exactly zero in all {count} sets (a dead IMU?)')
        stuck = [name for name, _ in sensors if flat[name][i] and not flat[name].all()]
        if stuck:
            raise ModuleFaultError(i, f'{" and ".join(stuck)} read{"" if len(stuck) > 1 else "s"}'
                                      f' one constant value in all {count} sets (a stuck IMU?)')
    # Every gyro sees the same body rate in its own axes: the rotation-invariant spread
    # sqrt(sum of the axes' variances) is the same for all modules, up to scale errors.
    spread = np.sqrt(gyro.var(axis=0).sum(axis=1))                              # (M,)
    typical = float(np.median(spread))
    if typical >= min_excitation_rad_s:
        still = np.flatnonzero(spread < 0.1 * typical)
        if still.size:
            i = still[0]
            raise ModuleFaultError(i, f'gyro varies by {spread[i]:.3g} rad/s RMS while the '
                                      f'modules\' median is {typical:.3g} rad/s (a stuck or '
                                      f'disconnected gyro?)')
    magnitude = np.linalg.norm(accel, axis=2).mean(axis=0)                     # (M,)
    reference = float(np.median(magnitude))
    odd = np.flatnonzero((magnitude < 0.5 * reference) | (magnitude > 2.0 * reference))
    if odd.size:
        i = odd[0]
        raise ModuleFaultError(i, f'accelerometer reads {magnitude[i]:.3g} m/s^2 on average '
                                  f'where the modules\' median is {reference:.3g} m/s^2 '
                                  f'(a dead or mis-scaled accelerometer?)')


def _contiguous_segments(stamps: np.ndarray, max_gap_s: float) -> np.ndarray:
    """(S, 2) [start, stop) indices of the runs of stamps with no step longer than max_gap_s."""
    breaks = np.flatnonzero(np.diff(stamps) > max_gap_s) + 1
    return np.column_stack([np.concatenate([[0], breaks]),
                            np.concatenate([breaks, [stamps.size]])])


def _signed_drag_ratios(modules: ModuleSpec, spin, num_rotors: int) -> np.ndarray:
    spins = modules.spin if spin is None else tuple(spin)
    if spins is None:
        raise CalibrationInputError('spin: not given and the modules file has no spin list')
    if len(spins) != num_rotors:
        raise CalibrationInputError(f'spin: {len(spins)} entries for {num_rotors} propelling '
                                    f'modules (one cw/ccw per module 1..N)')
    try:
        signs = np.array([parse_spin(s, f'spin[{k}]') for k, s in enumerate(spins)])
    except ModuleSpecError as err:
        raise CalibrationInputError(str(err)) from None
    return signs * modules.propelling.drag_torque_ratio


def _uniform_count(stamps: np.ndarray, rate_hz: float) -> int:
    """Number of points t0 + n / rate_hz within [stamps[0], stamps[-1]]."""
    return int(np.floor((stamps[-1] - stamps[0]) * rate_hz + 1e-6)) + 1


def _resample_modules(module_stamps: np.ndarray, samples: np.ndarray, grid: np.ndarray,
                      offsets: np.ndarray) -> np.ndarray:
    """(G, M, C): module i's samples (K, M, C) taken at module_stamps[:, i] - offsets[i]
    linearly interpolated onto ``grid`` (G,) s (held constant beyond the ends, which the
    filter trims), so every module's row n is the motion at grid[n]."""
    count, num_imus = module_stamps.shape
    times = module_stamps - offsets
    left = np.stack([np.searchsorted(times[:, i], grid, side='right') - 1
                     for i in range(num_imus)], axis=1)
    left = np.clip(left, 0, count - 2)                                        # (G, M)
    columns = np.arange(num_imus)
    t_left, t_right = times[left, columns], times[left + 1, columns]
    weight = np.clip((grid[:, None] - t_left) / (t_right - t_left), 0.0, 1.0)[:, :, None]
    return (1.0 - weight) * samples[left, columns] + weight * samples[left + 1, columns]


def _noise_correlation_factor(sos: np.ndarray, length: int) -> float:
    """Variance inflation of a least-squares fit to zero-phase filtered white noise:
    (sum h)^2 / sum h^2 for the filter's impulse response h (about the samples per
    independent sample)."""
    impulse = np.zeros(length)
    impulse[length // 2] = 1.0
    response = sosfiltfilt(sos, impulse)
    return float(response.sum() ** 2 / (response ** 2).sum())


def _filter_padding(sos: np.ndarray) -> int:
    """Upper bound of sosfiltfilt's default padding, samples: 3 (2 S + 1) for S second-order
    sections; a segment must be longer than this to be filtered."""
    return 3 * (2 * len(sos) + 1)


def _position_rows(gyro: np.ndarray, accel: np.ndarray, rotations: np.ndarray,
                   accel_sos: np.ndarray, rate_hz: float, edge: int,
                   rate_correction: Optional[np.ndarray] = None):
    """Rows of eqn.imualgorithm from one contiguous uniform segment, filter edges trimmed.

    gyro (K, M, 3) rad/s and accel (K, M, 3) m/s^2 unfiltered, module frames; rotations
    (M, 3, 3) module -> body. Returns the regressor W (K - 2 edge, 3, 3) 1/s^2 and the body
    specific forces R_i a_i (K - 2 edge, M, 3) m/s^2, both through the accelerometer filter.

    eqn.averagedangularvelocity: w_bar = mean_i R_i w_i, here of the unfiltered rates.
    Deviation: W is built from the unfiltered w_bar and then low-passed with the accelerometers'
    filter. W is quadratic in w, and LPF(w)xLPF(w)x != LPF(wxwx), so filtering w first biases r_i
    (0.1-0.5 mm on 0.2 m arms for 0.05-3 Hz hand motion); filtering W and R_i a_i with one linear
    zero-phase filter keeps the equation exact for noise-free data (< 0.01 mm). w_bar_dot:
    fourth-order central differences of w_bar; differentiation commutes with the filter, so this
    is the derivative of the filtered rate (second-order differences alone cost up to 0.8 mm at
    3 Hz).
    """
    body_rate = np.einsum('mij,kmj->ki', rotations, gyro) / gyro.shape[1]
    regressor = _rate_regressor(body_rate if rate_correction is None
                                else body_rate @ rate_correction.T, accel_sos, rate_hz, edge)
    body_accel = np.einsum('mij,kmj->kmi', rotations, sosfiltfilt(accel_sos, accel, axis=0))
    return regressor, body_accel[edge:-edge]


def _rate_regressor(body_rate: np.ndarray, accel_sos: np.ndarray, rate_hz: float,
                    edge: int) -> np.ndarray:
    """W = w x w x + w_dot x (K - 2 edge, 3, 3) 1/s^2 of unfiltered body rates (K, 3) rad/s,
    through the accelerometers' filter, edges trimmed (see _position_rows)."""
    rate_skew = skew(body_rate)
    regressor = rate_skew @ rate_skew + skew(central_derivative(body_rate, 1.0 / rate_hz))
    regressor = sosfiltfilt(accel_sos, regressor.reshape(-1, 9), axis=0).reshape(-1, 3, 3)
    return regressor[edge:-edge]


def _estimate_rotations(gyro: np.ndarray, estimate_biases: bool):
    """eqn.modulerationmatrix: R_i w_i = w_0 for every sample, linear least squares.

    gyro (K, M, 3) low-passed rates. Stacking the nine elements of R_i, the rows of the problem
    are w_0(t)^T = w_i(t)^T R_i^T (+ c_i^T), i.e. one small regression per module with the
    regressor [w_i^T, 1]. Extension: the constant column absorbs c_i = b_0 - R_i b_i, the gyro
    bias difference, which would otherwise tilt R_i. Returns rotations (M, 3, 3) projected onto
    SO(3), offsets c (M, 3) rad/s (body axes) and each module's residual RMS (M,) rad/s.
    """
    count, num_imus, _ = gyro.shape
    regressor = gyro
    if estimate_biases:
        regressor = np.concatenate([gyro, np.ones((count, num_imus, 1))], axis=2)
    normal = np.einsum('kmi,kmj->mij', regressor, regressor)
    rhs = np.einsum('kmi,kj->mij', regressor, gyro[:, 0])
    solution = _solve_per_module(normal, rhs, 'eqn.modulerationmatrix (its rotation)')
    # "numerically scaled to impose the special orthogonality condition": nearest rotation.
    rotations = project_to_so3(np.swapaxes(solution[:, :3], 1, 2))
    rotations[0] = np.eye(3)
    body = np.einsum('mij,kmj->kmi', rotations, gyro)
    offsets = np.zeros((num_imus, 3))
    if estimate_biases:
        offsets = (gyro[:, :1] - body).mean(axis=0)
    residual = gyro[:, :1] - body - offsets
    return rotations, offsets, np.sqrt((residual ** 2).mean(axis=(0, 2)))


def _solve_per_module(normal: np.ndarray, rhs: np.ndarray, equation: str) -> np.ndarray:
    """np.linalg.solve of one small system per module, normal (M, n, n), rhs (M, n, ...); a
    singular one is a ModuleFaultError naming the module and ``equation``."""
    try:
        return np.linalg.solve(normal, rhs)
    except np.linalg.LinAlgError:
        ranks = np.linalg.matrix_rank(normal)
        singular = np.flatnonzero(ranks < normal.shape[-1])
        module = int(singular[0]) if singular.size else int(np.argmin(ranks))
        raise ModuleFaultError(module, f'{equation} has no unique solution: its readings do '
                                       f'not vary about every axis') from None


def _inverse(normal: np.ndarray, equation: str) -> np.ndarray:
    """np.linalg.inv, a singular matrix a SingularCalibrationError naming ``equation``."""
    try:
        return np.linalg.inv(normal)
    except np.linalg.LinAlgError:
        raise SingularCalibrationError(
            f'{equation}: singular least squares (the recording does not determine the '
            f'positions; turn the platform about every axis)') from None


def _estimate_positions(regressor: np.ndarray, body_accel: np.ndarray, estimate_biases: bool,
                        correlation: float):
    """eqn.imualgorithm: (w_bar_x w_bar_x + w_bar_dot_x) r_i = R_i a_i - mean_j R_j a_j.

    (eqn.imu0 summed over the IMUs, eqn.imu1, removes the GC's acceleration and gravity, giving
    eqn.imualgorithmp; eqn.imu2 with the averaged rates turns R^T R'' into the regressor.)

    regressor (K, 3, 3) W(t) = w_bar_x w_bar_x + w_bar_dot_x; body_accel (K, M, 3) R_i a_i, both
    through the same low-pass. All modules share the regressor, so one normal matrix serves M
    right-hand sides.

    Extension (estimate_biases): a constant unknown d_i per module, the body-frame accelerometer
    bias difference b_i - mean_j b_j, solved jointly: rows W(t) r_i + d_i. It is identifiable
    because W(t) changes with the motion while d_i does not: a constant cannot be written as
    W(t) r for a fixed r once the body rate varies about all axes (the still seconds, W = 0,
    pin d_i directly). Without it the bias leaks into r_i through the mean of W(t), which is
    -|w|^2-sized and far from zero.

    Returns positions (M, 3), offsets d (M, 3), position covariances (M, 3, 3) and each module's
    RMS residual (M,) m/s^2.
    """
    count = regressor.shape[0]
    target = body_accel - body_accel.mean(axis=1, keepdims=True)
    normal = np.einsum('kji,kjl->il', regressor, regressor)
    rhs = np.einsum('kji,kmj->mi', regressor, target)
    if estimate_biases:
        regressor_sum = regressor.sum(axis=0)
        normal = np.block([[normal, regressor_sum.T], [regressor_sum, count * np.eye(3)]])
        rhs = np.concatenate([rhs, target.sum(axis=0)], axis=1)
    normal_inverse = _inverse(normal, 'eqn.imualgorithm')
    solution = rhs @ normal_inverse                                 # (M, 3 or 6), symmetric
    positions = solution[:, :3]
    offsets = solution[:, 3:] if estimate_biases else np.zeros_like(positions)
    residual = target - np.einsum('kij,mj->kmi', regressor, positions) - offsets
    dof = 3 * count - normal.shape[0]
    variance = (residual ** 2).sum(axis=(0, 2)) / dof                # (M,)
    covariance = correlation * variance[:, None, None] * normal_inverse[:3, :3]
    return positions, offsets, covariance, np.sqrt((residual ** 2).mean(axis=(0, 2)))


def _estimate_time_offsets(gyro_segments, gyro_sos: np.ndarray, rate_hz: float,
                           edge: int) -> np.ndarray:
    """Time offsets tau_i (M,) s of each module to module 0 from the gyros.

    gyro_segments: list of (G, M, 3) rad/s resampled segments, low-passed here. A sample of
    module i stamped t measured the rate at t - tau_i, so to first order
        w_0(t) = L_i w_i(t) + c_i + tau_i w_0'(t),
    linear in the unknowns L_i (3 x 3: rotation and relative scale), c_i (bias difference) and
    tau_i: one least squares of 13 unknowns per module over all samples and axes. Unlike a
    cross-correlation of the rate magnitudes, bias and scale differences cannot leak into
    tau_i (a bias of 1 deg/s shifted the magnitude-based estimate by up to 1 ms). Linearised:
    the caller shifts by the result and repeats.
    """
    filtered, slopes = [], []
    for segment in gyro_segments:
        smooth = sosfiltfilt(gyro_sos, segment, axis=0)
        filtered.append(smooth[edge:-edge])
        slopes.append(central_derivative(smooth[:, 0], 1.0 / rate_hz)[edge:-edge])
    gyro, slope = np.concatenate(filtered), np.concatenate(slopes)
    count, num_imus, _ = gyro.shape
    # Normal equations of the 13 unknowns [L_i row q, c_i,q] (q = x, y, z) and tau_i, built from
    # sums: the rows of axis q share the regressor [w_i, 1].
    extended = np.concatenate([gyro, np.ones((count, num_imus, 1))], axis=2)    # (K, M, 4)
    gram = np.einsum('kma,kmb->mab', extended, extended)                       # (M, 4, 4)
    cross = np.einsum('kma,kq->mqa', extended, slope)                          # (M, 3, 4)
    rhs_rows = np.einsum('kma,kq->mqa', extended, gyro[:, 0])                  # (M, 3, 4)
    offsets = np.zeros(num_imus)
    for i in range(1, num_imus):
        normal = np.zeros((13, 13))
        for q in range(3):
            normal[4 * q:4 * q + 4, 4 * q:4 * q + 4] = gram[i]
            normal[4 * q:4 * q + 4, 12] = normal[12, 4 * q:4 * q + 4] = cross[i, q]
        normal[12, 12] = (slope ** 2).sum()
        rhs = np.r_[rhs_rows[i].reshape(-1), (slope * gyro[:, 0]).sum()]
        try:
            offsets[i] = np.linalg.solve(normal, rhs)[12]
        except np.linalg.LinAlgError:
            raise ModuleFaultError(i, 'its time offset to module 0 has no unique solution: its '
                                      'gyro does not vary about every axis') from None
    return offsets


def _estimate_positions_with_scale(regressor: np.ndarray, body_accel: np.ndarray,
                                   module_accel: np.ndarray, rotations: np.ndarray,
                                   estimate_biases: bool, correlation: float,
                                   scale_factor_sigma: float, initial_variance: float,
                                   extra: Optional[np.ndarray] = None):
    """eqn.imualgorithm with accelerometer scale-factor errors, all modules jointly.

    A reading is a = (I + E_i) a_true + b_i, E_i = diag(e_i) in the module frame, so to first
    order R_i a_true = R_i a - B_i e_i - R_i b_i with B_i(t) = R_i diag(a_i(t)). Writing
    f(t) for the specific force at the GC (common to all modules), every module gives
        y_i(t) = R_i a_i(t) = W(t) r_i + d_i + B_i(t) e_i + f(t),
    and f(t) is removed by subtracting the mean over modules: rows P (y - G x) with the
    projection P = I - 11^T / M across modules. The e_i no longer separate per module, so the
    unknowns x = [r_i, d_i, e_i] of all modules (9 M) are solved together from one normal
    matrix sum_t G^T P G, assembled from sums of products (no K x 9M design matrix):
        sum W^T W, sum W, sum W^T B_j, sum B_j, sum B_i^T B_j = (R_i^T R_j) o sum a_i a_j^T.
    Gauge: the mean of r and of d is not observable (fixed at 0: positions from the GC, bias
    differences); a common isotropic scale error (e_i = s (1, 1, 1) for all i) looks exactly
    like the geometry scaled by 1 / (1 - s), so the mean of all e_i is fixed at 0 by a penalty
    of the normal matrix's size (left free, model errors of the linearisation pushed it to 13 %).
    The other directions of the e_i carry a prior N(0, scale_factor_sigma^2) (Tikhonov weight
    c sigma^2 / sigma_e^2, with c the filter's noise correlation factor and sigma^2 the residual
    variance, re-estimated once from ``initial_variance``). The true common scale error of all
    accelerometers (about sigma_e / sqrt(3 M)) stays in the positions as a scale error.

    regressor (K, 3, 3) 1/s^2 and body_accel (K, M, 3) m/s^2 as for _estimate_positions;
    module_accel (K, M, 3) m/s^2 the filtered readings in module frames; rotations (M, 3, 3);
    extra (K, M, 3, C) or None: C further unknowns shared by all modules, column c the change
    of each module's prediction per unit of unknown c (here the rate scale's six elements),
    solved with the rest (no prior). Returns positions (M, 3), bias offsets d (M, 3), scale
    errors e (M, 3), position covariances (M, 3, 3), each module's RMS residual (M,) m/s^2 and
    the C extra weights.
    """
    count, num_imus, _ = body_accel.shape
    # Sums over samples of the blocks of G_i^T G_j, G_i = [W, I, B_i], as matrix products.
    flat_w = regressor.reshape(count, 9)                                        # (k, q p)
    flat_a = module_accel.reshape(count, 3 * num_imus)                          # (k, j b)
    ww = np.einsum('qpqr->pr', (flat_w.T @ flat_w).reshape(3, 3, 3, 3))
    w_sum = regressor.sum(axis=0)
    wa = (flat_w.T @ flat_a).reshape(3, 3, num_imus, 3)                         # (q, p, j, b)
    wb = np.einsum('jqb,qpjb->jpb', rotations, wa)                              # sum W^T B_j
    a_sum = module_accel.sum(axis=0)                                            # (M, 3)
    b_sum = rotations * a_sum[:, None, :]                                       # sum B_j
    aa = (flat_a.T @ flat_a).reshape(num_imus, 3, num_imus, 3)
    bb = np.einsum('iqa,jqb->iajb', rotations, rotations) * aa                  # sum B_i^T B_j
    blocks = np.zeros((num_imus, 9, num_imus, 9))
    for i in range(num_imus):
        for j in range(num_imus):
            same = float(i == j)
            blocks[i, :3, j, :3] = ww * (same - 1.0 / num_imus)
            blocks[i, :3, j, 3:6] = w_sum.T * (same - 1.0 / num_imus)
            blocks[i, 3:6, j, :3] = w_sum * (same - 1.0 / num_imus)
            blocks[i, 3:6, j, 3:6] = count * np.eye(3) * (same - 1.0 / num_imus)
            blocks[i, :3, j, 6:] = same * wb[j] - wb[j] / num_imus
            blocks[i, 6:, j, :3] = same * wb[i].T - wb[i].T / num_imus
            blocks[i, 3:6, j, 6:] = same * b_sum[j] - b_sum[j] / num_imus
            blocks[i, 6:, j, 3:6] = same * b_sum[i].T - b_sum[i].T / num_imus
            blocks[i, 6:, j, 6:] = same * bb[i, :, j, :] - bb[i, :, j, :] / num_imus
    target = body_accel - body_accel.mean(axis=1, keepdims=True)
    rhs = np.zeros((num_imus, 9))
    rhs[:, :3] = np.einsum('qpmq->mp', (flat_w.T @ target.reshape(count, -1)).reshape(
        3, 3, num_imus, 3))
    rhs[:, 3:6] = target.sum(axis=0)
    rhs[:, 6:] = (module_accel * np.einsum('mqa,kmq->kma', rotations, target)).sum(axis=0)
    used = [0, 1, 2] + ([3, 4, 5] if estimate_biases else []) + [6, 7, 8]
    size = len(used)
    normal = blocks[:, used][:, :, :, used].reshape(num_imus * size, num_imus * size)
    rhs = rhs[:, used].reshape(-1)
    # Gauge of r and d: a penalty on their means, which the projected rows cannot see.
    gauge = np.zeros((size, size))
    gauge[:size - 3, :size - 3] = np.eye(size - 3) * np.trace(normal) / normal.shape[0]
    normal = normal + np.kron(np.full((num_imus, num_imus), 1.0 / num_imus), gauge)
    isotropic = np.tile(np.r_[np.zeros(size - 3), np.ones(3)], num_imus)
    normal = normal + np.outer(isotropic, isotropic) * np.trace(normal) / normal.shape[0]
    prior = np.zeros(size)
    prior[-3:] = 1.0
    prior = np.tile(prior, num_imus)
    num_extra = 0
    if extra is not None:
        # Further unknowns shared by all modules: prediction += extra @ weights, (K, M, 3, C).
        num_extra = extra.shape[3]
        projected = extra - extra.mean(axis=1, keepdims=True)
        cross = np.zeros((num_imus, 9, num_extra))
        # Sums over samples as matrix products (contracting sample and axis together).
        by_sample_axis = projected.transpose(0, 2, 1, 3).reshape(3 * count, -1)   # (k q, m c)
        cross[:, :3] = (regressor.reshape(3 * count, 3).T @ by_sample_axis).reshape(
            3, num_imus, num_extra).transpose(1, 0, 2)
        cross[:, 3:6] = projected.sum(axis=0)
        accel_products = module_accel.transpose(1, 2, 0) @ projected.transpose(1, 0, 2, 3).reshape(
            num_imus, count, 3 * num_extra)                                     # (m, a, q c)
        cross[:, 6:] = np.einsum('mqa,maqc->mac', rotations,
                                 accel_products.reshape(num_imus, 3, 3, num_extra))
        cross = cross[:, used].reshape(num_imus * size, num_extra)
        flat_extra = projected.reshape(-1, num_extra)
        normal = np.block([[normal, cross], [cross.T, flat_extra.T @ flat_extra]])
        rhs = np.r_[rhs, flat_extra.T @ target.reshape(-1)]
        prior = np.r_[prior, np.zeros(num_extra)]
    variance = initial_variance
    for _ in range(2):
        weighted = normal + np.diag(prior * correlation * variance / scale_factor_sigma ** 2)
        normal_inverse = _inverse(weighted, 'eqn.imualgorithm with scale factors')
        extra_weights = (normal_inverse @ rhs)[num_imus * size:]
        solution = (normal_inverse @ rhs)[:num_imus * size].reshape(num_imus, size)
        positions, scale_errors = solution[:, :3], solution[:, -3:]
        offsets = solution[:, 3:6] if estimate_biases else np.zeros((num_imus, 3))
        predicted = (np.swapaxes(regressor @ positions.T, 1, 2) + offsets
                     + np.einsum('mqa,kma->kmq', rotations, module_accel * scale_errors))
        if num_extra:
            predicted = predicted + extra @ extra_weights
        residual = target - (predicted - predicted.mean(axis=1, keepdims=True))
        variance = float((residual ** 2).mean() * 3 * count * num_imus
                         / (3 * count * num_imus - normal.shape[0]))
    module_variance = (residual ** 2).sum(axis=(0, 2)) / (3 * count - size)
    position_blocks = normal_inverse[:num_imus * size, :num_imus * size].reshape(
        num_imus, size, num_imus, size)
    covariance = correlation * module_variance[:, None, None] * np.stack(
        [position_blocks[i, :3, i, :3] for i in range(num_imus)])
    return (positions, offsets, scale_errors, covariance,
            np.sqrt((residual ** 2).mean(axis=(0, 2))), extra_weights)


def _total_inertia(positions, rotations, modules: ModuleSpec, payload_mass: float):
    """eqn.inertia_estimation0: I = sum_i I_i + I_p about the estimated CM (the GC, origin).

    Each module: its CM in body axes is r_i + R_i cm_offset, its inertia R_i I_own R_i^T moved
    there by the parallel-axis theorem. Payload: a thin flat uniform N-gon whose vertices are the
    mount points r_i + R_i mount_offset (i = 1..N) sorted by angle about the GC in the xy plane.
    """
    control, propelling = modules.control, modules.propelling
    masses = np.array([control.mass] + [propelling.mass] * (len(positions) - 1))
    own = np.stack([control.inertia] + [propelling.inertia] * (len(positions) - 1))
    cm_offsets = np.stack([control.cm_offset] + [propelling.cm_offset] * (len(positions) - 1))
    cms = positions + np.einsum('mij,mj->mi', rotations, cm_offsets)
    inertia = np.zeros((3, 3))
    for rotation, mass, own_inertia, cm in zip(rotations, masses, own, cms):
        inertia += parallel_axis(rotation @ own_inertia @ rotation.T, mass, cm)
    mounts = positions[1:] + rotations[1:] @ propelling.mount_offset
    order = np.argsort(np.arctan2(mounts[:, 1], mounts[:, 0]))
    payload_centroid, payload_inertia = polygon_inertia(mounts[order], payload_mass)
    return inertia + parallel_axis(payload_inertia, payload_mass, payload_centroid)


def configuration_matrix(rotor_positions: np.ndarray, drag_torque_ratios: np.ndarray,
                         mass: float, inertia: np.ndarray) -> np.ndarray:
    """eqn.stateAprime / eqn.dynamicmodel2: A = diag(m, I)^-1 A_u, (4, N).

    rotor_positions (N, 3) m relative to the CM, body axes; drag_torque_ratios (N,) m signed;
    mass kg; inertia (3, 3) kg m^2. A_u has the columns [1; r_y; -r_x; c_i].
    """
    thrust_torque = np.vstack([np.ones(len(rotor_positions)), rotor_positions[:, 1],
                               -rotor_positions[:, 0], drag_torque_ratios])
    return np.vstack([thrust_torque[:1] / mass, np.linalg.solve(inertia, thrust_torque[1:])])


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


def solve_calibration(stamps, gyro, accel, modules: ModuleSpec,
                      spin: Optional[Sequence[str]] = None,
                      options: Optional[CalibrationOptions] = None,
                      module_stamps=None) -> CalibrationResult:
    """Estimate the platform's geometry, mass, inertia and configuration matrix (Section IV).

    stamps (K,) s strictly increasing (the sets' ticks); gyro (K, M, 3) rad/s and accel
    (K, M, 3) m/s^2 specific force, module i in its own frame, M = N + 1 >= 5 (module 0 =
    control module); modules: the hardware the user knows; spin: 'cw'/'ccw' for modules 1..N
    (None = ``modules.spin``); module_stamps (K, M) s, each column strictly increasing: every
    sample's own stamp (an aggregated set holds samples up to half a tick off its tick; None =
    ``stamps`` for all modules). Each module is resampled onto the tick grid by its own stamps,
    shifted by its estimated time offset (options.estimate_time_offsets).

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

    The fit is measured, not judged: ``result.fit_ratios`` (each module's accelerometer residual
    over its noise floor); :func:`check_fit` is the verdict the tools apply.
    """
    options = CalibrationOptions() if options is None else options
    stamps, gyro, accel, module_stamps = _checked_recording(stamps, gyro, accel, module_stamps,
                                                            options)
    num_imus = gyro.shape[1]
    drag_torque_ratios = _signed_drag_ratios(modules, spin, num_imus - 1)
    bounds = _contiguous_segments(stamps, options.max_gap_s)
    num_gaps = len(bounds) - 1
    steps = np.diff(stamps)
    contiguous_steps = steps[steps <= options.max_gap_s]
    if options.sample_rate_hz is not None:
        rate_hz = options.sample_rate_hz
    elif contiguous_steps.size:
        # Gaps would bias the median of a recording that is mostly gaps.
        rate_hz = 1.0 / float(np.median(contiguous_steps))
    else:
        raise CalibrationInputError(f'stamps: all {steps.size} steps are gaps longer than '
                                    f'options.max_gap_s = {options.max_gap_s} s; 0.00 s of '
                                    f'contiguous data kept')
    accel_cutoff = (options.gyro_lowpass_hz if options.accel_lowpass_hz is None
                    else options.accel_lowpass_hz)
    for name, cutoff in (('gyro_lowpass_hz', options.gyro_lowpass_hz),
                         ('accel_lowpass_hz', accel_cutoff)):
        if cutoff >= 0.5 * rate_hz:
            raise CalibrationInputError(f'options.{name}: {cutoff} Hz is not below the Nyquist '
                                        f'frequency {0.5 * rate_hz:.3g} Hz of the samples')
    gyro_sos = butter(options.filter_order, options.gyro_lowpass_hz, fs=rate_hz, output='sos')
    accel_sos = butter(options.filter_order, accel_cutoff, fs=rate_hz, output='sos')
    # Drop one cutoff period at either end of each segment, where the zero-phase filter sees
    # its padding (less a round-off margin, so a median step of 0.01 s +- 1 ulp trims 25
    # samples at 4 Hz, not 26).
    edge = int(np.ceil(rate_hz / min(options.gyro_lowpass_hz, accel_cutoff) - 1e-6))
    shortest = max(2 * edge + 1, _filter_padding(gyro_sos) + 1, _filter_padding(accel_sos) + 1)
    kept_bounds = [(first, stop) for first, stop in bounds
                   if _uniform_count(stamps[first:stop], rate_hz) >= shortest]
    grids = [stamps[first] + np.arange(_uniform_count(stamps[first:stop], rate_hz)) / rate_hz
             for first, stop in kept_bounds]

    both = np.concatenate([gyro, accel], axis=2)

    def resampled(offsets):
        """[(gyro (G, M, 3), accel (G, M, 3))] per kept segment on its uniform grid."""
        segments = [_resample_modules(module_stamps[first:stop], both[first:stop], grid,
                                      offsets) for (first, stop), grid in zip(kept_bounds, grids)]
        return [(segment[:, :, :3], segment[:, :, 3:]) for segment in segments]

    time_offsets = np.zeros(num_imus)
    segments = resampled(time_offsets)
    kept_count = sum(segment_gyro.shape[0] - 2 * edge for segment_gyro, _ in segments)
    kept_duration_s = kept_count / rate_hz
    if kept_count < options.min_samples:
        raise CalibrationInputError(
            f'stamps: {kept_duration_s:.2f} s ({kept_count} samples at {rate_hz:.4g} Hz) kept in '
            f'{len(segments)} of {len(bounds)} segments split at {num_gaps} gaps longer than '
            f'options.max_gap_s = {options.max_gap_s} s, after trimming {edge / rate_hz:.3g} s '
            f'of filter transient at both ends of each; fewer than options.min_samples = '
            f'{options.min_samples}')
    # Module 0's frame is the body frame and its time offset is 0 by definition, so its gyro
    # measures the body rate before any R_i or offset is known; refusing here keeps a
    # motionless recording away from singular least squares.
    excitation = np.sqrt((np.concatenate([
        sosfiltfilt(gyro_sos, segment_gyro[:, 0], axis=0)[edge:-edge]
        for segment_gyro, _ in segments]) ** 2).mean(axis=0))
    weak = tuple(axis for axis, value in zip(AXES, excitation)
                 if value < options.min_excitation_rad_s)
    if weak:
        detail = ', '.join(f'{axis}: {excitation[AXES.index(axis)]:.3f} rad/s' for axis in weak)
        raise InsufficientExcitationError(
            f'insufficient rotation about the {"/".join(weak)} axis ({detail} RMS body rate, '
            f'need {options.min_excitation_rad_s} rad/s); turn the platform about every axis',
            weak, excitation)
    if options.estimate_time_offsets:
        # Linearised estimate: shift, then estimate what is left (a 10 ms offset converges in
        # two rounds to well under 0.1 ms).
        for _ in range(TIME_OFFSET_ROUNDS):
            time_offsets = time_offsets + _estimate_time_offsets(
                [segment_gyro for segment_gyro, _ in segments], gyro_sos, rate_hz, edge)
            segments = resampled(time_offsets)

    # eqn.modulerationmatrix on the low-passed gyros (the paper's 4 Hz).
    gyro_filtered = np.concatenate([sosfiltfilt(gyro_sos, segment_gyro, axis=0)[edge:-edge]
                                    for segment_gyro, _ in segments])
    rotations, gyro_offsets, module_gyro_residuals = _estimate_rotations(
        gyro_filtered, options.estimate_biases)

    # eqn.imualgorithm, one regression over the rows of all segments.
    correlation = _noise_correlation_factor(accel_sos, 20 * edge + 1)

    rows = [_position_rows(segment_gyro, segment_accel, rotations, accel_sos, rate_hz, edge)
            for segment_gyro, segment_accel in segments]
    body_accel = np.concatenate([accel_rows for _, accel_rows in rows])
    body_rates = [np.einsum('mij,kmj->ki', rotations, segment_gyro) / num_imus
                  for segment_gyro, _ in segments]

    def regression(correction):
        """W of all segments for the body rates corrected by ``correction`` (3, 3)."""
        return np.concatenate([_rate_regressor(rate @ correction.T, accel_sos, rate_hz, edge)
                               for rate in body_rates])

    regressor = regression(np.eye(3))
    positions, accel_offsets, covariance, module_accel_residuals = _estimate_positions(
        regressor, body_accel, options.estimate_biases, correlation)
    scale_errors = np.zeros((num_imus, 3))
    rate_scale = np.zeros((3, 3))
    if options.estimate_scale_factors:
        module_accel = np.einsum('mji,kmj->kmi', rotations, body_accel)   # R_i^T R_i a_i
        extra = None
        if options.estimate_rate_scale:
            # One Gauss-Newton step from G = 0 about the positions just found: the change of
            # W r_i per unit of each of G's six elements (numerical; W is cheap to rebuild). A
            # second step changed the positions by under 0.02 mm.
            step = 1e-4
            extra = np.stack([np.swapaxes((regression(np.eye(3) - step * basis) - regressor)
                                          @ positions.T, 1, 2) / step
                              for basis in SYMMETRIC_BASIS], axis=3)
        positions, accel_offsets, scale_errors, covariance, module_accel_residuals, weights = \
            _estimate_positions_with_scale(regressor, body_accel, module_accel, rotations,
                                           options.estimate_biases, correlation,
                                           options.scale_factor_sigma,
                                           float((module_accel_residuals ** 2).mean()),
                                           extra)
        if extra is not None:
            # The columns are W's change for the rates corrected by I - gamma_k basis_k.
            rate_scale = np.einsum('k,kij->ij', weights, SYMMETRIC_BASIS)
    # The r_i sum to zero by construction (the targets do); re-centre against round-off.
    positions = positions - positions.mean(axis=0)
    if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(covariance))):
        raise SingularCalibrationError('eqn.imualgorithm: the least squares gave non-finite '
                                       'positions (a degenerate recording)')

    # eqn.mass_estimation: m = m_0 + N m_prop + m_p.
    num_rotors = num_imus - 1
    payload_mass = modules.estimated_payload_mass(num_rotors)
    mass = modules.control.mass + num_rotors * modules.propelling.mass + payload_mass
    # eqn.inertia_estimation0 about the CM, estimated at the GC (r_cm ~ r_gc).
    inertia = _total_inertia(positions, rotations, modules, payload_mass)
    # eqn.stateAprime / eqn.dynamicmodel2 with the propelling IMUs as rotor positions.
    config_matrix = configuration_matrix(positions[1:], drag_torque_ratios, mass, inertia)

    gyro_biases = np.zeros((num_imus, 3))
    if options.estimate_biases:
        # c_i = b_0 - R_i b_i, so R_i b_i - mean_j R_j b_j = mean_j c_j - c_i.
        gyro_biases = gyro_offsets.mean(axis=0) - gyro_offsets
    return CalibrationResult(
        positions=positions, rotations=rotations, mass=float(mass), inertia=inertia,
        config_matrix=config_matrix, drag_torque_ratios=drag_torque_ratios,
        max_thrust=np.full(num_rotors, modules.propelling.max_thrust),
        excitation_rad_s=excitation,
        position_sigma=np.sqrt(np.trace(covariance, axis1=1, axis2=2)),
        accel_biases=accel_offsets, gyro_biases=gyro_biases,
        accel_residual_rms=float(np.sqrt((module_accel_residuals ** 2).mean())),
        gyro_residual_rms=float(np.sqrt((module_gyro_residuals[1:] ** 2).mean())),
        segments=len(segments), kept_duration_s=kept_duration_s, time_offsets_s=time_offsets,
        accel_scale_errors=scale_errors, rate_scale_error=rate_scale,
        module_accel_residuals=module_accel_residuals,
        module_accel_floors=accel_noise_floors(accel, accel_sos, options.min_accel_noise_std),
        module_gyro_residuals=module_gyro_residuals)
