#!/usr/bin/env python3
"""The attitude-first allocation's linear programme (ufo_control.core.allocation._attitude_first,
highspy) against the same programme through scipy's linprog(method='highs') that it replaced:

1. equivalence over random saturated problems: 4-12 rotor A-hat like the platforms' (row 0 the
   collective ~1/m, rows 1-3 the torque arms over the inertia, the yaw row from the rotors'
   drag, a calibration's error on top), v with a large yaw demand or a collective beyond the
   range, thrusts in [0, T_max]; only the problems on which allocate() falls back to the LP.
   Both solutions' L1 cost (the module docstring's) must agree within 1e-9 relative, the
   thrusts within 1e-6 N; a tie between vertices of equal cost may pick another one (counted
   apart).
2. per-call time of both (median, p99, microseconds) for N = 4 and 8, interleaved (each call
   after one of the other: as in the control loop, caches cold, both under the same load) and
   in blocks (each solver's code hot).

Run: . scripts/env.sh && python scripts/bench_allocation.py [--problems K] [--seed S]
"""

import argparse
import time

import numpy as np
from scipy.optimize import linprog

from ufo_common.core.constants import GRAVITY
from ufo_control.core import allocation
from ufo_control.core.allocation import PRIORITY_WEIGHTS, TIE_BREAK_WEIGHT

COST_TOLERANCE = 1e-9   # relative
THRUST_TOLERANCE = 1e-6  # N


def scipy_attitude_first(a_hat, v, lower, upper, preferred) -> np.ndarray:
    """The programme as allocation._attitude_first posed it to scipy's linprog up to 0079bf6."""
    num_rotors = a_hat.shape[1]
    norms = np.linalg.norm(a_hat, axis=1)
    rows, target = a_hat / norms[:, None], v / norms
    anchor = np.clip(preferred, lower, upper)
    cost = np.concatenate([np.zeros(num_rotors), PRIORITY_WEIGHTS,
                           np.full(num_rotors, TIE_BREAK_WEIGHT)])
    eye, zeros_t, zeros_d = np.eye(num_rotors), np.zeros((num_rotors, 4)), np.zeros((4, num_rotors))
    residual = np.hstack([rows, -np.eye(4), zeros_d])
    distance = np.hstack([eye, zeros_t, -eye])
    inequalities = np.vstack([residual, np.hstack([-rows, -np.eye(4), zeros_d]), distance,
                              np.hstack([-eye, zeros_t, -eye])])
    bounds_rhs = np.concatenate([target, -target, anchor, -anchor])
    bounds = ([(lo, hi) for lo, hi in zip(lower, upper)] + [(0.0, None)] * (4 + num_rotors))
    result = linprog(cost, A_ub=inequalities, b_ub=bounds_rhs, bounds=bounds, method='highs')
    if result.status != 0:
        return anchor
    return np.clip(result.x[:num_rotors], lower, upper)


def l1_cost(a_hat, v, lower, upper, preferred, u) -> float:
    """The programme's objective at thrusts u (module docstring of allocation)."""
    norms = np.linalg.norm(a_hat, axis=1)
    residual = np.abs(a_hat @ u - v) / norms
    return float(PRIORITY_WEIGHTS @ residual
                 + TIE_BREAK_WEIGHT * np.abs(u - np.clip(preferred, lower, upper)).sum())


def random_a_hat(rng: np.random.Generator, num_rotors: int):
    """(A-hat (4, N) [1/kg, 1/(kg m^2) x3 ... as eqn.dynamicmodel2], T_max N): rotors on a ring
    of irregular angles and radii, tilted up to 15 deg, spinning either way, the inertia of a
    payload of that size, then a calibration's error (the yaw row the most)."""
    mass = rng.uniform(0.06, 3.0)
    radius = rng.uniform(0.08, 0.4)
    angles = np.sort(rng.uniform(0.0, 2 * np.pi, num_rotors))
    positions = np.stack([radius * rng.uniform(0.6, 1.0, num_rotors) * np.cos(angles),
                          radius * rng.uniform(0.6, 1.0, num_rotors) * np.sin(angles),
                          rng.uniform(-0.03, 0.03, num_rotors)], axis=1)
    tilt, heading = rng.uniform(0.0, np.radians(15.0), num_rotors), rng.uniform(0, 2 * np.pi,
                                                                                num_rotors)
    axes = np.stack([np.sin(tilt) * np.cos(heading), np.sin(tilt) * np.sin(heading),
                     np.cos(tilt)], axis=1)
    spin = np.where(np.arange(num_rotors) % 2 == 0, 1.0, -1.0) * rng.choice([1.0, -1.0])
    drag_ratio = rng.uniform(0.01, 0.03)            # m: yaw torque per N of thrust
    torques = np.cross(positions, axes) + spin[:, None] * drag_ratio * axes
    inertia = mass * radius ** 2 * np.array([rng.uniform(0.2, 0.6), rng.uniform(0.2, 0.6),
                                             rng.uniform(0.4, 1.0)])
    a_hat = np.vstack([axes[:, 2] / mass, (torques / inertia).T])
    a_hat[1:3] *= rng.uniform(0.8, 1.2, (2, 1))
    a_hat[3] *= rng.uniform(0.3, 2.0)
    a_hat += rng.normal(0.0, 0.02, a_hat.shape) * np.abs(a_hat).mean(axis=1, keepdims=True)
    thrust_max = mass * GRAVITY / (num_rotors * rng.uniform(0.3, 0.85))
    return a_hat, thrust_max


