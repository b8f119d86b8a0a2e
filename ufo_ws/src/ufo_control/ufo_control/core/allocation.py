"""Thrust allocation within each module's limits (our extension of eqn.controlinput).

The paper allocates u = A_hat^+ v with the right pseudo-inverse and clips each thrust into its
range. On an irregular platform the minimum-norm u asks some modules for negative thrust (or more
than they have) even in hover, and clipping then breaks the torques: the vehicle flips. For
N > 4 the null space of A_hat gives other thrusts with the same wrench: :func:`allocate` finds
one inside [lower, upper] by redistribution (the "redistributed pseudo-inverse"): clamp the
module that is furthest out of its range, solve the remaining modules for what is left of v
(the closest thrusts to the pseudo-inverse's, so the null space is used), and repeat. When fewer
than four free modules remain, or their columns are rank deficient, v cannot be met within the
limits: a bounded least squares over all modules (scipy's BVLS) weighs roll and pitch before
thrust and yaw (attitude first: a vehicle that keeps its attitude keeps flying).

Without saturation the result is exactly A_hat^+ v, bit for bit. :func:`bounded_thrusts` picks
between this and the paper's clipping (``allocation``: 'ours' or 'clip'), so the paper's
algorithm can be flown for comparison. Units: N for thrusts, v in the units of
eqn.dynamicmodel2 ([m/s^2, rad/s^2 x3]).
"""

import numpy as np
from scipy.optimize import lsq_linear

# Row weights of the fallback least squares: roll and pitch torque, then thrust, then yaw.
PRIORITY_WEIGHTS = np.array([3.0, 10.0, 10.0, 1.0])
_BOUND_TOLERANCE = 1e-12     # N
# 'ours': allocate (the null space); 'clip': the paper's A_hat^+ v clipped into each range
ALLOCATIONS = ('ours', 'clip')


def bounded_thrusts(allocation: str, a_hat: np.ndarray, pseudo_inverse: np.ndarray,
                    v: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Thrusts (N,) N within [lower, upper] for the wrench v (4,): :func:`allocate` for
    allocation 'ours', the paper's A_hat^+ v clipped to each rotor's range for 'clip' (the
    torques are then what the clipping leaves). Arguments as :func:`allocate`'s; the caller
    checks ``allocation`` (one of ALLOCATIONS)."""
    if allocation == 'clip':
        return np.clip(pseudo_inverse @ v, lower, upper)
    return allocate(a_hat, pseudo_inverse, v, lower, upper)


def allocate(a_hat: np.ndarray, pseudo_inverse: np.ndarray, v: np.ndarray,
             lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Thrusts (N,) N with a_hat @ u = v (4,) and lower <= u <= upper (each (N,) N) when the
    redistribution finds them, else the attitude-first compromise (module docstring).
    a_hat (4, N) and its right pseudo-inverse (N, 4) as the controller keeps them. The caller
    checks shapes and finiteness (the controller does, at 150 Hz)."""
    u = pseudo_inverse @ v
    if np.all(u >= lower - _BOUND_TOLERANCE) and np.all(u <= upper + _BOUND_TOLERANCE):
        return u
    num_rotors = u.size
    free = np.ones(num_rotors, dtype=bool)
    fixed = np.zeros(num_rotors)
    preferred = u       # the pseudo-inverse's thrusts: the free modules stay as close as they can
    for _ in range(num_rotors):
        below, above = lower - u, u - upper
        violation = np.where(free, np.maximum(below, above), -np.inf)
        worst = int(np.argmax(violation))
        if violation[worst] <= _BOUND_TOLERANCE:
            return np.clip(u, lower, upper)
        free[worst] = False
        fixed[worst] = lower[worst] if below[worst] > 0 else upper[worst]
        remaining = v - a_hat[:, ~free] @ fixed[~free]
        columns = a_hat[:, free]
        if columns.shape[1] < 4 or np.linalg.matrix_rank(columns) < 4:
            return _attitude_first(a_hat, v, lower, upper)
        start = preferred[free]
        correction = np.linalg.lstsq(columns, remaining - columns @ start, rcond=None)[0]
        u = fixed.copy()
        u[free] = start + correction
    return np.clip(u, lower, upper)


def _attitude_first(a_hat, v, lower, upper) -> np.ndarray:
    """Bounded weighted least squares over every module: v cannot be met in range."""
    weights = PRIORITY_WEIGHTS[:, None]
    return lsq_linear(weights * a_hat, PRIORITY_WEIGHTS * v, bounds=(lower, upper),
                      method='bvls').x
