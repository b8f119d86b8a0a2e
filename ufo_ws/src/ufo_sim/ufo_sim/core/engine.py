"""The simulation engine: one platform through a hand-held calibration and then a flight, in
lockstep control ticks (docs/architecture.md, "Lockstep").

Phase 'calibration' (when calibration_seconds > 0): the body follows a HandMotion kinematically;
module IMU samples are computed analytically from it. Then the platform is put down at rest on the
ground and phase 'flight' runs PyBullet dynamics with the commanded thrusts; the module IMUs come
from the PyBullet state. In both phases module i's true specific force is (eqn.imu0 about the CM)
  f_i = R_i^T [R^T (a_cm - g) + alpha x p_i + omega x (omega x p_i)],  gyro_i = R_i^T omega
with p_i the IMU position from the CM in body axes.

Faults (ufo_sim.core.faults, from a fault file) act on what the engine delivers and applies; the
flight faults' times count from the take-off command (``takeoff_s``, sim time) and are applied
per control tick: the rotor factors, the mass, the gust and the torque of the tick that starts
at flight time t are those of t (so a fault starts at most one tick, 6.7 ms, late), /ufo/imu is
absent at tick ends inside an imu_stale window, mocap faults act on the capture stamps.

SimConfig.profile (ufo_sim.core.profiles): None or ideal runs the above as it always did; a
hardware profile flies hardware.HardwareRigidBodySim (rotor drag, induced inflow, body drag, each
module's curve, tilt, lag and battery) in a Dryden wind sampled per control tick, with the payload
perturbed (hardware.perturb_payload: ``model`` is then that truth), vibration on the IMUs while
the rotors spin, the mocap's rigid-body fit noise and, when the profile has one, its radio link
(sensors.MocapLinkModel: one latency per run, in order, drops in bursts; docs/sim_profiles.md).
"""

import heapq
import math
from dataclasses import dataclass, field
from typing import Mapping, Optional, Tuple

import numpy as np
from ufo_common.core.constants import GRAVITY
from ufo_common.core.parameters import config_from_parameters
from ufo_common.core.rotation import quaternion_multiply, quaternion_to_matrix

from ufo_sim.core.faults import FaultSchedule, MocapFaults
from ufo_sim.core.hand_motion import HandMotion, rotation_vector_quaternion
from ufo_sim.core.hardware import HardwareRigidBodySim, draw_hardware, perturb_payload
from ufo_sim.core.physics import RigidBodySim
from ufo_sim.core.platform import RigidBodyModel
from ufo_sim.core.profiles import DEFAULT_PROFILE, SimProfile, load_sim_profile
from ufo_sim.core.sensors import (ImuErrorConfig, ImuSensor, MocapLinkModel, MocapModel,
                                  VibrationNoise)
from ufo_sim.core.wind import DrydenWind

PHASE_CALIBRATION = 'calibration'
PHASE_FLIGHT = 'flight'
_JITTER_SIGMAS = 6.0          # IMU measurements are scheduled this many jitter sigmas ahead
_TIME_EPS = 1e-9              # s, tolerance of time comparisons on the step grid
_GRAVITY_UP = np.array([0.0, 0.0, GRAVITY])     # m/s^2, world: -g, read only
_GRAVITY_UP.setflags(write=False)


class SimConfigError(ValueError):
    """A SimConfig field is out of range; the message names it."""


class ThrustCommandError(ValueError):
    """A thrust command has the wrong shape or a non-finite element; the message names it."""


class EngineStateError(RuntimeError):
    """The engine was used out of order (advance before start, start twice)."""


