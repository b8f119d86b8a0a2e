"""Flat-output setpoints for the controller: rest-to-rest segments and the hover mission.

The flat outputs of a multirotor are its position P and yaw psi (paper Section V); the controller
needs P_d and its derivatives up to snap (h_dot of eqn.s_simplified contains the snap). Everything
here is kinematics in the world frame (ENU, z up), SI units, times in s of the caller's clock.
"""

import math
from dataclasses import dataclass

import numpy as np
from ufo_estimation.core.arrays import checked_array


class TrajectoryInputError(ValueError):
    """A trajectory argument is malformed; the message names it."""


class MissionPhaseError(RuntimeError):
    """A mission command or query is not valid in the mission's current phase."""


def _finite_scalar(value, name: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise TrajectoryInputError(f'{name}: not a number: {value!r}') from None
    if not math.isfinite(number):
        raise TrajectoryInputError(f'{name}: not finite: {number}')
    return number


@dataclass(frozen=True)
class FlatOutput:
    """A flat-output setpoint: world ENU position and its derivatives, yaw and yaw rate.

    position (3,) m, velocity (3,) m/s, acceleration (3,) m/s^2, jerk (3,) m/s^3, snap (3,) m/s^4,
    all world frame; yaw rad about world z (ZYX convention), yaw_rate rad/s. The arrays are
    read-only copies; non-finite or misshapen values raise TrajectoryInputError naming the field.
    """
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    snap: np.ndarray
    yaw: float
    yaw_rate: float

    def __post_init__(self):
        for name in ('position', 'velocity', 'acceleration', 'jerk', 'snap'):
            object.__setattr__(self, name, checked_array(
                getattr(self, name), name, (3,), TrajectoryInputError, read_only=True))
        for name in ('yaw', 'yaw_rate'):
            object.__setattr__(self, name, _finite_scalar(getattr(self, name), name))

    @classmethod
    def hold(cls, position, yaw: float) -> 'FlatOutput':
        """Rest at ``position`` (3,) m world ENU with ``yaw`` rad: all derivatives zero."""
        zero = np.zeros(3)
        return cls(position, zero, zero, zero, zero, yaw, 0.0)


def smoothstep9(tau: float) -> tuple:
    """The 9th-order rest-to-rest blend sigma(tau) = 126t^5 - 420t^6 + 540t^7 - 315t^8 + 70t^9.

    Returns (sigma, sigma', sigma'', sigma''', sigma'''') with respect to the normalised time
    tau, clamped to [0, 1]: sigma rises from 0 to 1 with derivatives 1..4 zero at both ends, so a
    segment joined to rest at either end is C4.
    """
    t = min(max(tau, 0.0), 1.0)
    t2 = t * t
    t3 = t2 * t
    t4 = t3 * t
    # (1 - t)^5 factors every derivative from the first on: zero up to the 4th at t = 1.
    u = 1.0 - t
    u2 = u * u
    u4 = u2 * u2
    sigma = t4 * t * (126.0 - 420.0 * t + 540.0 * t2 - 315.0 * t3 + 70.0 * t4)
    d1 = 630.0 * t4 * u4
    d2 = 2520.0 * t3 * u2 * u * (1.0 - 2.0 * t)
    d3 = 2520.0 * t2 * u2 * (3.0 - 14.0 * t + 14.0 * t2)
    d4 = 15120.0 * t * u * (1.0 - 2.0 * t) * (1.0 - 7.0 * t + 7.0 * t2)
    return sigma, d1, d2, d3, d4


@dataclass(frozen=True)
class RestToRestSegment:
    """Rest-to-rest straight-line move from ``start`` to ``end`` along :func:`smoothstep9`.

    start_time_s, duration_s (> 0) in s; start, end (3,) m world ENU; start_yaw, end_yaw rad
    (blended linearly in sigma, not wrapped: the caller picks the way round). Velocity to snap are
    zero at both ends, so the segment is C4 where it meets rest; outside
    [start_time_s, start_time_s + duration_s] the setpoint holds the nearer end.
    """
    start_time_s: float
    duration_s: float
    start: np.ndarray
    end: np.ndarray
    start_yaw: float
    end_yaw: float

    def __post_init__(self):
        for name in ('start_time_s', 'duration_s', 'start_yaw', 'end_yaw'):
            object.__setattr__(self, name, _finite_scalar(getattr(self, name), name))
        if self.duration_s <= 0.0:
            raise TrajectoryInputError(f'duration_s: must be > 0, got {self.duration_s}')
        for name in ('start', 'end'):
            object.__setattr__(self, name, checked_array(
                getattr(self, name), name, (3,), TrajectoryInputError, read_only=True))

    @property
    def end_time_s(self) -> float:
        """Time the segment comes to rest at ``end``, s."""
        return self.start_time_s + self.duration_s

    def sample(self, t: float) -> FlatOutput:
        """The setpoint at time ``t`` s: position, exact derivatives up to snap, yaw, yaw rate."""
        t = _finite_scalar(t, 't')
        duration = self.duration_s
        sigma, d1, d2, d3, d4 = smoothstep9((t - self.start_time_s) / duration)
        delta = self.end - self.start
        rate = 1.0 / duration
        delta_yaw = self.end_yaw - self.start_yaw
        return FlatOutput(
            position=self.start + delta * sigma,
            velocity=delta * (d1 * rate),
            acceleration=delta * (d2 * rate ** 2),
            jerk=delta * (d3 * rate ** 3),
            snap=delta * (d4 * rate ** 4),
            yaw=self.start_yaw + delta_yaw * sigma,
            yaw_rate=delta_yaw * d1 * rate)


class HoverMission:
    """Take-off to a hover point, hover, land: the setpoint source of a hover flight.

    takeoff_duration_s, landing_duration_s: segment durations, s (> 0).
    hover_position: (3,) m world ENU, the hover setpoint; its z is the take-off height (the paper
    hovers at [0, 0, 0.8] m). Config keys: ``mission.takeoff_duration``,
    ``mission.landing_duration``, ``mission.hover_position`` in controller.yaml.

    Phases (see :meth:`phase`): 'idle' until :meth:`takeoff`; 'takeoff' while the take-off segment
    runs; 'hover' at the hover point until :meth:`land`; 'landing' while the landing segment runs;
    'landed' after it. Pure kinematics: no thrust or state feedback here.
    """

    def __init__(self, takeoff_duration_s: float, landing_duration_s: float, hover_position):
        self._takeoff_duration_s = _finite_scalar(takeoff_duration_s, 'takeoff_duration_s')
        self._landing_duration_s = _finite_scalar(landing_duration_s, 'landing_duration_s')
        for name, value in (('takeoff_duration_s', self._takeoff_duration_s),
                            ('landing_duration_s', self._landing_duration_s)):
            if value <= 0.0:
                raise TrajectoryInputError(f'{name}: must be > 0, got {value}')
        self._hover_position = checked_array(hover_position, 'hover_position', (3,),
                                             TrajectoryInputError, read_only=True)
        self._segment = None            # RestToRestSegment of the current take-off or landing
        self._landing = False           # whether _segment is the landing segment
        self._ground_height = math.nan  # m, z where the take-off started
        self._yaw = 0.0                 # rad, held through the flight

    @property
    def takeoff_duration_s(self) -> float:
        return self._takeoff_duration_s

    @property
    def landing_duration_s(self) -> float:
        return self._landing_duration_s

    @property
    def hover_position(self) -> np.ndarray:
        return self._hover_position

    def phase(self, t: float) -> str:
        """'idle' | 'takeoff' | 'hover' | 'landing' | 'landed' at time ``t`` s."""
        t = _finite_scalar(t, 't')
        if self._segment is None:
            return 'idle'
        in_segment = t < self._segment.end_time_s
        if self._landing:
            return 'landing' if in_segment else 'landed'
        return 'takeoff' if in_segment else 'hover'

    def takeoff(self, t_now: float, current_position, yaw: float) -> None:
        """Start a take-off at ``t_now`` s from ``current_position`` (3,) m to the hover point.

        ``yaw`` (rad) is held for the whole flight. Allowed when idle or landed; the take-off z
        becomes the ground height the landing returns to. Raises MissionPhaseError while flying and
        TrajectoryInputError if the hover point is not above ``current_position``.
        """
        phase = self.phase(t_now)
        if phase not in ('idle', 'landed'):
            raise MissionPhaseError(f'takeoff: refused while {phase}')
        start = checked_array(current_position, 'current_position', (3,), TrajectoryInputError,
                              read_only=True)
        if self._hover_position[2] <= start[2]:
            raise TrajectoryInputError(
                f'current_position: z = {start[2]:.3f} m is not below the hover point '
                f'z = {self._hover_position[2]:.3f} m')
        yaw = _finite_scalar(yaw, 'yaw')
        self._segment = RestToRestSegment(t_now, self._takeoff_duration_s, start,
                                          self._hover_position, yaw, yaw)
        self._landing = False
        self._ground_height = float(start[2])
        self._yaw = yaw

    def land(self, t_now: float, current_position) -> None:
        """Start a vertical landing at ``t_now`` s from ``current_position`` (3,) m.

        The segment ends at the same x, y and the take-off (ground) height, or at the current
        height if that is lower: a landing never climbs. Allowed during take-off, hover and
        landing (a re-plan, e.g. the failsafe); MissionPhaseError otherwise.
        """
        phase = self.phase(t_now)
        if phase not in ('takeoff', 'hover', 'landing'):
            raise MissionPhaseError(f'land: refused while {phase}')
        start = checked_array(current_position, 'current_position', (3,), TrajectoryInputError,
                              read_only=True)
        end = np.array([start[0], start[1], min(self._ground_height, float(start[2]))])
        self._segment = RestToRestSegment(t_now, self._landing_duration_s, start, end,
                                          self._yaw, self._yaw)
        self._landing = True

    def sample(self, t: float) -> FlatOutput:
        """The setpoint at ``t`` s; the hover point after take-off, the ground after landing.

        MissionPhaseError while idle (there is no setpoint before a take-off).
        """
        if self._segment is None:
            raise MissionPhaseError('sample: no setpoint while idle (call takeoff first)')
        return self._segment.sample(t)
