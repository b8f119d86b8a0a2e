"""Flat-output setpoints for the controller: rest-to-rest segments and the hover mission.

The flat outputs of a multirotor are its position P and yaw psi (paper Section V); the controller
needs P_d and its derivatives up to snap (h_dot of eqn.s_simplified contains the snap). Everything
here is kinematics in the world frame (ENU, z up), SI units, times in s of the caller's clock.
"""

import math
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np
from ufo_common.core.arrays import checked_array
from ufo_common.core.parameters import parameter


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


@dataclass(frozen=True)
class HelixPlan:
    """The paper's trajectory flight (sec.exp.traj): after the take-off, hover, then a helix,
    then hover again until the land call. start_after_s: the helix starts this long after the
    take-off command, s (the paper: 20, after S1 take-off and S2 hover); duration_s: its length,
    s (30); radius_m: m (0.5); turns: full turns (> 0); climb_m: height gained over it, m (may be
    negative). The defaults are the paper's flight, the controller parameters ``mission.helix.*``
    (controller_trajectory.yaml switches it on with ``mission.trajectory: helix``)."""
    start_after_s: float = parameter(20.0, name='start_after', unit='s', low=0.5, high=600.0,
                                     description='helix start after the take-off command')
    duration_s: float = parameter(30.0, name='duration', unit='s', low=1.0, high=600.0,
                                  description='helix duration')
    radius_m: float = parameter(0.5, name='radius', unit='m', low=0.01, high=1.5,
                                description='helix radius')
    turns: float = parameter(2.0, low=0.05, high=50.0, description='helix turns')
    # The paper gives neither its turns nor its climb: two turns rising 0.4 m, 0.21 m/s on average.
    climb_m: float = parameter(0.4, name='climb', unit='m', low=-1.5, high=1.5,
                               description='height gained over the helix')

    def __post_init__(self):
        for name in ('start_after_s', 'duration_s', 'radius_m', 'turns', 'climb_m'):
            object.__setattr__(self, name, _finite_scalar(getattr(self, name), name))
        for name in ('duration_s', 'radius_m', 'turns'):
            if getattr(self, name) <= 0.0:
                raise TrajectoryInputError(f'{name}: must be > 0, got {getattr(self, name)}')


@dataclass(frozen=True)
class HelixSegment:
    """A helix about a vertical axis from rest to rest (9th-order path primitive on the angle and
    the height, sinusoids on x and y: the paper's setpoint generation).

    start_time_s, duration_s (> 0) s; start (3,) m world ENU: where it starts, on the circle;
    radius_m m; turns (> 0); climb_m m; yaw rad, held. With sigma = smoothstep9(tau),
    theta = 2 pi turns sigma and c = start - [radius, 0, 0]:
        P = c + radius [cos theta, sin theta, 0] + [0, 0, climb sigma],
    with exact derivatives to snap (chain rule through theta), zero from the velocity on at both
    ends; outside the segment the setpoint holds the nearer end.
    """
    start_time_s: float
    duration_s: float
    start: np.ndarray
    radius_m: float
    turns: float
    climb_m: float
    yaw: float

    def __post_init__(self):
        for name in ('start_time_s', 'duration_s', 'radius_m', 'turns', 'climb_m', 'yaw'):
            object.__setattr__(self, name, _finite_scalar(getattr(self, name), name))
        object.__setattr__(self, 'start', checked_array(self.start, 'start', (3,),
                                                        TrajectoryInputError, read_only=True))

    @property
    def end_time_s(self) -> float:
        return self.start_time_s + self.duration_s

    def sample(self, t: float) -> FlatOutput:
        """The setpoint at time ``t`` s."""
        t = _finite_scalar(t, 't')
        rate = 1.0 / self.duration_s
        sigma, s1, s2, s3, s4 = smoothstep9((t - self.start_time_s) * rate)
        angle_span = 2.0 * math.pi * self.turns
        theta = angle_span * sigma
        th1, th2 = angle_span * s1 * rate, angle_span * s2 * rate ** 2
        th3, th4 = angle_span * s3 * rate ** 3, angle_span * s4 * rate ** 4
        c, s = math.cos(theta), math.sin(theta)
        # d^k/dt^k of (cos theta, sin theta) by Faa di Bruno, k = 1..4
        cos_d = (-s * th1,
                 -c * th1 ** 2 - s * th2,
                 s * th1 ** 3 - 3 * c * th1 * th2 - s * th3,
                 c * th1 ** 4 + 6 * s * th1 ** 2 * th2 - 3 * c * th2 ** 2 - 4 * c * th1 * th3
                 - s * th4)
        sin_d = (c * th1,
                 -s * th1 ** 2 + c * th2,
                 -c * th1 ** 3 - 3 * s * th1 * th2 + c * th3,
                 s * th1 ** 4 - 6 * c * th1 ** 2 * th2 - 3 * s * th2 ** 2 - 4 * s * th1 * th3
                 + c * th4)
        climb = (s1 * rate, s2 * rate ** 2, s3 * rate ** 3, s4 * rate ** 4)
        r = self.radius_m
        derivatives = [np.array([r * cos_d[k], r * sin_d[k], self.climb_m * climb[k]])
                       for k in range(4)]
        position = self.start + np.array([r * (c - 1.0), r * s, self.climb_m * sigma])
        return FlatOutput(position, *derivatives, yaw=self.yaw, yaw_rate=0.0)


