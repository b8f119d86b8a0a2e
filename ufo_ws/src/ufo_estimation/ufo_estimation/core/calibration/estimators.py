"""The paper's estimators (Section IV): the module rotations from the gyros
(eqn.modulerationmatrix) and the IMU positions from the accelerometers (eqn.imualgorithm), with
our constant-bias extension (a bias column in each).

Arrays are indexed (sample k, module i, axis); units rad/s, m/s^2, m; body = module 0's frame.
"""

import numpy as np
from scipy.signal import sosfiltfilt

from .errors import ModuleFaultError, SingularCalibrationError
from .geometry import project_to_so3, skew
from .preprocessing import central_derivative


def averaged_body_rate(gyro: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """eqn.averagedangularvelocity: w_bar = mean_i R_i w_i (K, 3) rad/s, body axes, of the
    rates gyro (K, M, 3) rad/s in the module frames and rotations (M, 3, 3) module -> body."""
    return np.einsum('mij,kmj->ki', rotations, gyro) / gyro.shape[1]


def rate_regressor(body_rate: np.ndarray, accel_sos: np.ndarray, rate_hz: float,
                   edge: int) -> np.ndarray:
    """The regressor W = w_bar_x w_bar_x + w_bar_dot_x of eqn.imualgorithm (K - 2 edge, 3, 3)
    1/s^2 from one contiguous uniform segment of unfiltered body rates (K, 3) rad/s, through the
    accelerometers' filter, filter edges trimmed.

    Deviation: W is built from the unfiltered w_bar and then low-passed with the accelerometers'
    filter. W is quadratic in w, and LPF(w)xLPF(w)x != LPF(wxwx), so filtering w first biases r_i
    (0.1-0.5 mm on 0.2 m arms for 0.05-3 Hz hand motion); filtering W and R_i a_i with one linear
    zero-phase filter keeps the equation exact for noise-free data (< 0.01 mm). w_bar_dot:
    fourth-order central differences of w_bar; differentiation commutes with the filter, so this
    is the derivative of the filtered rate (second-order differences alone cost up to 0.8 mm at
    3 Hz).
    """
    rate_skew = skew(body_rate)
    regressor = rate_skew @ rate_skew + skew(central_derivative(body_rate, 1.0 / rate_hz))
    regressor = sosfiltfilt(accel_sos, regressor.reshape(-1, 9), axis=0).reshape(-1, 3, 3)
    return regressor[edge:-edge]


def segment_regressors(body_rates, correction: np.ndarray, accel_sos: np.ndarray,
                       rate_hz: float, edge: int) -> np.ndarray:
    """W of all segments, stacked: :func:`rate_regressor` of each segment's body rates (K_s, 3)
    rad/s corrected by ``correction`` (3, 3), w -> correction w."""
    return np.concatenate([rate_regressor(rate @ correction.T, accel_sos, rate_hz, edge)
                           for rate in body_rates])


def body_specific_forces(accel: np.ndarray, rotations: np.ndarray, accel_sos: np.ndarray,
                         edge: int) -> np.ndarray:
    """R_i a_i (K - 2 edge, M, 3) m/s^2, the right-hand side of eqn.imualgorithm, from one
    contiguous uniform segment of unfiltered accel (K, M, 3) m/s^2 (module frames) through the
    accelerometers' filter (the one W passes), filter edges trimmed."""
    body_accel = np.einsum('mij,kmj->kmi', rotations, sosfiltfilt(accel_sos, accel, axis=0))
    return body_accel[edge:-edge]


def estimate_rotations(gyro: np.ndarray, estimate_biases: bool):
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
    solution = solve_per_module(normal, rhs, 'eqn.modulerationmatrix (its rotation)')
    # "numerically scaled to impose the special orthogonality condition": nearest rotation.
    rotations = project_to_so3(np.swapaxes(solution[:, :3], 1, 2))
    rotations[0] = np.eye(3)
    body = np.einsum('mij,kmj->kmi', rotations, gyro)
    offsets = np.zeros((num_imus, 3))
    if estimate_biases:
        offsets = (gyro[:, :1] - body).mean(axis=0)
    residual = gyro[:, :1] - body - offsets
    return rotations, offsets, np.sqrt((residual ** 2).mean(axis=(0, 2)))


def solve_per_module(normal: np.ndarray, rhs: np.ndarray, equation: str) -> np.ndarray:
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


def inverse(normal: np.ndarray, equation: str) -> np.ndarray:
    """np.linalg.inv, a singular matrix a SingularCalibrationError naming ``equation``."""
    try:
        return np.linalg.inv(normal)
    except np.linalg.LinAlgError:
        raise SingularCalibrationError(
            f'{equation}: singular least squares (the recording does not determine the '
            f'positions; turn the platform about every axis)') from None


def estimate_positions(regressor: np.ndarray, body_accel: np.ndarray, estimate_biases: bool,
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
    normal_inverse = inverse(normal, 'eqn.imualgorithm')
    solution = rhs @ normal_inverse                                 # (M, 3 or 6), symmetric
    positions = solution[:, :3]
    offsets = solution[:, 3:] if estimate_biases else np.zeros_like(positions)
    residual = target - np.einsum('kij,mj->kmi', regressor, positions) - offsets
    dof = 3 * count - normal.shape[0]
    variance = (residual ** 2).sum(axis=(0, 2)) / dof                # (M,)
    covariance = correlation * variance[:, None, None] * normal_inverse[:3, :3]
    return positions, offsets, covariance, np.sqrt((residual ** 2).mean(axis=(0, 2)))
