"""Our extensions over the paper's equations (``CalibrationOptions``; ``paper()`` turns all off):
what real MPU9250-class IMUs read by a host do besides the rigid-body motion.

(1) Time: each module's read delay tau_i to module 0, estimated from the gyros
    (w_0(t) = L_i w_i(t) + c_i + tau_i w_0'(t), linear least squares, TIME_OFFSET_ROUNDS
    linearised rounds); the preprocessing shifts each module's stamps by it.
(3) Accelerometer biases and scale factors: d_i = R_i b_i and e_i solved jointly with the r_i in
    eqn.imualgorithm; a common isotropic scale error of all accelerometers cannot be told from a
    scaled geometry and is fixed at zero, the e_i carry a prior of ``scale_factor_sigma``.
(3b) The averaged rate's scale: w_bar = mean_i R_i w_i carries the modules' mean gyro scale
    error G (symmetric, body axes), which no gyro-to-gyro comparison sees; W's two terms scale
    differently with it (w x w x twice, w_dot x once), so eqn.imualgorithm sees it. Its six
    elements join the joint least squares through the derivative of W r_i, one Gauss-Newton
    step from G = 0 (on platform C with 1.5 % scale factors it took the position error from 1.5
    to 0.2 mm).
(2), the constant gyro and accelerometer bias columns, are part of the paper's estimators
(estimators.py); the relative gyro scale errors stay in the 3 x 3 least-squares solution of
eqn.modulerationmatrix, whose polar factor (the SO(3) projection) is R_i to second order in them.
"""

from typing import Optional

import numpy as np
from scipy.signal import sosfiltfilt

from .errors import ModuleFaultError
from .estimators import inverse, segment_regressors
from .preprocessing import central_derivative

# Linearised rounds of the time-offset estimate (a 10 ms offset converges in two to well under
# 0.1 ms).
TIME_OFFSET_ROUNDS = 2
# A basis of the symmetric 3 x 3 matrices: the six elements of the rate scale error G.
SYMMETRIC_BASIS = np.array([np.diag([1.0, 0.0, 0.0]), np.diag([0.0, 1.0, 0.0]),
                            np.diag([0.0, 0.0, 1.0]),
                            [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
                            [[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
                            [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]])


def estimate_time_offsets(gyro_segments, gyro_sos: np.ndarray, rate_hz: float,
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


def estimate_positions_with_scale(regressor: np.ndarray, body_accel: np.ndarray,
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

    regressor (K, 3, 3) 1/s^2 and body_accel (K, M, 3) m/s^2 as for estimate_positions;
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
        normal_inverse = inverse(weighted, 'eqn.imualgorithm with scale factors')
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


def rate_scale_sensitivity(body_rates, regressor: np.ndarray, positions: np.ndarray,
                           accel_sos: np.ndarray, rate_hz: float, edge: int) -> np.ndarray:
    """(K, M, 3, 6) m/s^2: the change of each module's prediction W r_i per unit of each of the
    six elements of the averaged rate's scale error G (SYMMETRIC_BASIS), about ``positions``
    (M, 3) m and G = 0: the ``extra`` columns of :func:`estimate_positions_with_scale` for one
    Gauss-Newton step. body_rates: the segments' w_bar (K_s, 3) rad/s; regressor (K, 3, 3) their
    stacked W."""
    # Numerical (W is cheap to rebuild); a column is W's change for the rates corrected by
    # I - step basis_k. A second Gauss-Newton step changed the positions by under 0.02 mm.
    step = 1e-4
    return np.stack([np.swapaxes((segment_regressors(body_rates, np.eye(3) - step * basis,
                                                     accel_sos, rate_hz, edge) - regressor)
                                 @ positions.T, 1, 2) / step
                     for basis in SYMMETRIC_BASIS], axis=3)
