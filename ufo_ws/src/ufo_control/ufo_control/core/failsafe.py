"""Dead reckoning for the failsafe landing when the mocap goes stale."""

import numpy as np

GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])  # m/s^2, world ENU


class InertialDeadReckoning:
    """Propagates the reference point's position and velocity with the control module's IMU.

    Starts from the last mocap estimate: ``position`` (3,) m and ``velocity`` (3,) m/s, world ENU.
    Only meant for the few seconds of a failsafe landing: accelerometer bias makes it drift
    quadratically (0.05 m/s^2 of bias is 0.2 m after 3 s).
    """

    def __init__(self, position: np.ndarray, velocity: np.ndarray):
        self._position = np.array(position, dtype=float).reshape(3)
        self._velocity = np.array(velocity, dtype=float).reshape(3)
        if not (np.all(np.isfinite(self._position)) and np.all(np.isfinite(self._velocity))):
            raise ValueError('dead reckoning needs a finite initial position and velocity')

    def propagate(self, dt: float, rotation: np.ndarray, specific_force: np.ndarray):
        """Advance by ``dt`` s with world-from-body ``rotation`` (3, 3) and the accelerometer's
        ``specific_force`` (3,) m/s^2, body frame. Returns copies of (position, velocity)."""
        acceleration = rotation @ specific_force + GRAVITY_WORLD
        self._position += self._velocity * dt + 0.5 * acceleration * dt * dt
        self._velocity += acceleration * dt
        return self._position.copy(), self._velocity.copy()