class HoverMission:
    """Take-off to a hover point, hover, land: the setpoint source of a hover flight.

    takeoff_duration_s, landing_duration_s: segment durations, s (> 0).
    hover_position: (3,) m world ENU, the hover setpoint; its z is the take-off height (the paper
    hovers at [0, 0, 0.8] m). Controller parameters: ``mission.takeoff_duration``,
    ``mission.landing_duration``, ``mission.hover_position`` (FlightConfig).

    helix: an optional HelixPlan (the paper's trajectory flight) flown from the hover point.

    Phases (see :meth:`phase`): 'idle' until :meth:`takeoff`; 'takeoff' while the take-off segment
    runs; 'hover' at the hover point until :meth:`land` ('trajectory' while the helix runs; after
    it, hover where it ended); 'landing' while the landing segment runs;
    'landed' after it. Pure kinematics: no thrust or state feedback here.
    """

    def __init__(self, takeoff_duration_s: float, landing_duration_s: float, hover_position,
                 helix: Optional[HelixPlan] = None):
        self._takeoff_duration_s = _finite_scalar(takeoff_duration_s, 'takeoff_duration_s')
        self._landing_duration_s = _finite_scalar(landing_duration_s, 'landing_duration_s')
        for name, value in (('takeoff_duration_s', self._takeoff_duration_s),
                            ('landing_duration_s', self._landing_duration_s)):
            if value <= 0.0:
                raise TrajectoryInputError(f'{name}: must be > 0, got {value}')
        self._hover_position = checked_array(hover_position, 'hover_position', (3,),
                                             TrajectoryInputError, read_only=True)
        if helix is not None and helix.start_after_s < self._takeoff_duration_s:
            raise TrajectoryInputError(f'helix.start_after_s: must be at least the take-off '
                                       f'duration ({self._takeoff_duration_s} s), got '
                                       f'{helix.start_after_s}')
        self._helix_plan = helix
        self._helix = None              # HelixSegment of this flight, once taken off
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
        if in_segment:
            return 'takeoff'
        if self._helix is not None and self._helix.start_time_s <= t < self._helix.end_time_s:
            return 'trajectory'
        return 'hover'

    def plan(self, t_now: float, current_position, yaw: float) -> tuple:
        """The segments a take-off at ``t_now`` s from ``current_position`` (3,) m with ``yaw``
        rad would fly, as (name, segment) pairs ('takeoff', then 'helix' with a HelixPlan), without
        taking off: what a feasibility check looks at. TrajectoryInputError as :meth:`takeoff`."""
        start = checked_array(current_position, 'current_position', (3,), TrajectoryInputError,
                              read_only=True)
        if self._hover_position[2] <= start[2]:
            raise TrajectoryInputError(
                f'current_position: z = {start[2]:.3f} m is not below the hover point '
                f'z = {self._hover_position[2]:.3f} m')
        yaw = _finite_scalar(yaw, 'yaw')
        segments = [('takeoff', RestToRestSegment(t_now, self._takeoff_duration_s, start,
                                                  self._hover_position, yaw, yaw))]
        helix = self._helix_plan
        if helix is not None:
            segments.append(('helix', HelixSegment(
                t_now + helix.start_after_s, helix.duration_s, self._hover_position,
                helix.radius_m, helix.turns, helix.climb_m, yaw)))
        return tuple(segments)

    def takeoff(self, t_now: float, current_position, yaw: float) -> None:
        """Start a take-off at ``t_now`` s from ``current_position`` (3,) m to the hover point.

        ``yaw`` (rad) is held for the whole flight. Allowed when idle or landed; the take-off z
        becomes the ground height the landing returns to. Raises MissionPhaseError while flying and
        TrajectoryInputError if the hover point is not above ``current_position``.
        """
        phase = self.phase(t_now)
        if phase not in ('idle', 'landed'):
            raise MissionPhaseError(f'takeoff: refused while {phase}')
        segments = dict(self.plan(t_now, current_position, yaw))
        self._segment = segments['takeoff']
        self._helix = segments.get('helix')
        self._landing = False
        self._ground_height = float(self._segment.start[2])
        self._yaw = float(yaw)

    def delay_takeoff(self, delay_s: float) -> None:
        """Let the take-off segment start ``delay_s`` s (>= 0) later: its setpoint waits (the
        flight stack's take-off governor); the helix keeps its start. MissionPhaseError unless a
        take-off segment is set."""
        delay_s = _finite_scalar(delay_s, 'delay_s')
        if self._segment is None or self._landing:
            raise MissionPhaseError('delay_takeoff: no take-off segment')
        if delay_s < 0.0:
            raise TrajectoryInputError(f'delay_s: must be >= 0, got {delay_s}')
        self._segment = replace(self._segment,
                                start_time_s=self._segment.start_time_s + delay_s)

    def land(self, t_now: float, current_position) -> None:
        """Start a vertical landing at ``t_now`` s from ``current_position`` (3,) m.

        The segment ends at the same x, y and the take-off (ground) height, or at the current
        height if that is lower: a landing never climbs. Allowed during take-off, hover and
        landing (a re-plan, e.g. the failsafe); MissionPhaseError otherwise.
        """
        phase = self.phase(t_now)
        if phase not in ('takeoff', 'hover', 'trajectory', 'landing'):
            raise MissionPhaseError(f'land: refused while {phase}')
        start = checked_array(current_position, 'current_position', (3,), TrajectoryInputError,
                              read_only=True)
        end = np.array([start[0], start[1], min(self._ground_height, float(start[2]))])
        self._segment = RestToRestSegment(t_now, self._landing_duration_s, start, end,
                                          self._yaw, self._yaw)
        self._landing = True
        self._helix = None

    def sample(self, t: float) -> FlatOutput:
        """The setpoint at ``t`` s; the hover point after take-off, the ground after landing.

        MissionPhaseError while idle (there is no setpoint before a take-off).
        """
        if self._segment is None:
            raise MissionPhaseError('sample: no setpoint while idle (call takeoff first)')
        if not self._landing and self._helix is not None and t >= self._helix.start_time_s:
            return self._helix.sample(t)
        return self._segment.sample(t)
