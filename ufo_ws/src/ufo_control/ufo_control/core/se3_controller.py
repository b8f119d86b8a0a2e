"""A geometric tracking controller on SE(3) (Lee, Leok and McClamroch 2010), ROS-free: the
baseline our adaptive controller is measured against (issue 9).

Frames and units as core.controller: world ENU (z up), body FLU, R world-from-body, omega body
rad/s, SI units. The vehicle model is the same A-hat (4, N) of eqn.dynamicmodel2, read as
[f / m; omega'] = A u: row 0 the specific collective thrust along k_hat (m/s^2), rows 1-3 the
angular acceleration (rad/s^2) of rotor thrusts u (N,) N. The law (Lee et al., eqns. 15-16, in
ENU, per unit mass and per unit inertia so that it needs only A-hat):

    e_x = P - P_d, e_v = P' - P_d'
    a = -k_x e_x - k_v e_v + g e_z + P_d''          desired specific force, world, m/s^2
    f = a . k_hat                                     collective: a projected on the body z axis
    b_3d = a / |a|, b_2d = b_3d x b_1c / |b_3d x b_1c|, b_1d = b_2d x b_3d,
        b_1c = [cos psi_d, sin psi_d, 0]              R_d = [b_1d, b_2d, b_3d]
    Omega_d: from the jerk, h = (P_d''' - (b_3d . P_d''') b_3d) / |a|,
        Omega_d = [-h . b_2d, h . b_1d, psi_d' (b_3d . e_z)]   (Mellinger and Kumar 2011)
    e_R = vee(R_d^T R - R^T R_d) / 2, e_Omega = Omega - R^T R_d Omega_d
    omega'_cmd = -k_R e_R - k_Omega e_Omega - Omega x (R^T R_d Omega_d)
    u = A_hat^+ [f; omega'_cmd], within [min_thrust, max_thrust] through core.allocation.

Deviations from the paper's law, and why: per unit inertia (A-hat has I^-1 and the moment arms
only, not I itself), so the gyroscopic term Omega x J Omega and the Omega_d' feed-forward are
left out (both second order at hover and at the helix's rates, < 1 rad/s); no adaptation (the
textbook law: it flies the A-hat it is given, the comparison issue 9 asks for).
"""

import math
from dataclasses import dataclass
from typing import Union

import numpy as np
from ufo_common.core.arrays import checked_array, read_only_copy
from ufo_common.core.parameters import parameter
from ufo_common.core.rotation import wrapped_angle

from ufo_control.core.allocation import ALLOCATIONS, bounded_thrusts
from ufo_control.core.controller import (
    DEFAULT_CONTROL_PERIOD,
    GRAVITY,
    NO_ROW_UNMET,
    ControlLawProperties,
    ControllerInputError,
    ControlStep,
    VehicleState,
    checked_pseudo_inverse,
    unmet_rows,
)
from ufo_control.core.trajectory import FlatOutput

SE3_GAIN_NAMES = ('k_x', 'k_v', 'k_r', 'k_omega')
# |a| below this (m/s^2): free fall is asked for and b_3d is undefined; the body z is kept.
MIN_SPECIFIC_FORCE = 1e-3


@dataclass(frozen=True)
class Se3Gains:
    """Gains of the SE(3) law, per unit mass and inertia, each finite and > 0: k_x 1/s^2 and
    k_v 1/s (position loop: e_x'' + k_v e_x' + k_x e_x = 0 with the attitude ideal), k_r 1/s^2
    and k_omega 1/s (attitude loop). The defaults match our controller's bandwidths: position
    natural frequency 2.8 rad/s (ours: a pair at 3.5 rad/s and a pole at 2.7), attitude 9 rad/s
    critically damped (ours: K = 9 1/s)."""
    k_x: float = parameter(8.0, unit='1/s^2', low=1e-3, high=1e4,
                           description='k_x: SE(3) position gain per unit mass')
    k_v: float = parameter(5.0, unit='1/s', low=1e-3, high=1e3,
                           description='k_v: SE(3) velocity gain per unit mass')
    k_r: float = parameter(81.0, unit='1/s^2', low=1e-3, high=1e5,
                           description='k_r: SE(3) attitude gain per unit inertia')
    k_omega: float = parameter(18.0, unit='1/s', low=1e-3, high=1e3,
                               description='k_omega: SE(3) angular-rate gain per unit inertia')

    def __post_init__(self):
        for name in SE3_GAIN_NAMES:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value <= 0.0:
                raise ControllerInputError(f'se3_gains.{name}: must be finite and > 0, got '
                                           f'{value!r}')
            object.__setattr__(self, name, float(value))


