"""Rigid-body formulas the calibration and the simulator share: the parallel-axis theorem and
the configuration matrix A of eqn.dynamicmodel2.

Units: kg, m, kg m^2; vectors in body axes (FLU). The rotors thrust along the body z axis: every
module is mounted upright (its rotation about the body is a yaw), as in the paper.
"""

import numpy as np


def parallel_axis(inertia: np.ndarray, mass: float, offset: np.ndarray) -> np.ndarray:
    """Inertia (3, 3) kg m^2 about a point, from the inertia (3, 3) about the CM of a body of
    ``mass`` kg and the CM's ``offset`` (3,) m from that point: I + m (|d|^2 E - d d^T). A
    negative mass moves an inertia the other way (from the point back to the CM)."""
    return inertia + mass * (offset @ offset * np.eye(3) - np.outer(offset, offset))


def thrust_torque_matrix(rotor_positions: np.ndarray,
                         drag_torque_ratios: np.ndarray) -> np.ndarray:
    """eqn.stateAprime: A_u (4, N), the body z force and the body torques (N, N m) per N of
    each rotor's thrust: column [1; r_y; -r_x; c_i].

    rotor_positions (N, 3) m relative to the CM; drag_torque_ratios (N,) m, signed by spin.
    """
    return np.vstack([np.ones(len(rotor_positions)), rotor_positions[:, 1],
                      -rotor_positions[:, 0], drag_torque_ratios])


def configuration_matrix(rotor_positions: np.ndarray, drag_torque_ratios: np.ndarray,
                         mass: float, inertia: np.ndarray) -> np.ndarray:
    """eqn.dynamicmodel2: A = diag(m, I)^-1 A_u (4, N), the vertical acceleration (m/s^2) and the
    angular accelerations (rad/s^2) per N of each rotor's thrust.

    rotor_positions (N, 3) m relative to the CM, body axes; drag_torque_ratios (N,) m signed;
    mass kg; inertia (3, 3) kg m^2 about the CM.
    """
    thrust_torque = thrust_torque_matrix(rotor_positions, drag_torque_ratios)
    return np.vstack([thrust_torque[:1] / mass, np.linalg.solve(inertia, thrust_torque[1:])])