@dataclass(frozen=True)
class SimConfig:
    """Rates (Hz), noise, latency and phases of a run. physics_rate_hz must be a multiple of
    control_rate_hz and module_imu_rate_hz; mocap captures land on the first physics step at or
    after each 1/mocap_rate_hz.

    calibration_seconds: hand motion before the flight, s (0: none, start on the ground);
    calibration_still_seconds: still part at its start, s; hand_height_m: CM height of the hand
    motion, m; hand_max_rate_rad_s: its peak body rate; imu_errors: the module IMUs;
    attitude_imu_errors: the flight controller's IMU behind /ufo/imu (its bias and scale are
    calibrated on board, so noise only by default); attitude_noise_rad: 1-sigma per axis of the
    /ufo/imu orientation; motor_time_constant_s: first-order motor lag, s; initial_xy_m: reference
    point (GC) position on the ground, m, world; initial_yaw_rad: initial heading, rad;
    profile: the SimProfile (ufo_sim.core.profiles; None or an ideal one: the controller's own
    model, the engine's original path; 'hardware': aerodynamics, wind, per-module rotors and
    batteries, vibration, an unknown payload; docs/sim_profiles.md).
    """
    physics_rate_hz: float = 1200.0
    control_rate_hz: float = 150.0
    module_imu_rate_hz: float = 100.0
    mocap_rate_hz: float = 75.0
    mocap_latency_s: Tuple[float, float] = (0.1, 0.3)
    mocap_drop_probability: float = 0.02
    mocap_position_noise_m: float = 0.0005
    mocap_orientation_noise_rad: float = 0.0
    calibration_seconds: float = 0.0
    calibration_still_seconds: float = 3.0
    hand_height_m: float = 1.0
    hand_max_rate_rad_s: float = 3.0
    imu_errors: ImuErrorConfig = ImuErrorConfig()
    attitude_imu_errors: ImuErrorConfig = ImuErrorConfig(gyro_bias_sigma=0.0,
                                                         accel_bias_sigma=0.0,
                                                         scale_factor_sigma=0.0)
    attitude_noise_rad: float = float(np.radians(0.2))
    motor_time_constant_s: float = 0.03
    initial_xy_m: Tuple[float, float] = (0.0, 0.0)
    initial_yaw_rad: float = 0.0
    profile: Optional[SimProfile] = None

    @property
    def hardware(self) -> bool:
        """True when the profile is not ideal (the hardware-like physics and sensors run)."""
        return self.profile is not None and not self.profile.is_ideal

    def __post_init__(self):
        for name in ('physics_rate_hz', 'control_rate_hz', 'module_imu_rate_hz', 'mocap_rate_hz',
                     'hand_height_m', 'hand_max_rate_rad_s'):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise SimConfigError(f'{name}: must be a positive number, got {value!r}')
        for name in ('calibration_seconds', 'calibration_still_seconds', 'attitude_noise_rad',
                     'motor_time_constant_s', 'mocap_drop_probability', 'mocap_position_noise_m',
                     'mocap_orientation_noise_rad'):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise SimConfigError(f'{name}: must be a finite number >= 0, got {value!r}')
        if self.mocap_rate_hz > self.physics_rate_hz:
            raise SimConfigError(f'mocap_rate_hz: must not exceed physics_rate_hz '
                                 f'({self.physics_rate_hz}), got {self.mocap_rate_hz}')
        for name in ('control_rate_hz', 'module_imu_rate_hz'):
            ratio = self.physics_rate_hz / getattr(self, name)
            if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
                raise SimConfigError(f'{name}: physics_rate_hz ({self.physics_rate_hz}) must be '
                                     f'an integer multiple of it, got {getattr(self, name)}')
        if 0 < self.calibration_seconds <= self.calibration_still_seconds:
            raise SimConfigError(f'calibration_still_seconds: must be shorter than '
                                 f'calibration_seconds ({self.calibration_seconds}), got '
                                 f'{self.calibration_still_seconds}')
        for name in ('imu_errors', 'attitude_imu_errors'):
            if not isinstance(getattr(self, name), ImuErrorConfig):
                raise SimConfigError(f'{name}: expected an ImuErrorConfig')
        if self.profile is not None and not isinstance(self.profile, SimProfile):
            raise SimConfigError('profile: expected a SimProfile (profiles.load_sim_profile)')
        latency = np.asarray(self.mocap_latency_s, dtype=float)
        if latency.shape != (2,) or not np.all(np.isfinite(latency)) \
                or not 0.0 <= latency[0] <= latency[1]:
            raise SimConfigError(f'mocap_latency_s: expected (low, high) with 0 <= low <= high, '
                                 f'got {self.mocap_latency_s!r}')
        if self.mocap_drop_probability >= 1.0:
            raise SimConfigError(f'mocap_drop_probability: must be < 1, got '
                                 f'{self.mocap_drop_probability}')
        initial = np.asarray(self.initial_xy_m, dtype=float)
        if initial.shape != (2,) or not np.all(np.isfinite(initial)) \
                or not math.isfinite(self.initial_yaw_rad):
            raise SimConfigError(f'initial_xy_m / initial_yaw_rad: expected 2 finite numbers and '
                                 f'a finite angle, got {self.initial_xy_m!r}, '
                                 f'{self.initial_yaw_rad!r}')


