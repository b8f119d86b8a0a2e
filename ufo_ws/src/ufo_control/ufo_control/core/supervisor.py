"""The flight stack's supervisor, ROS-free: what it trusts of the mocap, when it stops the motors.

Five watches, each a small object the FlightStack (core.flight) feeds and reads; the limits are one
:class:`SupervisorConfig` (docs/safety.md justifies every default):

- mocap plausibility: the position filter's chi-square innovation gate (InertialMocapFilter.
  add_mocap, as PX4 EKF2's EKF2_EV_GATE) and :class:`FrozenPoseDetector` (a pose repeated
  bit-identically with fresh stamps while the IMU shows motion: a mocap system that lost the rigid
  body). A rejected sample counts as missing: it does not refresh the mocap age, so a long run of
  them ends in the failsafe landing as a dropout does. So that a gate cannot reject the truth for
  ever (a real displacement, or a filter that drifted over a gap), gate rejections that have lasted
  ``gate_reset_s`` since the first of them reset the filter's position to the mocap, as EKF2
  resets to external vision after repeated rejections; frozen samples never reset it.
- upset and crash (:class:`CrashDetector`): tilt beyond ``upset_tilt_deg`` for ``upset_time_s``
  in all within the last ``upset_window_s`` (PX4's failure detector, which asks for it without a
  break; a vehicle that tumbles passes 60 deg faster than that on every turn), or near the
  ground with an attitude error beyond ``crash_angle_deg`` or a position error beyond
  ``crash_position_m`` for ``crash_time_s`` (ArduCopter's crash check, faster): the motors stop.
  "Near the ground" and the position error are judged on the filter's estimate and, as crash
  evidence only (``crash_raw_mocap``), on the newest raw mocap sample, gate-rejected or not: a
  vehicle that hits the ground or is pinned there moves so far from the filter's prediction that
  the gate rejects the mocap that shows it. The raw sample never feeds the control.
- take-off (:class:`TakeoffCheck`): in the take-off, an attitude error beyond
  ``takeoff_angle_deg`` on steps whose bounded thrusts miss a row of the wrench (the rotors have
  no authority left) for ``takeoff_time_s`` in all within ``upset_window_s``: the motors stop
  before the vehicle tips over in the air (PX4 disarms on a failure early in the take-off).
- landed (:class:`LandedDetector`): during a landing, near the landing's end height, slow and
  not rotating for ``landed_time_s`` (PX4's land detector): disarm before the mission timer. In
  the failsafe landing by dead reckoning the estimated height and velocity can miss the ground
  (the touchdown's impulse, integrated wrongly, sets the estimate climbing, or sinking on
  with the vehicle in the air), so there :class:`GroundContactDetector` alone decides (while
  the setpoint sinks on: core.flight), on what the IMU measures against what is
  commanded: a collective thrust at most ``ground_thrust_fraction`` of the hover's while the
  specific force stays within ``ground_force_tolerance`` of g (only the ground can carry the
  rest) and the roll and pitch rates below ``landed_rotation_deg_s``, for ``landed_time_s``
  (PX4's ground contact and maybe-landed stages: low thrust, no acceleration, no rotation).
- the flight IMU watchdog (FlightStack.watchdog): /ufo/imu older than ``imu_stale_s`` is reported
  and the hover trim held (from the first late sample); older than ``imu_timeout_s`` the motors
  stop (no attitude, no safe landing).

Units: s, m, rad (deg where a name says so), m/s^2; world ENU, body FLU.
"""

import math
from collections import deque
from dataclasses import dataclass, fields
from typing import Optional

import numpy as np
from ufo_common.core.constants import GRAVITY
from ufo_common.core.parameters import parameter
from ufo_common.topics import IMU


class SupervisorConfigError(ValueError):
    """A supervisor limit is out of range; the message names it."""


