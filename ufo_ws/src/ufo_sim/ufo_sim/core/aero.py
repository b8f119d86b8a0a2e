"""Rotor and body aerodynamics of the hardware sim profile: arrays in, arrays out, SI units.

Models (docs/sim_profiles.md gives the sizes and sources):
- rotor drag (blade flapping and induced drag, the H-force): H_i = -k_H sqrt(T_i) v_perp,i,
  linear in the hub's airspeed across the rotor axis and in the rotor speed (omega ~ sqrt(T)),
  the form of Kai et al. 2017 and rotorpy; Faessler et al. 2018 identify its sum at hover;
- induced inflow: at a fixed command a rotor climbing at v_axial (along its axis, relative to
  the air) loses thrust, T = T_0 (1 - kappa v_axial / v_h), v_h = sqrt(T_0 / (2 rho A)) the hover
  induced velocity (momentum theory) and kappa = s / (1 + s), s = sigma a / (16 lambda_h), from
  linearising blade-element momentum theory about hover; valid for |v_axial| << v_h (0.3 m/s
  against v_h ~ 7 m/s here), clipped to [0.5, 1.5] (no vortex ring state);
- parasitic drag of the body and payload: F = -1/2 rho C_d A_j |v| v_j per body axis j.
"""

import math
from typing import Optional

import numpy as np
from ufo_common.core.arrays import checked_array

AIR_DENSITY = 1.225               # kg/m^3, ISA sea level
INFLOW_FACTOR_LIMITS = (0.5, 1.5)  # the linear inflow model is not trusted beyond


class AeroError(ValueError):
    """Bad aerodynamic arguments; the message names the argument."""


def rotor_drag_force(hub_airspeed: np.ndarray, thrust: np.ndarray, axes: np.ndarray,
                     coefficient: float) -> np.ndarray:
    """(N,3) H-force of each rotor, N, in the frame of the inputs.

    hub_airspeed: (N,3) m/s, each rotor hub's velocity relative to the air; thrust: (N,) N;
    axes: (N,3) unit rotor axes; coefficient: k_H, N/(m/s)/sqrt(N), >= 0. The force opposes
    the airspeed's component across the rotor axis.
    """
    thrust = np.asarray(thrust, dtype=float)
    num_rotors = thrust.shape[0] if thrust.ndim == 1 else -1
    hub_airspeed = checked_array(hub_airspeed, 'hub_airspeed', (num_rotors, 3), AeroError)
    axes = checked_array(axes, 'axes', (num_rotors, 3), AeroError)
    if not np.isfinite(coefficient) or coefficient < 0.0:
        raise AeroError(f'coefficient: must be >= 0, got {coefficient}')
    return rotor_drag_unchecked(hub_airspeed, thrust, axes, coefficient)


def rotor_drag_unchecked(hub_airspeed: np.ndarray, thrust: np.ndarray, axes: np.ndarray,
                         coefficient: float, axial: Optional[np.ndarray] = None) -> np.ndarray:
    """rotor_drag_force without its checks, for a physics step's loop over float arrays it
    checked once (the checks cost as much as the formula). ``axial``: (N,) m/s, the hubs'
    airspeeds along their axes (axial_airspeed) when the caller has them already."""
    if axial is None:
        axial = axial_airspeed(hub_airspeed, axes)
    across = hub_airspeed - axial[:, None] * axes
    return -coefficient * np.sqrt(np.maximum(thrust, 0.0))[:, None] * across


def axial_airspeed(hub_airspeed: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """(N,) m/s, each hub's airspeed (N,3) along its unit rotor axis (N,3)."""
    return np.einsum('ij,ij->i', hub_airspeed, axes)


def hover_induced_velocity(thrust: np.ndarray, disc_area_m2: float) -> np.ndarray:
    """(N,) m/s, v_h = sqrt(T / (2 rho A)) of each rotor's thrust (N,) N (momentum theory)."""
    return np.sqrt(np.maximum(np.asarray(thrust, dtype=float), 0.0)
                   / (2.0 * AIR_DENSITY * disc_area_m2))


def inflow_thrust_factor(axial_airspeed: np.ndarray, thrust: np.ndarray, disc_area_m2: float,
                         sensitivity: float) -> np.ndarray:
    """(N,) T / T_0 of rotors climbing at ``axial_airspeed`` (N,) m/s (along the rotor axis,
    relative to the air; > 0 climbing) with static thrust ``thrust`` (N,) N: 1 - kappa
    v_axial / v_h, clipped to INFLOW_FACTOR_LIMITS; 1 for a rotor without thrust."""
    axial_airspeed = np.asarray(axial_airspeed, dtype=float)
    thrust = np.asarray(thrust, dtype=float)
    if axial_airspeed.shape != thrust.shape:
        raise AeroError(f'axial_airspeed: expected shape {thrust.shape}, got '
                        f'{axial_airspeed.shape}')
    return inflow_factor_unchecked(axial_airspeed, thrust, disc_area_m2, sensitivity)


def inflow_factor_unchecked(axial_airspeed: np.ndarray, thrust: np.ndarray, disc_area_m2: float,
                            sensitivity: float) -> np.ndarray:
    """inflow_thrust_factor without its checks, for a physics step's loop over float arrays of
    one shape."""
    induced = hover_induced_velocity(thrust, disc_area_m2)
    ratio = np.divide(axial_airspeed, induced, out=np.zeros(induced.shape), where=induced > 0.0)
    # np.clip's own values, without its wrapper (a third of this function's time)
    return np.minimum(np.maximum(1.0 - sensitivity * ratio, INFLOW_FACTOR_LIMITS[0]),
                      INFLOW_FACTOR_LIMITS[1])


def parasitic_drag_force(airspeed: np.ndarray, drag_areas_m2: np.ndarray) -> np.ndarray:
    """(3,) N, quadratic drag -1/2 rho |v| C_d A_j v_j of a body moving at ``airspeed`` (3,) m/s
    relative to the air, with C_d A per axis ``drag_areas_m2`` (3,) m^2, same frame."""
    airspeed = checked_array(airspeed, 'airspeed', (3,), AeroError)
    return parasitic_drag_unchecked(airspeed, np.asarray(drag_areas_m2))


def parasitic_drag_unchecked(airspeed: np.ndarray, drag_areas_m2: np.ndarray) -> np.ndarray:
    """parasitic_drag_force without its checks, for a physics step's loop over float arrays."""
    speed = math.sqrt(airspeed.dot(airspeed))      # np.linalg.norm's value, without its wrapper
    return -0.5 * AIR_DENSITY * speed * drag_areas_m2 * airspeed


def box_drag_areas(half_extents: np.ndarray, drag_coefficient: float) -> np.ndarray:
    """(3,) m^2, C_d A_j of boxes with ``half_extents`` (K,3) m, axis-aligned: the sum over the
    boxes of their faces normal to each axis (overlaps and shielding ignored: an upper bound)."""
    size = 2.0 * np.asarray(half_extents, dtype=float).reshape(-1, 3)
    faces = np.stack([size[:, 1] * size[:, 2], size[:, 0] * size[:, 2],
                      size[:, 0] * size[:, 1]], axis=1)
    return drag_coefficient * faces.sum(axis=0)