def _vee_of_antisymmetric(matrix: np.ndarray) -> np.ndarray:
    """vee((M - M^T) / 2) (3,) of a (3, 3) matrix."""
    return 0.5 * np.array([matrix[2, 1] - matrix[1, 2], matrix[0, 2] - matrix[2, 0],
                           matrix[1, 0] - matrix[0, 1]])


class Se3Controller(ControlLawProperties):
    """The SE(3) tracking law (module docstring) with the flight stack's controller interface
    (that of core.controller.AdaptiveGeometricController: step, adapt, hover_thrust, a_hat, the
    resets). gains: Se3Gains; a_hat (4, N), N >= 4; max_thrust (N,) N > 0; min_thrust scalar
    or (N,) N below it; gravity m/s^2; control_period_s s; allocation 'ours' or 'clip' (as
    AdaptiveGeometricController's). Raises ControllerInputError naming a
    bad argument, SingularConfigurationError if cond(A_hat A_hat^T) > MAX_CONDITION_NUMBER.
    """

    def __init__(self, gains: Se3Gains, a_hat, max_thrust,
                 min_thrust: Union[float, np.ndarray] = 0.0, gravity: float = GRAVITY,
                 control_period_s: float = DEFAULT_CONTROL_PERIOD, allocation: str = 'ours'):
        if not isinstance(gains, Se3Gains):
            raise ControllerInputError(f'gains: expected Se3Gains, got {type(gains).__name__}')
        if allocation not in ALLOCATIONS:
            raise ControllerInputError(f'allocation: one of {ALLOCATIONS}, got {allocation!r}')
        self._allocation = allocation
        for name, value in (('gravity', gravity), ('control_period_s', control_period_s)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value <= 0.0:
                raise ControllerInputError(f'{name}: must be finite and > 0, got {value!r}')
        shape = np.shape(a_hat)
        if len(shape) != 2 or shape[0] != 4 or shape[1] < 4:
            raise ControllerInputError(f'a_hat: expected shape (4, N) with N >= 4, got {shape}')
        self._num_rotors = shape[1]
        self._max_thrust = checked_array(max_thrust, 'max_thrust', (self._num_rotors,),
                                         ControllerInputError, positive=True, read_only=True)
        self._min_thrust = checked_array(
            np.broadcast_to(min_thrust, (self._num_rotors,)) if np.ndim(min_thrust) == 0
            else min_thrust, 'min_thrust', (self._num_rotors,), ControllerInputError,
            read_only=True)
        if not (self._min_thrust < self._max_thrust).all():
            raise ControllerInputError(
                f'min_thrust: must be below max_thrust, got {self._min_thrust.tolist()}')
        self._gains = gains
        self._gravity = float(gravity)
        self._dt = float(control_period_s)
        self._a_hat, self._pseudo_inverse = checked_pseudo_inverse(a_hat, self._num_rotors)

    def reset_accumulator(self) -> None:
        """Nothing to forget: the law does not adapt (the flight stack's interface)."""

    def reset_disturbance_estimate(self) -> None:
        """Nothing to reset: the law has no integral or observer (the flight stack's
        interface)."""

    def freeze_integral_on_saturation(self) -> None:
        """Nothing to freeze: the law has no integral (the flight stack's interface)."""

    def let_yaw_slip(self) -> None:
        """Nothing to let slip: the law tracks the yaw setpoint (the flight stack's
        interface)."""

    def adapt(self, dt: float) -> np.ndarray:
        """No adaptation (the textbook law): A_hat (4, N) unchanged."""
        return self.a_hat

    def hover_thrust(self) -> np.ndarray:
        """Min-norm u (N,) N with A_hat u = [g, 0, 0, 0], clipped into the thrust range."""
        return np.clip(self._gravity * self._pseudo_inverse[:, 0],
                       self._min_thrust, self._max_thrust)

    def wrench(self, state: VehicleState, setpoint: FlatOutput) -> tuple:
        """The law's command for ``state`` and ``setpoint``: (rhs (4,) [f m/s^2, omega'_cmd
        rad/s^2 x 3], e_x (3,) m, e_v (3,) m/s, e_R (3,), e_Omega (3,) rad/s, Psi = tr(I -
        R_d^T R) / 2)."""
        gains, g = self._gains, self._gravity
        rotation, omega = state.rotation, state.angular_velocity
        e_x = state.position - setpoint.position
        e_v = state.velocity - setpoint.velocity
        force = (-gains.k_x * e_x - gains.k_v * e_v + setpoint.acceleration
                 + np.array([0.0, 0.0, g]))
        collective = float(force @ rotation[:, 2])
        magnitude = float(np.linalg.norm(force))
        b_3d = force / magnitude if magnitude > MIN_SPECIFIC_FORCE else rotation[:, 2]
        b_1c = np.array([math.cos(setpoint.yaw), math.sin(setpoint.yaw), 0.0])
        b_2d = np.cross(b_3d, b_1c)
        norm_2d = float(np.linalg.norm(b_2d))
        if norm_2d < MIN_SPECIFIC_FORCE:
            raise ControllerInputError('setpoint: the desired thrust axis is horizontal along '
                                       'the desired heading; the desired attitude is undefined')
        b_2d /= norm_2d
        b_1d = np.cross(b_2d, b_3d)
        rotation_d = np.column_stack((b_1d, b_2d, b_3d))
        jerk = setpoint.jerk
        h_omega = (jerk - float(b_3d @ jerk) * b_3d) / max(magnitude, MIN_SPECIFIC_FORCE)
        omega_d = np.array([-float(h_omega @ b_2d), float(h_omega @ b_1d),
                            setpoint.yaw_rate * b_3d[2]])
        relative = rotation_d.T @ rotation
        e_r = _vee_of_antisymmetric(relative)
        omega_d_body = relative.T @ omega_d
        e_omega = omega - omega_d_body
        angular = (-gains.k_r * e_r - gains.k_omega * e_omega - np.cross(omega, omega_d_body))
        psi = 0.5 * (3.0 - float(np.trace(relative)))
        return np.concatenate(([collective], angular)), e_x, e_v, e_r, e_omega, psi

    def step(self, state: VehicleState, setpoint: FlatOutput) -> ControlStep:
        """One control step. ControlStep fields for this law: s = [e_v_z m/s, e_Omega rad/s],
        h and h_dot zeros (no composite error), e = e_x (m), v_s = |e_v|^2 / 2 + k_x |e_x|^2 /
        2 + |e_Omega|^2 / 2 + k_R Psi (the attitude and position parts of Lee et al.'s
        Lyapunov function), yaw_error the wrapped ZYX yaw error, disturbance zeros, unmet as
        ours."""
        if not isinstance(state, VehicleState):
            raise ControllerInputError(f'state: expected VehicleState, got {type(state).__name__}')
        if not isinstance(setpoint, FlatOutput):
            raise ControllerInputError(
                f'setpoint: expected FlatOutput, got {type(setpoint).__name__}')
        rhs, e_x, e_v, _, e_omega, psi = self.wrench(state, setpoint)
        unbounded = self._pseudo_inverse @ rhs
        if not np.isfinite(unbounded).all():
            raise ControllerInputError('state, setpoint: magnitudes so large that the thrust '
                                       'overflows (non-finite)')
        saturated = bool((unbounded < self._min_thrust).any()
                         or (unbounded > self._max_thrust).any())
        thrust = (bounded_thrusts(self._allocation, self._a_hat, self._pseudo_inverse, rhs,
                                   self._min_thrust, self._max_thrust)
                  if saturated else unbounded)
        thrust.setflags(write=False)
        rotation = state.rotation
        yaw = math.atan2(rotation[1, 0], rotation[0, 0])
        yaw_error = wrapped_angle(yaw - setpoint.yaw)
        gains = self._gains
        v_s = 0.5 * (float(e_v @ e_v) + gains.k_x * float(e_x @ e_x)
                     + float(e_omega @ e_omega)) + gains.k_r * psi
        zeros = read_only_copy((0.0, 0.0, 0.0, 0.0))
        return ControlStep(thrust=thrust, s=read_only_copy((e_v[2], *e_omega)), h=zeros,
                           h_dot=zeros, e=read_only_copy(e_x), v_s=v_s, yaw_error=yaw_error,
                           saturated=saturated, unmet=(unmet_rows(self._a_hat, rhs, thrust)
                                                       if saturated else NO_ROW_UNMET))