@dataclass(frozen=True)
class SupervisorConfig:
    """Limits of the supervisor (module docstring; docs/safety.md gives the reasons).

    mocap_timeout_s: no accepted mocap capture for this long (s, since capture) -> failsafe
    landing. gate_sigma: innovation gate, SD (0: no gate); gate_floor_m: innovations up to this
    length always pass, m; gate_reset_s: gate rejections lasting this long (capture time since the
    first, s) reset the filter's position to the mocap (0: never). freeze_detection: reject
    bit-identical poses while the IMU moves: |omega| above freeze_gyro_rad_s (rad/s) or the
    specific force off its value at the pose's arrival by freeze_accel_m_s2 (m/s^2).
    crash_check: upset and crash cut-off: tilt above upset_tilt_deg for upset_time_s in all within
    the last upset_window_s (s); within crash_height_m above the take-off height, attitude error
    above crash_angle_deg or position error above crash_position_m for crash_time_s;
    crash_raw_mocap: the newest raw mocap sample (accepted or gate-rejected, captured within
    mocap_timeout_s) also counts for the height and the position error (crash evidence only).
    takeoff_check: in the take-off, attitude error above takeoff_angle_deg on saturated steps
    (a row unmet) for takeoff_time_s in all within upset_window_s -> motors stopped.
    landed_check: disarm once landed: within landed_height_m of the landing's end height, |v_z| <
    landed_speed_z, |v_xy| < landed_speed_xy (m/s), |omega| < landed_rotation_deg_s (deg/s), for
    landed_time_s; in the failsafe landing on ground contact instead: the commanded collective
    thrust at most ground_thrust_fraction of the hover's, the specific force's norm within
    ground_force_tolerance_m_s2 (m/s^2) of g and the roll and pitch rates below
    landed_rotation_deg_s, for landed_time_s. imu_watchdog: hold the hover trim from the first
    late /ufo/imu sample, report it older than imu_stale_s (s); stop the motors beyond
    imu_timeout_s (s). Defaults: on, the
    values we fly (the controller node's parameters ``supervisor.*``); :meth:`off`: the stack
    before the supervisor.
    """
    mocap_timeout_s: float = parameter(
        1.0, name='mocap_timeout', unit='s', low=0.05, high=10.0,
        description='no accepted mocap for this long (since capture) while flying -> failsafe '
                    'landing')
    gate_sigma: float = parameter(
        5.0, name='gate_sigma', unit='SD', low=0.0, high=100.0,
        description="mocap innovation gate, of the filter's innovation (PX4 EKF2_EV_GATE 5; "
                    "0: no gate)")
    gate_floor_m: float = parameter(
        0.05, name='gate_floor', unit='m', low=0.0, high=5.0,
        description='mocap innovations up to this length always pass')
    gate_reset_s: float = parameter(
        0.5, name='gate_reset', unit='s', low=0.0, high=10.0,
        description='gate rejections lasting this long reset the filter to the mocap (0: never)')
    freeze_detection: bool = parameter(
        True, description='reject bit-identical mocap poses while the IMU shows motion')
    freeze_gyro_rad_s: float = parameter(
        0.02, name='freeze_gyro', unit='rad/s', low=0.0, high=10.0,
        description='IMU motion for the freeze check: |omega| above this')
    freeze_accel_m_s2: float = parameter(
        0.3, name='freeze_accel', unit='m/s^2', low=0.0, high=50.0,
        description='IMU motion for the freeze check: specific force change above this')
    crash_check: bool = parameter(True, description='stop the motors on an upset or a crash')
    upset_tilt_deg: float = parameter(
        60.0, name='upset_tilt', unit='deg', low=5.0, high=180.0,
        description='upset: tilt above this (PX4 FD_FAIL_R / FD_FAIL_P)')
    upset_time_s: float = parameter(
        0.3, name='upset_time', unit='s', low=0.0, high=10.0,
        description='upset: for this long in all within upset_window (PX4 FD_FAIL_R_TTRI)')
    upset_window_s: float = parameter(
        1.0, name='upset_window', unit='s', low=0.0, high=10.0,
        description='upset: the window the tilted time is counted in, >= upset_time (a tumble '
                    'passes 60 deg for < 0.3 s on each turn)')
    crash_angle_deg: float = parameter(
        30.0, name='crash_angle', unit='deg', low=5.0, high=180.0,
        description='crash: attitude error above this near the ground (ArduCopter crash check)')
    crash_position_m: float = parameter(
        0.3, name='crash_position', unit='m', low=0.01, high=10.0,
        description='crash: position error above this near the ground')
    crash_height_m: float = parameter(
        0.15, name='crash_height', unit='m', low=0.0, high=10.0,
        description='crash: near the ground is below this height above the take-off point')
    crash_time_s: float = parameter(
        0.5, name='crash_time', unit='s', low=0.0, high=10.0,
        description='crash: for this long (ArduCopter: 2 s; here motors stop within 1 s)')
    crash_raw_mocap: bool = parameter(
        True, description='crash: the newest raw mocap sample (gate-rejected too) counts for the '
                          'height and position error (crash evidence only)')
    takeoff_check: bool = parameter(
        True, description='stop the motors in the take-off when the attitude is not held with '
                          'the thrust the rotors have')
    takeoff_angle_deg: float = parameter(
        15.0, name='takeoff_angle', unit='deg', low=1.0, high=180.0,
        description='take-off check: attitude error above this on a step whose thrusts miss a '
                    'row of the wrench')
    takeoff_time_s: float = parameter(
        0.3, name='takeoff_time', unit='s', low=0.0, high=10.0,
        description='take-off check: for this long in all within upset_window')
    landed_check: bool = parameter(
        True, description='disarm once landed, before the landing timer')
    landed_height_m: float = parameter(
        0.05, name='landed_height', unit='m', low=0.0, high=1.0,
        description="landed: within this of the landing's end height")
    landed_speed_z: float = parameter(
        0.25, unit='m/s', low=0.0, high=5.0,
        description='landed: vertical speed below this (PX4 LNDMC_Z_VEL_MAX)')
    landed_speed_xy: float = parameter(
        1.5, unit='m/s', low=0.0, high=10.0,
        description='landed: horizontal speed below this (PX4 LNDMC_XY_VEL_MAX)')
    landed_rotation_deg_s: float = parameter(
        20.0, name='landed_rotation', unit='deg/s', low=0.0, high=360.0,
        description='landed: rotation rate below this (PX4 LNDMC_ROT_MAX)')
    landed_time_s: float = parameter(
        1.0, name='landed_time', unit='s', low=0.0, high=10.0,
        description='landed: for this long (PX4 LNDMC_TRIG_TIME)')
    ground_thrust_fraction: float = parameter(
        0.6, low=0.0, high=1.0,
        description="failsafe landed: commanded collective thrust at most this fraction of the "
                    "hover's (PX4: 30-60 % of the way from the minimum to the hover throttle)")
    ground_force_tolerance_m_s2: float = parameter(
        1.5, name='ground_force_tolerance', unit='m/s^2', low=0.0, high=9.0,
        description='failsafe landed: the specific force within this of g (carried by the '
                    'ground, not accelerating)')
    imu_watchdog: bool = parameter(True, description=f'watch {IMU.name} in flight')
    imu_stale_s: float = parameter(
        0.1, name='imu_stale', unit='s', low=0.01, high=10.0,
        description=f'{IMU.name} older than this in flight: reported (the hover trim is held '
                    'from the first missed sample)')
    imu_timeout_s: float = parameter(
        0.5, name='imu_timeout', unit='s', low=0.01, high=10.0,
        description=f'{IMU.name} older than this in flight: motors stopped (Crazyflie: 0.5 s '
                    'level, '
                    '2 s stop)')

    def __post_init__(self):
        for spec in fields(self):
            value = getattr(self, spec.name)
            if spec.type is bool:
                if not isinstance(value, (bool, np.bool_)):
                    raise SupervisorConfigError(f'{spec.name}: expected a bool, got {value!r}')
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating,
                                                                  np.integer)):
                raise SupervisorConfigError(f'{spec.name}: expected a number, got {value!r}')
            if not (math.isfinite(value) and value >= 0.0):
                raise SupervisorConfigError(f'{spec.name}: must be finite and >= 0, got {value}')
        for name in ('mocap_timeout_s', 'imu_stale_s'):
            if not getattr(self, name) > 0.0:
                raise SupervisorConfigError(f'{name}: must be > 0, got {getattr(self, name)}')
        for name in ('upset_time_s', 'takeoff_time_s'):
            if not self.upset_window_s >= getattr(self, name):
                raise SupervisorConfigError(f'upset_window_s: must be >= {name} '
                                            f'({getattr(self, name)}), got {self.upset_window_s}')
        if not self.imu_timeout_s >= self.imu_stale_s:
            raise SupervisorConfigError(f'imu_timeout_s: must be >= imu_stale_s '
                                        f'({self.imu_stale_s}), got {self.imu_timeout_s}')

    @classmethod
    def off(cls) -> 'SupervisorConfig':
        """The flight stack as it was before the supervisor: every sample fused, the failsafe at
        0.5 s since the newest capture, no crash or landed check, no IMU watchdog (the last
        command is held however old /ufo/imu is)."""
        return cls(mocap_timeout_s=0.5, gate_sigma=0.0, freeze_detection=False,
                   crash_check=False, takeoff_check=False, landed_check=False,
                   imu_watchdog=False)

    @property
    def screens_mocap(self) -> bool:
        """Whether mocap samples can be rejected (then the mocap age counts accepted ones)."""
        return self.gate_sigma > 0.0 or self.freeze_detection

    @property
    def gate(self) -> float:
        """The gate in SD for InertialMocapFilter.add_mocap (inf: none)."""
        return self.gate_sigma if self.gate_sigma > 0.0 else math.inf


