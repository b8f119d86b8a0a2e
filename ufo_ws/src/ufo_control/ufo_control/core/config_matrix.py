"""What an adapted A-hat says about the vehicle: its mass and where its centre of mass is.

The calibration guesses the payload mass (the paper: 50 g per module) and puts the CM at the
geometric centre (GC) of the IMUs; in flight eqn.adaptivelaw corrects A-hat. By
eqn.dynamicmodel2, column i of A is diag(m, I)^-1 [1; r_y,i; -r_x,i; c_i] with r_i the rotor's
position from the CM, so row 0 gives the mass and, with the calibrated inertia, rows 1-2 give
r_i: the CM sits at the mean of (rotor position from the GC) - r_i. The adaptation also absorbs
inertia errors into rows 1-3, so the CM read this way is an estimate, not an identity.

Units: kg, m, kg m^2; body axes (FLU, the control module's IMU frame).
"""

import numpy as np
from ufo_common.core.arrays import checked_array


class ConfigMatrixError(ValueError):
    """A-hat, the inertia or the rotor positions are malformed; the message names them."""


def _a_hat(value) -> np.ndarray:
    shape = np.shape(value)
    if len(shape) != 2 or shape[0] != 4 or shape[1] < 4:
        raise ConfigMatrixError(f'a_hat: expected shape (4, N) with N >= 4, got {shape}')
    return checked_array(value, 'a_hat', shape, ConfigMatrixError)


def mass_from_a_hat(a_hat) -> float:
    """The mass, kg, A-hat (4, N) implies: 1 / the mean of its first row (each entry is 1/m)."""
    a_hat = _a_hat(a_hat)
    thrust_row = a_hat[0]
    if not np.all(thrust_row > 0):
        raise ConfigMatrixError('a_hat: its first row (1/m per rotor) must be positive')
    return float(1.0 / thrust_row.mean())


def cm_from_a_hat(a_hat, inertia, rotor_positions) -> np.ndarray:
    """The CM's horizontal position (2,) m from the GC that A-hat (4, N) implies, given the
    inertia (3, 3) kg m^2 and the rotors' positions from the GC (N, 3) m (the calibrated IMU
    positions of the propelling modules)."""
    a_hat = _a_hat(a_hat)
    num_rotors = a_hat.shape[1]
    inertia = checked_array(inertia, 'inertia', (3, 3), ConfigMatrixError)
    rotor_positions = checked_array(rotor_positions, 'rotor_positions', (num_rotors, 3),
                                    ConfigMatrixError)
    arms = inertia @ a_hat[1:]           # rows [r_y; -r_x; c] per rotor
    from_cm = np.stack([-arms[1], arms[0]], axis=1)
    return (rotor_positions[:, :2] - from_cm).mean(axis=0)
