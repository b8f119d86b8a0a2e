"""Geometry and dynamics of the calibration: rotations (skew, SO(3) projection), the payload
polygon, and the mass, inertia and configuration matrix A from the estimated IMU poses and the
module hardware (paper Section IV-C).

Units: m, kg, kg m^2; body axes (module 0's frame), positions relative to the GC of the IMUs.
"""

import numpy as np

from ufo_common.core.modules import ModuleSpec, ModuleSpecError, parse_spin
from ufo_common.core.rigid_body import configuration_matrix, parallel_axis

from .errors import CalibrationInputError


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


def signed_drag_ratios(modules: ModuleSpec, spin, num_rotors: int) -> np.ndarray:
    """(N,) m: the modules' drag torque ratio signed by each rotor's spin ('cw'/'ccw' for modules
    1..N; None = ``modules.spin``); CalibrationInputError naming ``spin`` when unusable."""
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


def total_inertia(positions, rotations, modules: ModuleSpec, payload_mass: float):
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


def platform_dynamics(positions: np.ndarray, rotations: np.ndarray, modules: ModuleSpec,
                      drag_torque_ratios: np.ndarray):
    """(mass kg, inertia (3, 3) kg m^2, A (4, N)) of the platform from the estimated IMU
    positions (M, 3) m and rotations (M, 3, 3) and the module hardware; drag_torque_ratios (N,) m
    signed."""
    # eqn.mass_estimation: m = m_0 + N m_prop + m_p.
    num_rotors = len(positions) - 1
    payload_mass = modules.estimated_payload_mass(num_rotors)
    mass = modules.control.mass + num_rotors * modules.propelling.mass + payload_mass
    # eqn.inertia_estimation0 about the CM, estimated at the GC (r_cm ~ r_gc).
    inertia = total_inertia(positions, rotations, modules, payload_mass)
    # eqn.stateAprime / eqn.dynamicmodel2 with the propelling IMUs as rotor positions.
    return mass, inertia, configuration_matrix(positions[1:], drag_torque_ratios, mass, inertia)
