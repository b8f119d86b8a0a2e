"""Thrust allocation within each module's limits (our extension of eqn.controlinput).

The paper allocates u = A_hat^+ v with the right pseudo-inverse and clips each thrust into its
range. On an irregular platform the minimum-norm u asks some modules for negative thrust (or more
than they have) even in hover, and clipping then breaks the torques: the vehicle flips. For
N > 4 the null space of A_hat gives other thrusts with the same wrench: :func:`allocate` finds
one inside [lower, upper] by redistribution (the "redistributed pseudo-inverse"): clamp the
module that is furthest out of its range, solve the remaining modules for what is left of v
(the closest thrusts to the pseudo-inverse's, so the null space is used), and repeat. When fewer
than four free modules remain, or their columns are rank deficient, v cannot be met within the
limits: :func:`_attitude_first` then gives way in a strict order, yaw first, then the collective,
roll and pitch last (the priorities of PX4's mixer desaturation and airmode: a vehicle that keeps
its attitude and its height keeps flying, one that yaws slowly does no harm). It is one linear
programme over all modules (HiGHS): the sum of each row's weighted |residual|, the rows
normalised to N (row / |row|), with weights PRIORITY_WEIGHTS a hundredfold apart. An L1 cost
is an exact penalty: a row gives way only once the rows before it are met or cannot be, however
large the error of a later row (a least squares would trade a 90 rad/s^2 yaw demand, a vehicle
that has yawed half a turn, against the collective and drop the vehicle: random platforms of
4-6 modules, docs/platforms.md). Among the thrusts of equal cost it takes the closest (L1) to
the pseudo-inverse's, clipped, so the split moves little from one step to the next.

The programme goes to HiGHS through its own Python API (highspy 1.16: one solver per thread,
the model passed as arrays, no presolve), not scipy's linprog (its HiGHS 1.8): the solve was a
fifth of linprog's 1.0-1.4 ms a call, its Python wrapper (input checks, the sparse conversion,
the options) the rest, on a light vehicle whose yaw gives way nearly every 150 Hz step (0.06 kg
scaled, seed 10: 8,146 calls in one flight, 9.9 s of it; 1.9 s through highspy). Through
highspy one call is 0.26-0.30 ms after other work (caches cold, as in the control loop;
0.10-0.12 ms in a row), N = 4-8, about 4x (10x) faster, with linprog's solutions within 2e-12 N
over 2,000 random saturated problems (scripts/bench_allocation.py).

Without saturation the result is exactly A_hat^+ v, bit for bit. :func:`bounded_thrusts` picks
between this and the paper's clipping (``allocation``: 'ours' or 'clip'), so the paper's
algorithm can be flown for comparison. Units: N for thrusts, v in the units of
eqn.dynamicmodel2 ([m/s^2, rad/s^2 x3]).
"""

import functools
import threading
from typing import NamedTuple

import highspy
import numpy as np

# Row weights of the fallback's L1 cost, rows [thrust, roll, pitch, yaw] normalised to N: roll
# and pitch, then the collective, then yaw, each a hundredfold before the next (strict order).
PRIORITY_WEIGHTS = np.array([1e2, 1e4, 1e4, 1.0])
# Weight of |u - the pseudo-inverse's u, clipped| (per N) among the thrusts of equal cost.
TIE_BREAK_WEIGHT = 1e-3
_BOUND_TOLERANCE = 1e-12     # N
_COLUMN_WISE = int(highspy.MatrixFormat.kColwise)   # passModel's array form takes ints
_MINIMISE = int(highspy.ObjSense.kMinimize)
_U_ENTRIES = 10                     # per column of u in the programme: 8 rows, 2 distances
_solvers = threading.local()        # a HiGHS instance per thread (not to be shared), made once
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
            return _attitude_first(a_hat, v, lower, upper, pseudo_inverse @ v)
        start = preferred[free]
        correction = np.linalg.lstsq(columns, remaining - columns @ start, rcond=None)[0]
        u = fixed.copy()
        u[free] = start + correction
    return np.clip(u, lower, upper)