def tilt_rad(rotation: np.ndarray) -> float:
    """Angle between the body up axis and world up, rad, of rotation (3, 3) world-from-body."""
    return math.acos(min(1.0, max(-1.0, float(rotation[2, 2]))))


def attitude_error_rad(rotation: np.ndarray, acceleration: np.ndarray,
                       gravity: float = GRAVITY) -> float:
    """Angle, rad, between the body up axis (rotation (3, 3) world-from-body) and the thrust
    direction a setpoint of acceleration (3,) m/s^2 world ENU needs: a_d + g e_z (differential
    flatness; the controller has no explicit attitude setpoint, eqn.variablee)."""
    needed = np.asarray(acceleration, dtype=float) + np.array([0.0, 0.0, gravity])
    norm = float(np.linalg.norm(needed))
    if norm < 1e-6:
        return tilt_rad(rotation)
    return math.acos(min(1.0, max(-1.0, float(rotation[:, 2] @ needed) / norm)))


class FrozenPoseDetector:
    """Flags mocap poses repeated bit-identically (position and quaternion as received) while
    the control-module IMU shows motion since the pose first arrived. Feed every IMU sample to
    :meth:`observe_imu` and every mocap sample to :meth:`is_frozen`. frozen_count: frozen samples
    in all; episode_count: frozen samples of the current freeze (0 when none)."""

    def __init__(self, gyro_threshold_rad_s: float, accel_threshold_m_s2: float):
        self._gyro_threshold = gyro_threshold_rad_s
        self._accel_threshold = accel_threshold_m_s2
        self._position = None
        self._quaternion = None
        self._reference_force = None    # specific force (3,) m/s^2 at the pose's first IMU sample
        self._moved = False
        self.frozen_count = 0
        self.episode_count = 0

    def observe_imu(self, angular_velocity: np.ndarray, specific_force: np.ndarray) -> None:
        """One IMU sample: angular_velocity (3,) rad/s, specific_force (3,) m/s^2, body axes."""
        if self._position is None or self._moved:
            return
        if self._reference_force is None:
            self._reference_force = np.array(specific_force, dtype=float)
        self._moved = (float(np.linalg.norm(angular_velocity)) > self._gyro_threshold
                       or float(np.linalg.norm(specific_force - self._reference_force))
                       > self._accel_threshold)

    def is_frozen(self, position: np.ndarray, quaternion: np.ndarray) -> bool:
        """Whether this sample (position (3,) m, quaternion (4,)) repeats the previous one while
        the IMU moved. A different pose ends a freeze (episode_count back to 0)."""
        if self._position is not None and np.array_equal(position, self._position) \
                and np.array_equal(quaternion, self._quaternion):
            if self._moved:
                self.frozen_count += 1
                self.episode_count += 1
                return True
            return False
        self._position = np.array(position, dtype=float)
        self._quaternion = np.array(quaternion, dtype=float)
        self._reference_force = None
        self._moved = False
        self.episode_count = 0
        return False