def sim_config_from_parameters(values: Mapping) -> SimConfig:
    """SimConfig from the sim node's parameters by name (config/sim.yaml: 'calibration_seconds',
    'still_seconds', 'mocap.latency_min', 'imu.accel_bias_sigma', ...); keys it does not name are
    node settings and ignored, missing ones keep SimConfig's defaults. The sim node and the
    ROS-free closed loop both build their engine this way. 'profile': a profile name or file
    (profiles.load_sim_profile; SimProfileError naming the key of a bad file); missing, the sim
    node's default (profiles.DEFAULT_PROFILE, 'hardware')."""
    defaults = SimConfig()
    imu_errors = config_from_parameters(ImuErrorConfig, values, prefix='imu.')
    return SimConfig(
        calibration_seconds=values.get('calibration_seconds', defaults.calibration_seconds),
        calibration_still_seconds=values.get('still_seconds', defaults.calibration_still_seconds),
        imu_errors=imu_errors,
        mocap_latency_s=(values.get('mocap.latency_min', defaults.mocap_latency_s[0]),
                         values.get('mocap.latency_max', defaults.mocap_latency_s[1])),
        mocap_drop_probability=values.get('mocap.drop_probability',
                                          defaults.mocap_drop_probability),
        motor_time_constant_s=values.get('motor_time_constant', defaults.motor_time_constant_s),
        profile=load_sim_profile(values.get('profile', DEFAULT_PROFILE)))


@dataclass(frozen=True, eq=False)
class ModuleImuSample:
    """One module IMU reading: module_id (0 = control module); stamp_s, s; gyro (3,) rad/s and
    accel (3,) m/s^2 specific force, module frame."""
    module_id: int
    stamp_s: float
    gyro: np.ndarray
    accel: np.ndarray


@dataclass(frozen=True, eq=False)
class AttitudeSample:
    """The flight controller's /ufo/imu sample: stamp_s, s; quaternion (4,) xyzw world-from-body
    with noise; gyro (3,) rad/s and accel (3,) m/s^2 of the control module, body axes."""
    stamp_s: float
    quaternion: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray


@dataclass(frozen=True, eq=False)
class TruthState:
    """Ground truth at a tick: position (3,) m and velocity (3,) m/s of the reference point (GC
    of the IMUs), world ENU; quaternion (4,) xyzw world-from-body; angular_velocity (3,) rad/s,
    body; cm_position (3,) m, world."""
    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    cm_position: np.ndarray


@dataclass(frozen=True, eq=False)
class TickOutput:
    """Everything sampled in one control tick (t_prev, time_s]: module_imu (tuple of
    ModuleImuSample, stamp order), attitude at time_s (None when an imu_stale fault withholds
    the tick's /ufo/imu sample), mocap (tuple of MocapSample delivered in the tick), truth at
    time_s, applied_thrust (N,) N the lagged rotor thrusts at time_s (a degraded rotor's after
    its factor)."""
    time_s: float
    phase: str
    module_imu: tuple
    attitude: Optional[AttitudeSample]
    mocap: tuple
    truth: TruthState
    applied_thrust: np.ndarray


@dataclass(frozen=True, eq=False)
class _Kinematics:
    """CM motion at one instant (world position/velocity/acceleration, body rates)."""
    position: np.ndarray
    quaternion: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    angular_velocity: np.ndarray
    angular_acceleration: np.ndarray


@dataclass(order=True)
class _PendingImu:
    measure_s: float
    module_id: int
    stamp_s: float = field(compare=False)