def _attitude_first(a_hat, v, lower, upper, preferred) -> np.ndarray:
    """Thrusts (N,) N in [lower, upper] minimising sum_r w_r |a_r u - v_r| / |a_r| (w_r the
    PRIORITY_WEIGHTS, a_r the rows of a_hat (4, N), v (4,)) plus TIE_BREAK_WEIGHT |u -
    clip(preferred)|_1: v cannot be met in range (module docstring)."""
    num_rotors = a_hat.shape[1]
    norms = np.linalg.norm(a_hat, axis=1)
    rows, target = a_hat / norms[:, None], v / norms
    anchor = np.clip(preferred, lower, upper)
    programme = _programme(num_rotors)
    values = programme.values.copy()
    u_columns = values[:_U_ENTRIES * num_rotors].reshape(num_rotors, _U_ENTRIES)
    u_columns[:, :4], u_columns[:, 4:8] = rows.T, -rows.T
    solver = _solver()
    solver.passModel(programme.cost.size, programme.row_lower.size, values.size, _COLUMN_WISE,
                     _MINIMISE, 0.0, programme.cost, np.concatenate([lower, programme.slack_lower]),
                     np.concatenate([upper, programme.slack_upper]), programme.row_lower,
                     np.concatenate([target, -target, anchor, -anchor]), programme.starts,
                     programme.indices, values, programme.integrality)
    solver.run()
    if solver.getModelStatus() != highspy.HighsModelStatus.kOptimal:
        return anchor       # cannot happen (the anchor is feasible); never leave the range
    return np.clip(np.asarray(solver.getSolution().col_value[:num_rotors]), lower, upper)


class _Programme(NamedTuple):
    """What _attitude_first's programme of N rotors has whatever a_hat, v and the limits."""
    cost: np.ndarray            # (2N + 4,)
    slack_lower: np.ndarray     # (N + 4,) the bounds of t and d
    slack_upper: np.ndarray
    row_lower: np.ndarray       # (2N + 8,) -inf: every row is an upper bound
    starts: np.ndarray          # (2N + 5,) int32, column-wise sparse
    indices: np.ndarray         # int32 row of each entry
    values: np.ndarray          # the entries, those of u's columns left 0 for a_hat's rows
    integrality: np.ndarray     # (2N + 4,) int32 0: all continuous


@functools.lru_cache(maxsize=None)
def _programme(num_rotors: int) -> _Programme:
    """The structure of the programme for N = num_rotors: variables [u (N), t (4): the rows'
    |residual|, d (N): |u - anchor|], rows [rows u - t <= target (4), -rows u - t <= -target
    (4), u - d <= anchor (N), -u - d <= -anchor (N)], column-wise. The entries a_hat's rows
    make zero are kept (HiGHS drops them as linprog did: |entry| <= small_matrix_value)."""
    n = num_rotors
    u_rows = [np.r_[0:8, 8 + j, 8 + n + j] for j in range(n)]
    t_rows = [np.array([k, 4 + k]) for k in range(4)]
    d_rows = [np.array([8 + j, 8 + n + j]) for j in range(n)]
    columns = u_rows + t_rows + d_rows
    values = np.concatenate([np.r_[np.zeros(8), 1.0, -1.0]] * n + [np.array([-1.0, -1.0])]
                            * (4 + n))
    starts = np.cumsum([0] + [c.size for c in columns]).astype(np.int32)
    programme = _Programme(
        cost=np.concatenate([np.zeros(n), PRIORITY_WEIGHTS, np.full(n, TIE_BREAK_WEIGHT)]),
        slack_lower=np.zeros(4 + n), slack_upper=np.full(4 + n, np.inf),
        row_lower=np.full(8 + 2 * n, -np.inf), starts=starts,
        indices=np.concatenate(columns).astype(np.int32), values=values,
        integrality=np.zeros(2 * n + 4, dtype=np.int32))
    for array in programme:
        array.setflags(write=False)     # shared by every call (the cache)
    return programme


def _solver() -> highspy.Highs:
    """This thread's HiGHS instance, silent, dual simplex (as linprog(method='highs')) without
    presolve: on this programme of 2N + 4 variables presolve takes longer than the solve (0.42
    against 0.19 ms a call), and without it the thrusts are linprog's (presolve on) within 2e-12
    N (scripts/bench_allocation.py). Each call passes a whole new model, so
    nothing carries over from the last solve but the memory."""
    solver = getattr(_solvers, 'highs', None)
    if solver is None:
        solver = highspy.Highs()    # prints HiGHS's banner, once a process: output_flag is after
        solver.setOptionValue('output_flag', False)
        solver.setOptionValue('presolve', 'off')
        _solvers.highs = solver
    return solver