class TimeInWindow:
    """How long a condition held in all within the last ``window_s`` s: :meth:`add` once per
    step (t s, increasing) with whether it holds; the time a step counts is since the previous
    step, at most MAX_STEP_S."""

    # s: a step longer than this (a stall of the caller) counts as this long in the window
    MAX_STEP_S = 0.05

    def __init__(self, window_s: float):
        self._window = window_s
        self._held = deque()          # (t s, time s) of the steps it held on, in the window
        self.total_s = 0.0            # s, the sum of those
        self._last_t = None           # s, the previous step

    def reset(self) -> None:
        self._held.clear()
        self.total_s = 0.0
        self._last_t = None

    def add(self, t: float, holds: bool) -> Optional[float]:
        """Take the step at t s; returns the time, s, it held within the window, or None when
        it held on no step there."""
        step = 0.0 if self._last_t is None else min(max(t - self._last_t, 0.0), self.MAX_STEP_S)
        self._last_t = t
        if holds:
            self._held.append((t, step))
            self.total_s += step
        while self._held and self._held[0][0] <= t - self._window + 1e-9:
            self.total_s -= self._held.popleft()[1]
        return self.total_s if self._held else None


class CrashDetector:
    """Upset and crash: :meth:`check` once per control step in flight returns why the motors
    must stop, or None (limits of SupervisorConfig)."""

    def __init__(self, config: SupervisorConfig):
        self._config = config
        self._tilted = TimeInWindow(config.upset_window_s)    # over-tilted steps
        self._crashing_since = None   # s, first step of the current ground-contact error

    def reset(self) -> None:
        self._tilted.reset()
        self._crashing_since = None

    def check(self, t: float, rotation: np.ndarray, position_error: np.ndarray,
              setpoint_acceleration: np.ndarray, height_above_takeoff_m: float,
              check_position: bool = True,
              raw_mocap: Optional[tuple] = None) -> Optional[str]:
        """t s; rotation (3, 3) world-from-body; position_error (3,) m (estimate - setpoint);
        setpoint_acceleration (3,) m/s^2 world ENU; height_above_takeoff_m: estimated height above
        the take-off point, m; check_position: whether a position error counts; raw_mocap: the
        newest raw mocap sample as (height above the take-off point m, position error (3,) m
        against the setpoint), or None (none fresh, or crash_raw_mocap off)."""
        config = self._config
        tilt = tilt_rad(rotation)
        tilted_s = self._tilted.add(t, tilt > math.radians(config.upset_tilt_deg))
        if tilted_s is not None and tilted_s >= config.upset_time_s - 1e-9:
            return (f'upset: tilted {math.degrees(tilt):.0f} deg now, beyond '
                    f'{config.upset_tilt_deg:.0f} deg for {tilted_s:.2f} s of the '
                    f'last {config.upset_window_s:g} s')
        angle_error = attitude_error_rad(rotation, setpoint_acceleration)
        heights = [height_above_takeoff_m]
        errors = [float(np.linalg.norm(position_error))]
        if raw_mocap is not None:
            heights.append(float(raw_mocap[0]))
            errors.append(float(np.linalg.norm(raw_mocap[1])))
        # Each source on its own: the estimate near the ground with its error, or the raw
        # sample near the ground with its error (never the height of one with the error of
        # the other: an outlier far off at hover height says nothing about the ground).
        grounded = [height < config.crash_height_m for height in heights]
        position_off = [check_position and error > config.crash_position_m for error in errors]
        attitude_off = angle_error > math.radians(config.crash_angle_deg)
        crashing = [g and (attitude_off or off) for g, off in zip(grounded, position_off)]
        if any(crashing):
            if self._crashing_since is None:
                self._crashing_since = t
            if t - self._crashing_since >= config.crash_time_s - 1e-9:
                source = 0 if crashing[0] else 1
                what = 'estimate' if source == 0 else 'raw mocap'
                return (f'crash: on the ground ({what}: {heights[source]:.2f} m above the '
                        f'take-off) with an attitude error of {math.degrees(angle_error):.0f} '
                        f'deg and a position error of {errors[source]:.2f} m for '
                        f'{t - self._crashing_since:.2f} s')
        else:
            self._crashing_since = None
        return None