def random_demand(rng: np.random.Generator, a_hat: np.ndarray, thrust_max: float) -> np.ndarray:
    """v (4,) [m/s^2, rad/s^2 x3]: hover plus an attitude demand, and a large yaw demand or a
    collective beyond the range (or both)."""
    v = np.array([GRAVITY * rng.uniform(0.8, 1.3), *rng.normal(0.0, 5.0, 2), rng.normal(0.0, 3.0)])
    kind = rng.integers(3)
    if kind in (0, 2):
        v[3] = rng.choice([1.0, -1.0]) * rng.uniform(5.0, 100.0)
    if kind in (1, 2):
        v[0] = a_hat[0].sum() * thrust_max * rng.uniform(1.02, 2.0)
    return v


def saturated_problems(rng: np.random.Generator, count: int, rotor_counts) -> list:
    """``count`` problems (a_hat, v, lower, upper, preferred) on which allocate() falls back
    to the LP (the arguments it passes to _attitude_first)."""
    problems = []
    real = allocation._attitude_first

    def record(*arguments):
        problems.append(tuple(np.array(a) for a in arguments))
        return real(*arguments)

    allocation._attitude_first = record
    try:
        while len(problems) < count:
            num_rotors = int(rng.choice(rotor_counts))
            a_hat, thrust_max = random_a_hat(rng, num_rotors)
            pseudo_inverse = np.linalg.pinv(a_hat)
            allocation.allocate(a_hat, pseudo_inverse, random_demand(rng, a_hat, thrust_max),
                                np.zeros(num_rotors), np.full(num_rotors, thrust_max))
    finally:
        allocation._attitude_first = real
    return problems[:count]


def equivalence(problems) -> None:
    identical = within = ties = different = 0
    worst_cost = worst_thrust = worst_tie = 0.0
    for index, problem in enumerate(problems):
        old, new = scipy_attitude_first(*problem), allocation._attitude_first(*problem)
        cost_old, cost_new = l1_cost(*problem, old), l1_cost(*problem, new)
        cost_error = abs(cost_new - cost_old) / max(abs(cost_old), 1e-12)
        thrust_error = float(np.abs(new - old).max())
        worst_cost = max(worst_cost, cost_error)
        if np.array_equal(old, new):
            identical += 1
        elif cost_error <= COST_TOLERANCE and thrust_error <= THRUST_TOLERANCE:
            within += 1
            worst_thrust = max(worst_thrust, thrust_error)
        elif cost_error <= COST_TOLERANCE:
            ties += 1
            worst_tie = max(worst_tie, thrust_error)
        else:
            different += 1
            worst_thrust = max(worst_thrust, thrust_error)
            print(f'different: problem {index} (N = {problem[0].shape[1]}): cost {cost_old:.12g} '
                  f'(linprog) vs {cost_new:.12g}, relative {cost_error:.2e}; thrusts '
                  f'{thrust_error:.2e} N apart')
    print(f'{len(problems)} saturated problems (N 4-12): {identical} identical, {within} within '
          f'{THRUST_TOLERANCE:g} N and {COST_TOLERANCE:g} of the cost (largest thrust difference '
          f'{worst_thrust:.2e} N), {ties} ties (equal cost, another vertex: largest thrust '
          f'difference {worst_tie:.2e} N), {different} different; largest relative cost '
          f'difference {worst_cost:.2e}')


def timing(problems, num_rotors: int, repeats: int) -> None:
    """Per-call times, two ways: interleaved (each call after one of the other solver, as a
    call in the control loop comes after other work: caches cold) and in blocks (the same
    solver over all problems in a row: its code hot, a bound of what it can do)."""
    chosen = [p for p in problems if p[0].shape[1] == num_rotors]
    solvers = (('scipy linprog', scipy_attitude_first), ('highspy', allocation._attitude_first))
    for layout in ('interleaved', 'in blocks'):
        times = {name: [] for name, _ in solvers}
        for _ in range(repeats):
            order = ([(p, s) for p in chosen for s in solvers] if layout == 'interleaved'
                     else [(p, s) for s in solvers for p in chosen])
            for problem, (name, solve) in order:
                start = time.perf_counter()
                solve(*problem)
                times[name].append(time.perf_counter() - start)
        medians = {}
        for name, samples in times.items():
            samples = np.array(samples) * 1e6
            medians[name] = np.median(samples)
            print(f'N = {num_rotors:2d} {layout:11s} {name:14s} median {medians[name]:7.1f} us  '
                  f'p99 {np.percentile(samples, 99):7.1f} us  ({samples.size} calls)')
        speed_up = medians['scipy linprog'] / medians['highspy']
        print(f'N = {num_rotors:2d} {layout:11s} speed-up of the median {speed_up:.1f}x')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--problems', type=int, default=2000)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--repeats', type=int, default=3, help='timing passes over the problems')
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    equivalence(saturated_problems(rng, args.problems, np.arange(4, 13)))
    for num_rotors in (4, 8):
        timing(saturated_problems(rng, 200, [num_rotors]), num_rotors, args.repeats)


if __name__ == '__main__':
    main()