class SimulationEngine:
    """Runs one platform in control ticks. model: RigidBodyModel (truth); config: SimConfig;
    rng: np.random.Generator (split into independent streams per sensor and the hand motion);
    faults: FaultSchedule validated for this platform's rotor count, or None; takeoff_s: sim
    time of the take-off command, s, the origin of the flight faults' times (required when
    there are flight faults). Faults draw nothing from ``rng``: a faulty run's sensor noise is
    the healthy run's of the same seed.

    Exposes ``model`` (the truth flown: under a hardware profile the payload-perturbed one),
    ``config``, ``time_s``, ``phase``, ``calibration_end_s``, ``tick_s``, ``hand_motion``,
    ``hardware_draw`` (the hardware profile's per-run draws, or None).
    ``module_imus_in_flight`` (default True): False delivers no module IMU sample released in
    the flight phase and spends no time on them (the sim node, which publishes none then);
    the rest of a run is the same either way.
    Call :meth:`start` once, then :meth:`advance` per tick; :meth:`close` frees PyBullet.
    """

    def __init__(self, model: RigidBodyModel, config: SimConfig, rng: np.random.Generator,
                 faults: Optional[FaultSchedule] = None, takeoff_s: Optional[float] = None):
        if not isinstance(model, RigidBodyModel):
            raise SimConfigError('model: expected a RigidBodyModel (platform.build_model)')
        if not isinstance(config, SimConfig):
            raise SimConfigError('config: expected a SimConfig')
        if not isinstance(rng, np.random.Generator):
            raise SimConfigError('rng: a np.random.Generator is required')
        faults = faults if faults is not None else FaultSchedule((), model.num_rotors)
        if not isinstance(faults, FaultSchedule) or faults.num_rotors != model.num_rotors:
            raise SimConfigError(f'faults: expected a FaultSchedule for {model.num_rotors} '
                                 f'rotors (faults.load_faults)')
        if faults.has_flight_faults and (takeoff_s is None or not math.isfinite(takeoff_s)):
            raise SimConfigError(f'takeoff_s: the flight faults need the take-off time, got '
                                 f'{takeoff_s!r}')
        self.faults = faults
        self._takeoff_s = 0.0 if takeoff_s is None else float(takeoff_s)
        self._mocap_faults = MocapFaults(faults, self._takeoff_s)
        self._mass_factor = 1.0
        self.model = model
        self.config = config
        num_imus = model.num_rotors + 1
        streams = rng.spawn(num_imus + 4)
        self._wind = self._vibration = self._attitude_vibration = None
        if config.hardware:
            # spawned after the ideal streams, so those are the ideal run's for the same seed
            draw_rng, wind_rng, vibration_rng = rng.spawn(3)
            self.hardware_draw = draw_hardware(config.profile, model.num_rotors,
                                               config.motor_time_constant_s, draw_rng)
            model = perturb_payload(model, self.hardware_draw.payload_cm_offset,
                                    self.hardware_draw.payload_inertia_factor,
                                    self.hardware_draw.payload_mass_factor)
            self.model = model
            wind = config.profile.wind
            self._wind = DrydenWind(wind.steady_speed, wind.sigma_horizontal,
                                    wind.sigma_vertical, wind.length_horizontal,
                                    wind.length_vertical, wind.advection_speed,
                                    1.0 / config.control_rate_hz, wind_rng)
            vibration = config.profile.imu_vibration
            self._vibration = VibrationNoise(vibration.module_accel, vibration.module_gyro,
                                             vibration.reference_thrust, vibration_rng)
            self._attitude_vibration = VibrationNoise(
                vibration.attitude_accel, vibration.attitude_gyro, vibration.reference_thrust,
                vibration_rng)
        else:
            self.hardware_draw = None
        self.dt = 1.0 / config.physics_rate_hz
        self.steps_per_tick = int(round(config.physics_rate_hz / config.control_rate_hz))
        self.steps_per_imu = int(round(config.physics_rate_hz / config.module_imu_rate_hz))
        self.tick_s = self.steps_per_tick * self.dt
        self._imus = [ImuSensor(config.imu_errors, config.module_imu_rate_hz, streams[k])
                      for k in range(num_imus)]
        self._attitude_imu = ImuSensor(config.attitude_imu_errors, config.control_rate_hz,
                                       streams[num_imus])
        self._attitude_rng = streams[num_imus + 1]
        position_noise_m = config.mocap_position_noise_m
        orientation_noise_rad = config.mocap_orientation_noise_rad
        if config.hardware:       # the rigid-body fit's noise on top of the cameras'
            position_noise_m = math.hypot(position_noise_m,
                                          config.profile.mocap.fit_position_noise)
            orientation_noise_rad = math.hypot(orientation_noise_rad,
                                               config.profile.mocap.fit_orientation_noise)
        if config.hardware and config.profile.mocap.has_link:
            link = config.profile.mocap
            self._mocap = MocapLinkModel(
                config.mocap_rate_hz, (link.link_latency_min, link.link_latency_max),
                link.link_jitter, link.burst_start_probability, link.burst_mean_samples,
                position_noise_m, orientation_noise_rad, rng=streams[num_imus + 2])
        else:
            self._mocap = MocapModel(config.mocap_rate_hz, tuple(config.mocap_latency_s),
                                     config.mocap_drop_probability, position_noise_m,
                                     orientation_noise_rad, rng=streams[num_imus + 2])
        if config.hardware:
            self._physics = HardwareRigidBodySim(model, self.dt, config.profile,
                                                 self.hardware_draw)
        else:
            self._physics = RigidBodySim(model, self.dt, config.motor_time_constant_s)
        self._imu_from_cm = model.imu_positions_body + model.gc_from_cm      # (N+1, 3) body
        self._imu_rotations_t = np.transpose(model.imu_rotations, (0, 2, 1))  # body -> module
        half_yaw = config.initial_yaw_rad / 2.0
        self._yaw_quaternion = np.array([0.0, 0.0, math.sin(half_yaw), math.cos(half_yaw)])
        gc_xy = np.asarray(config.initial_xy_m, dtype=float)
        yaw_rotation = quaternion_to_matrix(*self._yaw_quaternion, normalise=False)
        cm_xy = gc_xy - (yaw_rotation @ model.gc_from_cm)[:2]
        self._ground_cm = np.r_[cm_xy, self._physics.resting_cm_height]
        if config.calibration_seconds > 0.0:
            ticks = math.ceil(config.calibration_seconds / self.tick_s - _TIME_EPS)
            self._calibration_end_step = ticks * self.steps_per_tick
            self._hand = HandMotion(config.calibration_seconds, config.calibration_still_seconds,
                                    rng=streams[num_imus + 3],
                                    max_rate_rad_s=config.hand_max_rate_rad_s,
                                    origin=(cm_xy[0], cm_xy[1], config.hand_height_m))
        else:
            self._calibration_end_step = 0
            self._hand = None
        # _is_calibration_time's bound, s (-inf without calibration), asked per IMU sample
        self._calibration_until_s = (self.calibration_end_s + _TIME_EPS if self._hand is not None
                                     else -math.inf)
        self._placed_on_ground = False
        self._imu_lead_s = (config.imu_errors.read_delay_max_s
                            + _JITTER_SIGMAS * config.imu_errors.time_jitter_sigma_s + self.dt)
        self._next_imu_stamp_index = 0
        self._pending_imu = []       # heap of _PendingImu by measurement time
        self._measured_imu = []      # (release time, stamp, module_id, ModuleImuSample)
        self._step = 0
        self._started = False
        self._command = np.zeros(model.num_rotors)
        self._gust = np.zeros(3)
        self._knock = np.zeros(3)        # N m, body FLU: a torque fault
        self.module_imus_in_flight = True

    # --- public state -------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Sim time of the latest tick, s."""
        return self._step * self.dt

    @property
    def calibration_end_s(self) -> float:
        """End of the calibration phase, s (a tick boundary; 0 without calibration)."""
        return self._calibration_end_step * self.dt

    @property
    def phase(self) -> str:
        """'calibration' or 'flight' at time_s."""
        return self._phase_at_step(self._step)

    @property
    def hand_motion(self) -> Optional[HandMotion]:
        """The calibration trajectory (CM in world, attitude before initial_yaw_rad), or None."""
        return self._hand

    @property
    def mocap_stats(self) -> Tuple[int, int]:
        """(captured, dropped) mocap samples so far."""
        return self._mocap.captured, self._mocap.dropped

    @property
    def mocap_link_latency_s(self) -> Optional[float]:
        """The run's mocap latency (s) drawn by the profile's radio link, or None without one."""
        return (self._mocap.flight_latency_s if isinstance(self._mocap, MocapLinkModel)
                else None)

    def close(self) -> None:
        """Free the PyBullet client."""
        self._physics.close()

    def __enter__(self) -> 'SimulationEngine':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _phase_at_step(self, step: int) -> str:
        if self._hand is not None and step <= self._calibration_end_step:
            return PHASE_CALIBRATION
        return PHASE_FLIGHT

    def _is_calibration_time(self, t: float) -> bool:
        return t <= self._calibration_until_s

    # --- ticks --------------------------------------------------------------------------------
    def start(self) -> TickOutput:
        """Sensors at t = 0 (the platform at rest: in the hand, or on the ground)."""
        if self._started:
            raise EngineStateError('start: already started')
        self._started = True
        return self._run_tick(0, 0)

    def advance(self, thrust: np.ndarray) -> TickOutput:
        """Apply ``thrust`` (N,) N for one control tick and return what was sampled in it.

        Thrust is ignored during calibration (the hand holds the platform); negative elements are
        clipped to 0 by the motors. ThrustCommandError for a wrong shape or non-finite element.
        """
        if not self._started:
            raise EngineStateError('advance: call start() first')
        thrust = np.asarray(thrust, dtype=float)
        if thrust.shape != (self.model.num_rotors,):
            raise ThrustCommandError(f'thrust: expected shape ({self.model.num_rotors},), got '
                                     f'{thrust.shape}')
        finite = np.isfinite(thrust)
        if not finite.all():
            bad = int(np.flatnonzero(~finite)[0])
            raise ThrustCommandError(f'thrust[{bad}]: must be finite, got {thrust[bad]}')
        start_step = self._step
        flight_time = start_step * self.dt - self._takeoff_s
        # A degraded rotor: its command scaled, so its lagged thrust and drag torque are too
        # (exact under the motors' clip, factor <= 1).
        self._command = thrust * self.faults.thrust_factors(flight_time)
        self._gust = self.faults.external_force(flight_time)
        self._knock = self.faults.external_torque(flight_time)
        if self._wind is not None:
            self._physics.set_wind(self._wind.step())
        mass_factor = self.faults.mass_factor(flight_time)
        if mass_factor != self._mass_factor and self._placed_on_ground:
            self._physics.set_mass_factor(mass_factor)
            self._mass_factor = mass_factor
        return self._run_tick(start_step, start_step + self.steps_per_tick)

    def _run_tick(self, start_step: int, end_step: int) -> TickOutput:
        """Sample everything in (start_step, end_step] (steps); flight ticks step PyBullet."""
        end_s = end_step * self.dt
        flight = self._phase_at_step(end_step) == PHASE_FLIGHT
        if flight and not self._placed_on_ground:
            self._place_on_ground()
        self._schedule_imu(end_s)
        imu_due = []
        while self._pending_imu and self._pending_imu[0].measure_s <= end_s + _TIME_EPS:
            imu_due.append(heapq.heappop(self._pending_imu))
        imu_steps = [min(max(int(round(p.measure_s / self.dt)), start_step), end_step)
                     for p in imu_due]
        mocap_steps = [max(math.ceil(t / self.dt - _TIME_EPS), start_step)
                       for t in self._mocap.due_times(end_s)]
        steps = sorted(set(imu_steps) | set(mocap_steps) | {end_step})
        # Calibration-time IMU measurements use their exact instant (delays are not quantised
        # to steps); one vectorised hand-motion evaluation serves the whole tick.
        exact_times = sorted({p.measure_s for p in imu_due
                              if self._is_calibration_time(p.measure_s)})
        if flight:
            at_step = self._flight_kinematics(start_step, steps)
        hand_times = exact_times + ([] if flight else [step * self.dt for step in steps])
        hand = self._hand_at_times(np.array(hand_times)) if hand_times else []
        if not flight:
            at_step = dict(zip(steps, hand[len(exact_times):]))
        exact = dict(zip(exact_times, hand))
        groups = {}                 # instant -> (kinematics, the measurements taken then)
        for pending, step in zip(imu_due, imu_steps):
            key = pending.measure_s if pending.measure_s in exact else ('step', step)
            kinematics = exact.get(pending.measure_s) or at_step[step]
            groups.setdefault(key, (kinematics, []))[1].append(pending)
        for kinematics, measurements in groups.values():
            self._measure_modules(measurements, kinematics)
        for step in mocap_steps:
            kinematics = at_step[step]
            self._mocap.capture(step * self.dt, self._reference_pose(kinematics)[0],
                                kinematics.quaternion)
        self._step = end_step
        final = at_step[end_step]
        attitude = self._attitude(end_s, final)   # drawn even when withheld: same noise stream
        if flight and self.faults.attitude_missing(end_s - self._takeoff_s):
            attitude = None
        return TickOutput(
            time_s=end_s, phase=self._phase_at_step(end_step),
            module_imu=self._release_imu(end_s), attitude=attitude,
            mocap=self._mocap_faults.apply(self._mocap.deliveries(end_s)),
            truth=self._truth(final), applied_thrust=self._physics.applied_thrust)

    # --- kinematics ---------------------------------------------------------------------------
    def _place_on_ground(self) -> None:
        self._physics.set_kinematic(self._ground_cm, self._yaw_quaternion)
        self._physics.reset_motors(np.zeros(self.model.num_rotors))
        self._placed_on_ground = True

    def _hand_at_times(self, times: np.ndarray) -> list:
        motion = self._hand.sample_many(times)
        result = []
        for k in range(len(times)):
            quaternion = quaternion_multiply(self._yaw_quaternion, motion.quaternion[k])
            result.append(_Kinematics(
                position=motion.position[k], quaternion=quaternion,
                rotation=quaternion_to_matrix(*quaternion.tolist(), normalise=False),
                velocity=motion.velocity[k],
                acceleration=motion.acceleration[k], angular_velocity=motion.angular_velocity[k],
                angular_acceleration=motion.angular_acceleration[k]))
        return result

    def _flight_kinematics(self, start_step: int, steps) -> dict:
        """Step PyBullet through the tick with the command, reading the state at ``steps``."""
        result = {}
        current = start_step
        for step in steps:
            if step > current:
                self._physics.step(self._command, step - current, self._gust, self._knock)
                current = step
            state = self._physics.state()
            result[step] = _Kinematics(state.position, state.quaternion, state.rotation,
                                       state.velocity, state.acceleration, state.angular_velocity,
                                       state.angular_acceleration)
        return result

    # --- sensors ------------------------------------------------------------------------------
    @staticmethod
    def _specific_force_body(kinematics: _Kinematics, points: np.ndarray) -> np.ndarray:
        """(K,3) specific force at ``points`` (K,3) m from the CM, body axes (eqn.imu0):
        R^T (a - g) + alpha x p + omega x (omega x p) = R^T (a - g) + (alpha_x + omega_x^2) p."""
        # Python floats: the same products as numpy scalars', at a fraction of their cost
        wx, wy, wz = kinematics.angular_velocity.tolist()
        ax, ay, az = kinematics.angular_acceleration.tolist()
        # eqn.imu2: R^T R'' = omega_x omega_x + alpha_x
        lever = np.array([[-wy * wy - wz * wz, wx * wy - az, wx * wz + ay],
                          [wx * wy + az, -wx * wx - wz * wz, wy * wz - ax],
                          [wx * wz - ay, wy * wz + ax, -wx * wx - wy * wy]])
        gravity_free = kinematics.acceleration + _GRAVITY_UP
        return kinematics.rotation.T @ gravity_free + points @ lever.T

    def _schedule_imu(self, end_s: float) -> None:
        """Queue each module's measurement for every IMU stamp that may be measured by end_s."""
        while self._next_imu_stamp_index * self.steps_per_imu * self.dt \
                <= end_s + self._imu_lead_s + _TIME_EPS:
            stamp = self._next_imu_stamp_index * self.steps_per_imu * self.dt
            for module_id, sensor in enumerate(self._imus):
                measured_s, sensor_stamp = sensor.sample_times(stamp)
                heapq.heappush(self._pending_imu,
                               _PendingImu(measured_s, module_id, sensor_stamp))
            self._next_imu_stamp_index += 1

    def _measure_modules(self, measurements: list, kinematics: _Kinematics) -> None:
        """Module IMU samples of ``measurements`` (one instant) held until their release; with
        ``module_imus_in_flight`` off, only those released in the calibration phase."""
        if not self.module_imus_in_flight:
            measurements = self._skip_flight_releases(measurements)
            if not measurements:
                return
        ids = [pending.module_id for pending in measurements]
        forces = self._specific_force_body(kinematics, self._imu_from_cm[ids])
        to_module = self._imu_rotations_t[ids]                         # (K, 3, 3)
        gyros = to_module @ kinematics.angular_velocity                   # (K, 3)
        accels = np.matmul(to_module, forces[:, :, None])[:, :, 0]        # (K, 3)
        rotor_thrust = self._physics.applied_thrust if self._vibration is not None else None
        for pending, gyro_true, accel_true in zip(measurements, gyros, accels):
            gyro, accel = self._imus[pending.module_id].measure_unchecked(gyro_true, accel_true)
            if rotor_thrust is not None and not self._is_calibration_time(pending.stamp_s):
                # a propelling module shakes with its rotor, the control module with the mean
                thrust = (rotor_thrust[pending.module_id - 1] if pending.module_id
                          else float(rotor_thrust.mean()))
                gyro_shake, accel_shake = self._vibration.sample(thrust)
                gyro, accel = gyro + gyro_shake, accel + accel_shake
            mode = (self.faults.module_imu_mode(pending.module_id)
                    if self._is_calibration_time(pending.stamp_s) else None)
            if mode == 'missing':
                continue
            if mode is not None:     # 'zeros' or 'nan': a dead or broken IMU, every axis
                fill = 0.0 if mode == 'zeros' else np.nan
                gyro, accel = np.full(3, fill), np.full(3, fill)
            sample = ModuleImuSample(pending.module_id, pending.stamp_s, gyro, accel)
            release = max(pending.stamp_s, pending.measure_s)
            self._measured_imu.append((release, pending.stamp_s, pending.module_id, sample))

    def _skip_flight_releases(self, measurements: list) -> list:
        """The measurements released in the calibration phase (a tick that ends by
        calibration_end_s). A skipped one still takes its vibration draw, which shares its
        stream with the /ufo/imu sensor's: everything else a run delivers stays the same."""
        kept = []
        rotor_thrust = self._physics.applied_thrust if self._vibration is not None else None
        for pending in measurements:
            if self._is_calibration_time(max(pending.stamp_s, pending.measure_s)):
                kept.append(pending)
            elif rotor_thrust is not None and not self._is_calibration_time(pending.stamp_s):
                self._vibration.sample(rotor_thrust[pending.module_id - 1] if pending.module_id
                                       else float(rotor_thrust.mean()))
        return kept

    def _release_imu(self, end_s: float) -> tuple:
        ready = [entry for entry in self._measured_imu if entry[0] <= end_s + _TIME_EPS]
        if not ready:
            return ()
        self._measured_imu = [entry for entry in self._measured_imu
                              if entry[0] > end_s + _TIME_EPS]
        return tuple(entry[3] for entry in sorted(ready, key=lambda entry: entry[1:3]))

    def _reference_pose(self, kinematics: _Kinematics) -> Tuple[np.ndarray, np.ndarray]:
        """(position (3,) world, velocity (3,) world) of the GC of the IMUs."""
        (wx, wy, wz), (gx, gy, gz) = (kinematics.angular_velocity.tolist(),
                                      self.model.gc_from_cm.tolist())
        omega_cross_arm = np.array([wy * gz - wz * gy, wz * gx - wx * gz, wx * gy - wy * gx])
        return (kinematics.position + kinematics.rotation @ self.model.gc_from_cm,
                kinematics.velocity + kinematics.rotation @ omega_cross_arm)

    def _attitude(self, t: float, kinematics: _Kinematics) -> AttitudeSample:
        noise = rotation_vector_quaternion(
            self._attitude_rng.normal(0.0, self.config.attitude_noise_rad, 3))
        force = self._specific_force_body(kinematics, self._imu_from_cm[:1])[0]
        gyro, accel = self._attitude_imu.measure_unchecked(kinematics.angular_velocity, force)
        if self._attitude_vibration is not None and not self._is_calibration_time(t):
            gyro_shake, accel_shake = self._attitude_vibration.sample(
                float(self._physics.applied_thrust.mean()))
            gyro, accel = gyro + gyro_shake, accel + accel_shake
        return AttitudeSample(t, quaternion_multiply(kinematics.quaternion, noise), gyro, accel)

    def _truth(self, kinematics: _Kinematics) -> TruthState:
        position, velocity = self._reference_pose(kinematics)
        return TruthState(position, kinematics.quaternion, velocity,
                          kinematics.angular_velocity, kinematics.position)