class TakeoffCheck:
    """The take-off check: :meth:`check` once per control step of the take-off returns why the
    motors must stop, or None (limits of SupervisorConfig). A vehicle whose rotors cannot give
    the wrench its attitude needs (a row unmet: the allocation gave way) while it is off the
    attitude the setpoint needs is not held by its thrust: it would tip over once airborne."""

    def __init__(self, config: SupervisorConfig):
        self._config = config
        self._failing = TimeInWindow(config.upset_window_s)

    def reset(self) -> None:
        self._failing.reset()

    def check(self, t: float, rotation: np.ndarray, setpoint_acceleration: np.ndarray,
              unmet: np.ndarray, height_above_takeoff_m: float) -> Optional[str]:
        """t s; rotation (3, 3) world-from-body; setpoint_acceleration (3,) m/s^2 world ENU;
        unmet (4,) bool: the wrench rows [collective, roll, pitch, yaw] the step's bounded
        thrusts missed (ControlStep.unmet); height_above_takeoff_m: estimated, m (reported)."""
        config = self._config
        # the attitude error only on a saturated step (rare): the rule needs both
        failing = bool(np.any(unmet)) and attitude_error_rad(
            rotation, setpoint_acceleration) > math.radians(config.takeoff_angle_deg)
        failing_s = self._failing.add(t, failing)
        if failing_s is not None and failing_s >= config.takeoff_time_s - 1e-9:
            angle_error = attitude_error_rad(rotation, setpoint_acceleration)
            return (f'take-off: attitude not held with the thrust the rotors have (attitude '
                    f'error beyond {config.takeoff_angle_deg:.0f} deg with the rotors saturated '
                    f'for {failing_s:.2f} s of the last {config.upset_window_s:g} s, '
                    f'{math.degrees(angle_error):.0f} deg now, {height_above_takeoff_m:.2f} m '
                    f'above the take-off)')
        return None


class HeldFor:
    """Whether a condition has held without a break for ``duration_s`` s: :meth:`check` once per
    step (t s, increasing) with whether it holds now."""

    def __init__(self, duration_s: float):
        self._duration = duration_s
        self._since = None            # s, the first step of the current run of holds

    def reset(self) -> None:
        self._since = None

    def check(self, t: float, holds: bool) -> bool:
        if not holds:
            self._since = None
            return False
        if self._since is None:
            self._since = t
        return t - self._since >= self._duration - 1e-9


class LandedDetector:
    """Landed: :meth:`check` once per control step of a landing returns whether the vehicle has
    been down for landed_time_s (limits of SupervisorConfig)."""

    def __init__(self, config: SupervisorConfig):
        self._config = config
        self._down = HeldFor(config.landed_time_s)

    def reset(self) -> None:
        self._down.reset()

    def check(self, t: float, height_above_end_m: float, velocity: np.ndarray,
              angular_velocity: np.ndarray) -> bool:
        """t s; height_above_end_m: estimated height above the landing segment's end, m;
        velocity (3,) m/s world ENU; angular_velocity (3,) rad/s body."""
        config = self._config
        down = (height_above_end_m < config.landed_height_m
                and abs(float(velocity[2])) < config.landed_speed_z
                and float(np.hypot(velocity[0], velocity[1])) < config.landed_speed_xy
                and float(np.linalg.norm(angular_velocity))
                < math.radians(config.landed_rotation_deg_s))
        return self._down.check(t, down)


class GroundContactDetector:
    """Landed in the failsafe landing by dead reckoning, whose estimated height and velocity do
    not see the ground: :meth:`check` once per control step returns whether the ground has
    carried the vehicle for landed_time_s without a break (limits of SupervisorConfig).

    In the air the specific force is the thrust per unit mass (plus a little drag): commanding
    a collective of ground_thrust_fraction (0.6) of the hover's, the accelerometer reads about
    0.6 g and the vehicle sinks at 0.4 g. Reading g (within ground_force_tolerance) instead
    means something else carries the rest of the weight: the ground. With roll and pitch rates below
    landed_rotation_deg_s (not tipping; yaw is left out as in PX4: a vehicle turning on the
    ground is still down). PX4's land detector without a valid vertical velocity has no
    acceleration check (a TODO in MulticopterLandDetector) and waits 8 s at minimum thrust;
    the force comparison is that check."""

    def __init__(self, config: SupervisorConfig):
        self._config = config
        self._down = HeldFor(config.landed_time_s)

    def reset(self) -> None:
        self._down.reset()

    def check(self, t: float, thrust_ratio: float, specific_force: np.ndarray,
              angular_velocity: np.ndarray) -> bool:
        """t s; thrust_ratio: the commanded collective thrust over the hover's (row 0 of the
        A-hat times the thrusts, over g; eqn.dynamicmodel2); specific_force (3,) m/s^2 and
        angular_velocity (3,) rad/s, body FLU, as measured."""
        config = self._config
        down = (thrust_ratio <= config.ground_thrust_fraction
                and abs(float(np.linalg.norm(specific_force)) - GRAVITY)
                < config.ground_force_tolerance_m_s2
                and float(np.hypot(angular_velocity[0], angular_velocity[1]))
                < math.radians(config.landed_rotation_deg_s))
        return self._down.check(t, down)
