"""The flight stack behind the controller node, ROS-free: modes, mission, feedback and failsafe.

:class:`FlightStack` takes what the node receives as arrays (the control module's IMU sample,
delayed mocap, the A-hat) and the operator's commands (arm, take off, land, disarm), and returns
the rotor thrusts for every IMU sample. The controller node is a thin layer around it; a ROS-free
closed loop (ufo_sim.core.closed_loop) drives the same object, so both fly identically.

Clocking: one control step per IMU sample (150 Hz, as PX4's rate loop runs on the gyro), the A-hat
update (eqn.adaptivelaw) every ``control_rate / adaptation_rate`` steps: 25 Hz of sample time.

Modes: disarmed -> armed (needs an A-hat, an IMU sample and fresh mocap) -> takeoff -> hover
(-> trajectory -> hover, with a helix) -> landing -> disarmed (automatically once landed).
Thrusts are zero unless flying. A take-off is refused, with the segment named, when its
setpoints need more than THRUST_MARGIN of the modules' full collective thrust.

Position feedback (``position_source``): 'filter' (default) fuses the delayed mocap with the
control module's accelerometer and predicts over the latency (core.position_filter, our
extension); 'mocap' is the paper's way (a line fit through the latest mocap samples).

Failsafe (no accepted mocap for ``supervisor.mocap_timeout`` while flying): the vehicle lands
where it is. The filter dead-reckons on the IMU alone, the landing segment starts from there;
near its end the setpoint sinks on below the end height at ``failsafe_sink_speed`` (the estimate
reaching the ground is no evidence), and the motors stop once the ground carries the vehicle
(the commanded thrust well below the hover's while the accelerometer reads g; core.supervisor),
or ``failsafe_disarm_after`` s after the segment's end, whatever the mocap does meanwhile.
From the failsafe on a saturated step holds every row's integral
(AdaptiveGeometricController.freeze_integral_on_saturation): dead reckoning cannot see the
ground, and the integrals must not wind up on its reaction at touchdown.

Supervisor (core.supervisor, ``FlightConfig.supervisor``): mocap samples pass an innovation gate
and a frozen-pose check before they are fused (a rejected one counts as missing); an upset, a
crash or a take-off that does not hold its attitude stops the motors; a landing disarms once the
vehicle is down (the mission timer stays the fallback); :meth:`FlightStack.watchdog` answers
moments without an IMU sample.
SupervisorConfig.off() gives the stack as it was before the supervisor.

Units: s, m, rad, N; world ENU, body FLU (the control module's IMU frame).
"""

import math
from dataclasses import dataclass, replace
from typing import Mapping, Optional, Union

import numpy as np
from ufo_common.core.arrays import checked_array
from ufo_common.topics import CONFIG_MATRIX, IMU, MOCAP_POSE
from ufo_common.core.parameters import Switch, config_from_parameters, nested, parameter

from .controller import (
    ADAPTATION_BOUND,
    AdaptiveGeometricController,
    ControllerGains,
    ControllerInputError,
    ControlStep,
    SingularConfigurationError,
    VehicleState,
)
from .allocation import ALLOCATIONS
from .position_filter import InertialMocapFilter, NoMocapError
from .se3_controller import Se3Controller, Se3Gains
from .state_estimation import MocapTracker
from .supervisor import (CrashDetector, FrozenPoseDetector, GroundContactDetector,
                         LandedDetector, SupervisorConfig, TakeoffCheck, tilt_rad)
from .trajectory import FlatOutput, HelixPlan, HoverMission

FLYING_MODES = ('takeoff', 'hover', 'trajectory', 'landing', 'failsafe')
POSITION_SOURCES = ('filter', 'mocap')
# ours (core.controller) or the SE(3) baseline (core.se3_controller), on the same A-hat
ALGORITHMS = ('ufo', 'se3')
# Gate rejections are reported at most this often, with a count.
REJECTION_REPORT_INTERVAL_S = 1.0
# A take-off is refused when its setpoints ask for more than this share of the modules' full
# collective thrust: the rest is the attitude loop's authority.
THRUST_MARGIN = 0.8
FEASIBILITY_STEP_S = 0.02   # s between the setpoints a take-off checks
# /ufo/imu older than this many control periods in flight: a sample is missing, the watchdog
# holds the hover trim (reported only after supervisor.imu_stale_s).
IMU_LATE_PERIODS = 0.5


class FlightConfigError(ValueError):
    """A flight-stack setting is out of range; the message names it."""


class ConfigMatrixRejected(ValueError):
    """An A-hat was not taken; the message says why."""


@dataclass(frozen=True)
class FlightConfig:
    """Settings of the flight stack. gains: ControllerGains (paper Table "Controller gains");
    control_rate_hz: IMU rate that clocks the step, Hz; adaptation_rate_hz: A-hat update rate,
    Hz (0: no adaptation); mocap_velocity_window: samples of the paper's line fit (a drop-out
    longer than supervisor.mocap_timeout_s ends it); mocap_latency_compensation:
    extrapolate that fit to the IMU time; position_source: 'filter' or 'mocap';
    lateral_force_time_constant_s: the position filter's low-pass of the body x, y specific
    force in flight, s (core.position_filter; 0: off); lateral_force_fast_time_constant_s (s)
    and lateral_force_gate_m_s2 (m/s^2): that low-pass's gate, which lets a step of force
    through at the fast time constant; lateral_force_gate_sigmas: the gate at least this many
    RMS of the measured vibration (0: the fixed gate);
    takeoff_duration_s, landing_duration_s: mission segments, s; hover_position: (3,) m world ENU;
    takeoff_wait_error_m, takeoff_slow_error_m, takeoff_max_delay_s: the take-off governor (m, m,
    s; FlightStack: the take-off setpoint slows while the position error exceeds slow_error and
    waits at wait_error, 0: off);
    failsafe_disarm_after_s: motors stop this long after the failsafe landing ends, s;
    failsafe_sink_speed_m_s, failsafe_sink_acceleration_m_s2: in the failsafe the setpoint sinks
    on below the landing's end height from this speed (m/s), speeding up at this rate (m/s^2;
    FlightStack);
    helix: the paper's trajectory flight (a HelixPlan) after the take-off, or None: hover;
    adaptation_bound: the adaptation's projection box, a fraction of each A-hat row's largest
    calibrated magnitude (AdaptiveGeometricController); supervisor: the SupervisorConfig
    (its off() is the stack before the supervisor); algorithm: 'ufo' (our adaptive controller,
    ``gains``) or 'se3' (the SE(3) baseline of core.se3_controller with ``se3_gains``, on the
    same A-hat and allocation); allocation: 'ours' (core.allocation.allocate: within the limits
    through A-hat's null space) or 'clip' (the paper: A-hat^+ v clipped to each rotor's range),
    for either algorithm."""
    gains: ControllerGains = nested(ControllerGains, prefix='gains.')
    control_rate_hz: float = parameter(
        150.0, name='control_rate', unit='Hz', low=10.0, high=1000.0, read_only=True,
        description=f'rate of {IMU.name} that clocks the control step (one step per '
                    'sample)')
    adaptation_rate_hz: float = parameter(
        25.0, name='adaptation_rate', unit='Hz', low=0.0, high=1000.0,
        description='rate of the A-hat update (eqn.adaptivelaw), in sample time; 0 disables '
                    'adaptation')
    mocap_velocity_window: int = parameter(
        5, low=2, high=100, description='position_source mocap: samples in the velocity line fit')
    mocap_latency_compensation: bool = parameter(
        False, description='position_source mocap: extrapolate the line fit to the IMU time')
    position_source: str = parameter(
        'filter', choices=POSITION_SOURCES,
        description='filter: mocap fused with the IMU over the latency; mocap: the paper (line '
                    'fit through the delayed mocap)')
    lateral_force_time_constant_s: float = parameter(
        1.0, name='position_filter.lateral_force_time_constant', unit='s', low=0.0, high=10.0,
        description='position_source filter: time constant of the low-pass of the body x, y '
                    'specific force before fusion, in flight (vibration; 0: off)')
    lateral_force_fast_time_constant_s: float = parameter(
        0.02, name='position_filter.lateral_force_fast_time_constant', unit='s', low=0.001,
        high=1.0, description='position_source filter: time constant of the fast low-pass that '
                              'the lateral low-pass restarts from when its gate opens')
    lateral_force_gate_m_s2: float = parameter(
        0.8, name='position_filter.lateral_force_gate', unit='m/s^2', low=0.01, high=100.0,
        description='position_source filter: the lateral low-pass restarts from the fast one '
                    'when they differ by more than this (a push, a gust)')
    # 4.5: platform A's vibration keeps the 0.8 floor; a vehicle whose rotors hover nearer their
    # maximum shakes harder and its gate follows (core.position_filter; docs/sim_profiles.md)
    lateral_force_gate_sigmas: float = parameter(
        4.5, name='position_filter.lateral_force_gate_sigmas', low=0.0, high=100.0,
        description='position_source filter: the gate is at least this many times the measured '
                    'RMS vibration of the fast low-pass (0: the fixed lateral_force_gate)')
    takeoff_duration_s: float = parameter(
        5.0, name='mission.takeoff_duration', unit='s', low=0.5, high=60.0,
        description='take-off segment duration')
    takeoff_wait_error_m: float = parameter(
        0.07, name='mission.takeoff_governor.wait_error', unit='m', low=0.0, high=1.0,
        description='take-off governor: the take-off setpoint waits while the position error is '
                    'this large (0: no governor); above LIFTOFF_HEIGHT, so a heavy vehicle\'s '
                    'weight search still starts')
    takeoff_slow_error_m: float = parameter(
        0.03, name='mission.takeoff_governor.slow_error', unit='m', low=0.0, high=1.0,
        description='take-off governor: below this position error the take-off setpoint moves '
                    'at full speed; from here to wait_error ever slower')
    # 2 s: the model-error take-offs use 0.4-0.5 s; a vehicle that cannot lift sits no longer
    takeoff_max_delay_s: float = parameter(
        2.0, name='mission.takeoff_governor.max_delay', unit='s', low=0.0, high=60.0,
        description='take-off governor: the take-off ends at most this much later than '
                    'planned (and before a helix starts)')
    landing_duration_s: float = parameter(
        6.0, name='mission.landing_duration', unit='s', low=0.5, high=60.0,
        description='landing segment duration')
    hover_position: tuple = parameter(
        (0.0, 0.0, 0.8), name='mission.hover_position', unit='m, world ENU',
        description='hover setpoint after take-off (the paper hovers at 0.8 m)')
    failsafe_disarm_after_s: float = parameter(
        4.0, name='failsafe.disarm_after', unit='s', low=0.0, high=30.0,
        description='motors stop this long after the failsafe landing segment ends (the '
                    'fallback of the ground contact)')
    failsafe_sink_speed_m_s: float = parameter(
        0.2, name='failsafe.sink_speed', unit='m/s', low=0.01, high=2.0,
        description='failsafe: the setpoint sinks on from this speed below the landing end '
                    'height until the ground contact (or the timer) stops the motors')
    failsafe_sink_acceleration_m_s2: float = parameter(
        0.2, name='failsafe.sink_acceleration', unit='m/s^2', low=0.0, high=5.0,
        description='failsafe: the sinking setpoint speeds up at this rate (the dead-reckoned '
                    'velocity can be off by the sink speed after a touchdown)')
    helix: Optional[HelixPlan] = nested(HelixPlan, prefix='mission.helix.', default=None,
                                        switch=Switch(
        name='mission.trajectory', on='helix', off='hover', off_value=lambda: None,
        description="hover: take off, hover, land on call; helix: the paper's trajectory flight "
                    "(hover, then the helix of mission.helix.*, then hover)"))
    adaptation_bound: float = parameter(
        ADAPTATION_BOUND, low=0.01, high=10.0,
        description="A-hat stays within this fraction of each row's largest calibrated magnitude "
                    "of the calibrated value (projection of eqn.adaptivelaw)")
    supervisor: SupervisorConfig = nested(SupervisorConfig, prefix='supervisor.', switch=Switch(
        name='supervisor.enabled', on=True, off=False, off_value=SupervisorConfig.off,
        description='false: the flight stack without its supervisor (no mocap gate, no freeze, '
                    'crash or landed check, no IMU watchdog, failsafe at 0.5 s); the other '
                    'supervisor.* are then ignored'))
    algorithm: str = parameter(
        'ufo', choices=ALGORITHMS,
        description='ufo: our adaptive geometric controller (gains.*); se3: the SE(3) baseline '
                    '(Lee et al. 2010, se3.*) on the same A-hat and allocation')
    se3_gains: Se3Gains = nested(Se3Gains, prefix='se3.')
    allocation: str = parameter(
        'ours', choices=ALLOCATIONS,
        description="thrusts out of a rotor's range: ours: redistributed through A-hat's null "
                    "space (attitude first when that fails); clip: the paper, A-hat^+ v clipped")

    def __post_init__(self):
        if self.algorithm not in ALGORITHMS:
            raise FlightConfigError(f'algorithm: one of {ALGORITHMS}, got {self.algorithm!r}')
        if self.allocation not in ALLOCATIONS:
            raise FlightConfigError(f'allocation: one of {ALLOCATIONS}, got '
                                    f'{self.allocation!r}')
        if self.position_source not in POSITION_SOURCES:
            raise FlightConfigError(f"position_source: one of {POSITION_SOURCES}, got "
                                    f"{self.position_source!r}")
        if not self.control_rate_hz > 0:
            raise FlightConfigError(f'control_rate_hz: must be > 0, got {self.control_rate_hz}')
        if self.takeoff_wait_error_m > 0.0 and not \
                self.takeoff_slow_error_m < self.takeoff_wait_error_m:
            raise FlightConfigError(
                f'mission.takeoff_governor.slow_error: must be below wait_error '
                f'({self.takeoff_wait_error_m} m), got {self.takeoff_slow_error_m}')
        if not self.adaptation_rate_hz >= 0:
            raise FlightConfigError(f'adaptation_rate_hz: must be >= 0, got '
                                    f'{self.adaptation_rate_hz}')
        object.__setattr__(self, 'hover_position', tuple(float(v) for v in checked_array(
            self.hover_position, 'hover_position', (3,), FlightConfigError)))

    @classmethod
    def from_parameters(cls, values: Mapping) -> 'FlightConfig':
        """From the controller node's parameters by name (the fields' ``parameter`` specs:
        'gains.k_d', 'control_rate', 'mission.hover_position', ...; a ROS 2 parameters file
        holds only what differs from the defaults); keys it does not name are node settings and
        ignored, missing ones keep their defaults. The node and the ROS-free closed loop both
        build their stack this way. A refused value raises FlightConfigError naming it."""
        try:
            return config_from_parameters(cls, values)
        except FlightConfigError:
            raise
        except ValueError as err:
            raise FlightConfigError(str(err)) from None


EVENT_LEVELS = ('info', 'warning', 'error')
# An adaptation step skipped (a near-singular A-hat) is reported at most this often, with a count.
ADAPTATION_REPORT_INTERVAL_S = 1.0


@dataclass(frozen=True)
class FlightEvent:
    """Something the flight stack decided or refused. kind: one word a program can match
    ('mode': a mode change or a landing detected; 'failsafe': mocap lost, a landing by dead
    reckoning, or its end; 'refusal'; 'command'; 'rejection': mocap samples the innovation gate
    or the frozen-pose check rejected, and gate resets; 'crash': an upset, a crash or the
    take-off check stopped the motors; 'watchdog': /ufo/imu stale in flight, or back;
    'adaptation'; 'fault'); level: 'info', 'warning' or 'error'; message: one line for a
    person."""
    kind: str
    level: str
    message: str

    def __post_init__(self):
        if self.level not in EVENT_LEVELS:
            raise ValueError(f'level: one of {EVENT_LEVELS}, got {self.level!r}')


@dataclass(frozen=True)
class FlightOutput:
    """What one IMU sample produced. thrust (N,) N (zeros unless flying; N = 0 before an A-hat);
    step: the controller's ControlStep or None when it did not run; setpoint: the FlatOutput it
    tracked or None; state: the VehicleState it used or None; events: the FlightEvents of this
    sample, in order."""
    thrust: np.ndarray
    step: Optional[ControlStep]
    setpoint: Optional[FlatOutput]
    state: Optional[VehicleState]
    events: tuple


class FlightStack:
    """Modes, mission, position feedback, control and adaptation for one vehicle (module
    docstring). Feed it with :meth:`add_mocap` and :meth:`step`; command it with :meth:`arm`,
    :meth:`takeoff`, :meth:`land`, :meth:`disarm`, each returning (accepted, message). A
    command asking for the mode the vehicle is already in (arm when armed, take off while taking
    off, land while landing, disarm when disarmed) is accepted and changes nothing, as PX4's
    commander accepts an arm of an armed vehicle: a client that lost the answer asks again
    (ufo_common.node_support.call_trigger)."""

    def __init__(self, config: FlightConfig):
        self.filter = InertialMocapFilter(
            lateral_force_time_constant_s=config.lateral_force_time_constant_s,
            lateral_force_fast_time_constant_s=config.lateral_force_fast_time_constant_s,
            lateral_force_gate=config.lateral_force_gate_m_s2,
            lateral_force_gate_sigmas=config.lateral_force_gate_sigmas)
        self.controller: Optional[Union[AdaptiveGeometricController, Se3Controller]] = None
        self._calibration = None           # (A-hat (4, N), max thrust (N,) N) as calibrated
        self._configure(config)
        self.mode = 'disarmed'
        self.steps = 0                    # control steps flown
        self.failsafe_count = 0
        self._last_imu_time: Optional[float] = None
        self._failsafe_end: Optional[float] = None
        self._sink_start: Optional[tuple] = None   # (s, z m): the failsafe's setpoint sinks on
        self._adaptation_skipped = 0
        self._adaptation_reported_at = -math.inf
        self._frozen_reported = 0          # frozen samples the last 'moving again' counted
        self._pending_events = []          # decided between steps (mocap), reported by the next
        self._first_rejected_capture = None    # s, of the current run of gate rejections
        self._rejections_unreported = 0
        self._rejection_reported_at = -math.inf
        self._takeoff_height = math.nan    # m, z of the take-off point
        # the take-off governor: position error of the newest step m, its time s, delay left s
        self._governor = (0.0, math.nan, 0.0)
        # (capture s, position (3,) m) of the newest finite, not frozen mocap sample, accepted
        # or gate-rejected: crash evidence only, never fed to the control
        self._raw_mocap = None
        self._landing_end_height = math.nan    # m, z the landing segment ends at
        self._last_thrust = np.zeros(0)    # N, the newest command
        self._last_tilt = math.nan         # rad, of the newest IMU sample
        self._watchdog_reported = False
        self._holding_trim = False         # the watchdog holds the hover trim (IMU late)
        self.imu_watchdog_active = False   # the newest answer was the watchdog's, not a step's
        self.last_decision = 'none'        # message of the newest event, for /diagnostics

    def _configure(self, config: FlightConfig) -> None:
        """Build what the config decides (a tracker or freeze detector only when its own
        settings change: they hold mocap history and counts)."""
        old, self.config = getattr(self, 'config', None), config
        rate = config.control_rate_hz
        self._adapt_every = (max(1, round(rate / config.adaptation_rate_hz))
                             if config.adaptation_rate_hz > 0 else 0)
        self._adapt_dt = self._adapt_every / rate if self._adapt_every else 0.0
        sup = self._supervisor = config.supervisor
        tracking = (config.mocap_velocity_window, sup.mocap_timeout_s,
                    config.mocap_latency_compensation)
        if old is None or tracking != (old.mocap_velocity_window, old.supervisor.mocap_timeout_s,
                                       old.mocap_latency_compensation):
            self._tracker = MocapTracker(window=tracking[0], max_age_s=tracking[1],
                                         latency_compensation=tracking[2])
        if old is None or (sup.freeze_gyro_rad_s, sup.freeze_accel_m_s2) != (
                old.supervisor.freeze_gyro_rad_s, old.supervisor.freeze_accel_m_s2):
            self._frozen = FrozenPoseDetector(sup.freeze_gyro_rad_s, sup.freeze_accel_m_s2)
        self._mission = HoverMission(takeoff_duration_s=config.takeoff_duration_s,
                                     landing_duration_s=config.landing_duration_s,
                                     hover_position=np.asarray(config.hover_position),
                                     helix=config.helix)
        self._crash = CrashDetector(sup)
        self._takeoff_check = TakeoffCheck(sup)
        self._landed = LandedDetector(sup)
        self._ground_contact = GroundContactDetector(sup)
        if self._calibration is not None and (config.gains, config.adaptation_bound) != (
                old.gains, old.adaptation_bound):
            self._build_controller(*self._calibration)

    def reconfigure(self, config: FlightConfig) -> Optional[str]:
        """Take new settings between flights; None when taken, else why not (one line). Only
        while disarmed with the last mission over, as a take-off needs (a new mission, new
        detectors), and
        with the same control_rate_hz (the node's clock and the IMU rate fix it). New gains or
        adaptation_bound rebuild the controller from the calibrated A-hat: what the adaptation
        learned in earlier flights is dropped, as with a new calibration."""
        if self.mode != 'disarmed':
            return f'{self.mode}: settings change only while disarmed'
        now = self._now()
        phase = self._mission.phase(now) if math.isfinite(now) else 'idle'
        if phase not in ('idle', 'landed'):
            # as for a take-off (the mission of a flight cut short is not over)
            return f"the last flight's mission has not ended (in its {phase} segment)"
        if config.control_rate_hz != self.config.control_rate_hz:
            return 'control_rate_hz: fixed while the stack runs'
        self._configure(config)
        return None

    @property
    def num_rotors(self) -> int:
        return 0 if self.controller is None else self.controller.num_rotors

    @property
    def last_imu_time(self) -> Optional[float]:
        """Stamp of the newest IMU sample taken, s (None before the first)."""
        return self._last_imu_time

    # --- inputs -------------------------------------------------------------------------------
    def set_config_matrix(self, a_hat, max_thrust) -> None:
        """Take a calibrated A-hat (4, N), N >= 4, and the modules' max thrusts (N,) N. Only on
        the ground (disarmed or armed); ConfigMatrixRejected says why otherwise."""
        a_hat = np.asarray(a_hat, dtype=float)
        max_thrust = np.asarray(max_thrust, dtype=float)
        if a_hat.ndim != 2 or a_hat.shape[0] != 4 or a_hat.shape[1] < 4 \
                or max_thrust.shape != (a_hat.shape[1],) or not np.all(np.isfinite(a_hat)) \
                or not np.all(max_thrust > 0):
            raise ConfigMatrixRejected(
                f'A-hat of shape {a_hat.shape} (need 4 x N, N >= 4, finite) with max_thrust of '
                f'shape {max_thrust.shape} (need N values > 0)')
        if self.mode not in ('disarmed', 'armed'):
            raise ConfigMatrixRejected('a new A-hat is taken only on the ground')
        try:
            self._build_controller(a_hat, max_thrust)
        except SingularConfigurationError as err:
            raise ConfigMatrixRejected(str(err)) from None
        self._calibration = (a_hat, max_thrust)

    def _build_controller(self, a_hat: np.ndarray, max_thrust: np.ndarray) -> None:
        if self.config.algorithm == 'se3':
            self.controller = Se3Controller(self.config.se3_gains, a_hat, max_thrust,
                                            control_period_s=1.0 / self.config.control_rate_hz,
                                            allocation=self.config.allocation)
        else:
            self.controller = AdaptiveGeometricController(
                self.config.gains, a_hat, max_thrust,
                adaptation_bound=self.config.adaptation_bound,
                control_period_s=1.0 / self.config.control_rate_hz,
                allocation=self.config.allocation)

    def add_mocap(self, capture_stamp_s: float, position, quaternion) -> None:
        """One mocap sample: capture time s, position (3,) m world ENU, quaternion (4,)
        [x, y, z, w] world-from-body. Non-finite or out-of-order samples are dropped; with the
        supervisor, frozen ones and those the innovation gate rejects too (counted; what it
        decides comes with the next step's events)."""
        sup = self._supervisor
        if not sup.screens_mocap:     # before the supervisor: every usable sample fused
            if self._tracker.add(capture_stamp_s, position, quaternion):
                self.filter.add_mocap(capture_stamp_s, position)
                self._keep_raw_mocap(capture_stamp_s, position)
            return
        position = np.asarray(position, dtype=float)
        quaternion = np.asarray(quaternion, dtype=float)
        if sup.freeze_detection and self._frozen.is_frozen(position, quaternion):
            if self._frozen.episode_count == 1:
                self._decide(FlightEvent('rejection', 'warning', (
                    'mocap pose frozen (bit-identical with fresh stamps while the IMU shows '
                    'motion): rejected as missing')))
            return
        self._keep_raw_mocap(capture_stamp_s, position)
        if self._frozen.episode_count == 0 and self._frozen_reported < self._frozen.frozen_count:
            self._frozen_reported = self._frozen.frozen_count
            self._decide(FlightEvent('rejection', 'info', (
                f'mocap pose moving again ({self._frozen.frozen_count} frozen sample(s) '
                f'rejected in all)')))
        # The gate guards the flight only: on the ground (hand-held calibration, a vehicle
        # carried) the IMU-only prediction is poor and a wrong filter at take-off is worse.
        gate = sup.gate if self.mode in FLYING_MODES else math.inf
        rejected_before = self.filter.rejected_mocap_gate
        used = self.filter.add_mocap(capture_stamp_s, position, gate, sup.gate_floor_m)
        if self.filter.rejected_mocap_gate > rejected_before:
            used = self._after_gate_rejection(float(capture_stamp_s), position)
        elif used:
            self._first_rejected_capture = None
        if used:
            self._tracker.add(capture_stamp_s, position, quaternion)

    def step(self, t: float, rotation: np.ndarray, angular_velocity: np.ndarray,
             specific_force: np.ndarray) -> FlightOutput:
        """One IMU sample of the control module at t s (after the previous one): rotation (3, 3)
        world-from-body, angular_velocity (3,) rad/s and specific_force (3,) m/s^2 in body axes,
        all finite. Returns the thrusts for it (FlightOutput)."""
        events, self._pending_events = self._pending_events, []
        if self.imu_watchdog_active and self._watchdog_reported:
            events.append(FlightEvent('watchdog', 'info', f'{IMU.name} back after '
                                                          f'{t - self._last_imu_time:.2f} s'))
        self.imu_watchdog_active = self._watchdog_reported = self._holding_trim = False
        self._last_imu_time = t
        self._last_tilt = tilt_rad(rotation)
        # the failsafe's manoeuvres are no vibration: a gate raised by them kept the low-pass
        # lagging in the blind landing (dropout_permanent on D: 21 cm, 10 cm without)
        self.filter.add_imu(t, rotation, specific_force, in_flight=self.mode != 'disarmed',
                            measure_vibration=self.mode != 'failsafe')
        self._frozen.observe_imu(angular_velocity, specific_force)
        thrust = np.zeros(self.num_rotors)
        step = setpoint = state = None
        if self.mode in FLYING_MODES:
            setpoint = self._setpoint(t)
            try:
                state = self._vehicle_state(t, rotation, angular_velocity, events)
                step = self.controller.step(state, setpoint)
                if self.mode == 'takeoff':
                    self._governor = (float(np.linalg.norm(state.position - setpoint.position)),
                                      *self._governor[1:])
            except (ControllerInputError, NoMocapError) as err:
                events.append(FlightEvent('failsafe', 'error', f'control step impossible ({err}): '
                                                               f'motors stopped, disarmed'))
                self.mode = 'disarmed'
            else:
                thrust = step.thrust
                self.steps += 1
                if self._adapt_every and self.steps % self._adapt_every == 0 \
                        and self.mode != 'failsafe':
                    self._adapt(t, events)
                if self._supervise(t, state, setpoint, step, specific_force, events):
                    thrust = np.zeros(self.num_rotors)
                else:
                    self._advance_mode(t, events)
        if not np.all(np.isfinite(thrust)):
            events.append(FlightEvent('failsafe', 'error',
                                      'non-finite thrust computed: motors stopped, disarmed'))
            self.mode = 'disarmed'
            thrust = np.zeros(self.num_rotors)
        self._last_thrust = thrust
        if events:
            self.last_decision = events[-1].message
        return FlightOutput(thrust=thrust, step=step, setpoint=setpoint, state=state,
                            events=tuple(events))

    def watchdog(self, t_now: float) -> FlightOutput:
        """A moment t_now s (the IMU stamps' clock) at which no IMU sample arrived, so no step
        can run. In flight, with /ufo/imu older than supervisor.imu_stale_s, it reports once
        (kind 'watchdog'); from IMU_LATE_PERIODS control periods on it holds the controller's
        hover trim (A_hat^+ g_v within the thrust limits, the A-hat adapted so far); older than
        imu_timeout_s the motors stop (disarmed): without attitude nothing can fly a landing,
        and an open-loop hold of an unstable attitude diverges within a second
        (docs/safety.md). Otherwise it returns the last command (zeros on the ground) and no
        event. imu_watchdog_active tells whether this
        answer replaces a step's (until the next IMU sample).

        Why the trim, not the last command: the last command carries that step's feedback (with
        the integral action, C s on a noisy s: rotor differences of 0.2-0.4 N in hover on A),
        which held open loop for 0.3 s spins the vehicle up to 3 rad/s; the trim applies no
        feedback torque (docs/safety.md, "IMU gap")."""
        events, self._pending_events = self._pending_events, []
        sup = self._supervisor
        age = t_now - self._last_imu_time if self._last_imu_time is not None else math.nan
        late = sup.imu_watchdog and age > IMU_LATE_PERIODS / self.config.control_rate_hz
        if late and self.mode in FLYING_MODES and not self._holding_trim:
            self._holding_trim = True
            self._last_thrust = self.controller.hover_thrust()
        stale = sup.imu_watchdog and age > sup.imu_stale_s
        if stale and self.mode in FLYING_MODES:
            self.imu_watchdog_active = True
            if not self._watchdog_reported:
                self._watchdog_reported = True
                events.append(FlightEvent('watchdog', 'warning', (
                    f'{IMU.name} stale for {age:.2f} s in {self.mode}: holding the hover trim')))
            if age > sup.imu_timeout_s:
                events.append(FlightEvent('failsafe', 'error', (
                    f'no {IMU.name} for {age:.2f} s: no attitude to land on, motors stopped, '
                    f'disarmed')))
                self.failsafe_count += 1
                self.mode = 'disarmed'
        thrust = (self._last_thrust.copy() if self.mode in FLYING_MODES and self._last_thrust.size
                  else np.zeros(self.num_rotors))
        self._last_thrust = thrust
        if events:
            self.last_decision = events[-1].message
        return FlightOutput(thrust=thrust, step=None, setpoint=None, state=None,
                            events=tuple(events))

    @property
    def holding_trim(self) -> bool:
        """Whether the watchdog's answer is the hover trim (an IMU sample is late in flight)."""
        return self._holding_trim

    def health(self, t_now: float) -> dict:
        """What /diagnostics shows, by name (values are numbers or strings): mode,
        mocap_age_s (since the newest accepted capture, nan before one), mocap_accepted,
        mocap_rejected_gate, mocap_frozen, mocap_resets, imu_age_s (t_now - the newest IMU
        stamp, nan before one), tilt_deg, failsafe_count, last_decision."""
        f = self.filter
        return {
            'mode': self.mode,
            'mocap_age_s': f.age(t_now) if f.mocap_used else math.nan,
            'mocap_accepted': f.mocap_used,
            'mocap_rejected_gate': f.rejected_mocap_gate,
            'mocap_frozen': self._frozen.frozen_count,
            'mocap_resets': f.position_resets,
            'imu_age_s': (t_now - self._last_imu_time if self._last_imu_time is not None
                          else math.nan),
            'tilt_deg': math.degrees(self._last_tilt),
            'failsafe_count': self.failsafe_count,
            'last_decision': self.last_decision,
        }

    def mocap_age(self, t: float) -> float:
        """s since the newest used mocap capture (NoMocapError before the first)."""
        return self.filter.age(t)

    # --- commands -----------------------------------------------------------------------------
    def arm(self) -> tuple:
        now = self._now()
        if self.controller is None:
            return False, (f'refused: no A-hat on {CONFIG_MATRIX.name} yet (run the calibration '
                           f'first)')
        if self.mode == 'armed':
            return True, 'already armed'
        if self.mode != 'disarmed':
            return False, f'refused: already {self.mode}'
        if not math.isfinite(now):
            return False, f'refused: no {IMU.name} sample yet'
        if self._mocap_stale(now):
            return False, (f'refused: no fresh {MOCAP_POSE.name} (the controller needs position '
                           f'feedback)')
        self.mode = 'armed'
        self._crash.reset()
        self._takeoff_check.reset()
        self._landed.reset()
        self._ground_contact.reset()
        self.controller.reset_accumulator()
        self.controller.reset_disturbance_estimate()
        return True, 'armed'

    def disarm(self) -> tuple:
        self.mode = 'disarmed'
        return True, 'disarmed: motors stopped'

    def takeoff(self) -> tuple:
        if self.mode == 'takeoff':
            return True, 'already taking off'
        if self.mode != 'armed':
            return False, f'refused: {self.mode}, not armed'
        now = self._now()
        if self._mission.phase(now) not in ('idle', 'landed'):
            return False, ('refused: the last flight\'s landing segment has not ended yet (it '
                           'was cut short by a landing detected or a crash)')
        position, _ = self._position_velocity(now)
        refusal = self._infeasible(self._mission.plan(now, position, 0.0), now)
        if refusal:
            return False, f'refused: {refusal}'
        self._mission.takeoff(now, position, yaw=0.0)
        self._takeoff_height = float(position[2])
        helix = self.config.helix
        self._governor = (0.0, now, min(self.config.takeoff_max_delay_s, math.inf if helix is None
                                        else helix.start_after_s - self.config.takeoff_duration_s))
        self.mode = 'takeoff'
        return True, (f'taking off from [{position[0]:.2f}, {position[1]:.2f}, '
                      f'{position[2]:.2f}] m ({self._mocap_report()})')

    def land(self) -> tuple:
        if self.mode == 'landing':
            return True, 'already landing'
        if self.mode not in ('takeoff', 'hover', 'trajectory'):
            return False, f'refused: {self.mode}, not flying'
        now = self._now()
        self._start_landing(now, self._position_velocity(now)[0])
        self.mode = 'landing'
        return True, 'landing'

    # --- internals ----------------------------------------------------------------------------
    def _infeasible(self, segments, now: float) -> Optional[str]:
        """Why the planned flight asks for more thrust than the modules have, or None. The
        thrust per unit mass a setpoint needs is |P_d'' + g e_z|; at full throttle the modules
        give sum_i A_hat[0, i] T_max,i (row 0 of A-hat is 1/m per rotor, eqn.dynamicmodel2)."""
        gravity = self.controller.gravity
        available = float(self.controller.a_hat[0] @ self.controller.max_thrust)
        limit = THRUST_MARGIN * available
        if gravity > limit:
            return (f'cannot hover: it needs {gravity:.2f} m/s^2 of thrust per unit mass, the '
                    f'modules give {available:.2f} at full throttle ({limit:.2f} usable)')
        for name, segment in segments:
            times = np.arange(segment.start_time_s, segment.end_time_s + FEASIBILITY_STEP_S,
                              FEASIBILITY_STEP_S)
            needed = [np.linalg.norm(segment.sample(t).acceleration + [0.0, 0.0, gravity])
                      for t in times]
            worst = int(np.argmax(needed))
            if needed[worst] > limit:
                return (f'the {name} segment needs {needed[worst]:.2f} m/s^2 of thrust per unit '
                        f'mass at {times[worst] - now:.1f} s after take-off; the modules give '
                        f'{limit:.2f} ({THRUST_MARGIN:.0%} of full throttle, the rest for '
                        f'attitude)')
        return None

    def _mocap_report(self) -> str:
        f, tracker = self.filter, self._tracker
        late = tracker.dropped_out_of_order + f.dropped_mocap_out_of_order
        unusable = tracker.dropped_non_finite + f.dropped_mocap_outside_history
        return f'mocap: {f.mocap_used} samples fused, {late} out of order, {unusable} unusable'

    def _now(self) -> float:
        return self._last_imu_time if self._last_imu_time is not None else math.nan

    def _position_velocity(self, t: float):
        if self.config.position_source == 'filter' or self.mode == 'failsafe':
            return self.filter.estimate(t)
        position, velocity, _ = self._tracker.estimate(t)
        return position, velocity

    def _mocap_stale(self, t: float) -> bool:
        """No usable mocap for supervisor.mocap_timeout_s at t: with the supervisor's screening
        only accepted samples count (the filter's newest fused capture)."""
        timeout = self._supervisor.mocap_timeout_s
        if self._supervisor.screens_mocap:
            return self.filter.is_stale(t, timeout)
        return self._tracker.is_stale(t, timeout)

    def _decide(self, event: FlightEvent) -> None:
        """Queue an event decided between steps (the next step or watchdog reports it)."""
        self._pending_events.append(event)

    def _after_gate_rejection(self, capture: float, position: np.ndarray) -> bool:
        """Count a gate rejection, report them once a second, and reset the filter's position to
        this sample once rejections have lasted gate_reset_s (a gate must not reject the truth
        for ever). Returns whether the sample was used (by a reset)."""
        sup = self._supervisor
        self._rejections_unreported += 1
        if self._first_rejected_capture is None:
            self._first_rejected_capture = capture
        if capture - self._rejection_reported_at >= REJECTION_REPORT_INTERVAL_S:
            self._decide(FlightEvent('rejection', 'warning', (
                f'{self._rejections_unreported} mocap sample(s) rejected by the innovation gate '
                f'(newest {self.filter.last_gate_distance:.1f} SD, gate {sup.gate_sigma:g} SD): '
                f'counted as missing')))
            self._rejections_unreported = 0
            self._rejection_reported_at = capture
        lasted = capture - self._first_rejected_capture
        if sup.gate_reset_s > 0.0 and lasted >= sup.gate_reset_s:
            self._first_rejected_capture = None
            if self.filter.reset_position(capture, position):
                self._decide(FlightEvent('rejection', 'warning', (
                    f'mocap rejected by the gate for {lasted:.2f} s: filter reset to the mocap '
                    f'position')))
                return True
        return False

    def _keep_raw_mocap(self, capture_stamp_s, position) -> None:
        """Keep a sample as the newest raw mocap if it is finite and newer (crash evidence)."""
        position = np.asarray(position, dtype=float)
        if position.shape == (3,) and np.all(np.isfinite(position)) \
                and math.isfinite(capture_stamp_s) \
                and (self._raw_mocap is None or capture_stamp_s > self._raw_mocap[0]):
            self._raw_mocap = (float(capture_stamp_s), position.copy())

    def _raw_mocap_evidence(self, t: float, setpoint: FlatOutput) -> Optional[tuple]:
        """(height above the take-off point m, position error (3,) m against the current
        setpoint) of the newest raw mocap sample captured within supervisor.mocap_timeout_s of
        t, or None. The sample is up to the mocap latency (0.1-0.3 s) old; the setpoint moves a
        few cm in that time at most, far below crash_position."""
        sup = self._supervisor
        if not sup.crash_raw_mocap or self._raw_mocap is None \
                or t - self._raw_mocap[0] > sup.mocap_timeout_s:
            return None
        position = self._raw_mocap[1]
        return float(position[2]) - self._takeoff_height, position - setpoint.position

    def _start_landing(self, t: float, position: np.ndarray) -> None:
        self._mission.land(t, position)
        self._landing_end_height = min(self._takeoff_height, float(position[2]))
        self._landed.reset()
        self._ground_contact.reset()

    def _supervise(self, t: float, state: VehicleState, setpoint: FlatOutput, step: ControlStep,
                   specific_force: np.ndarray, events) -> bool:
        """The crash, take-off and landed checks of one flying step (specific_force (3,) m/s^2
        body, as measured); True when they disarmed."""
        sup = self._supervisor
        unmet = step.unmet
        height = float(state.position[2]) - self._takeoff_height
        if sup.takeoff_check and self.mode == 'takeoff':
            reason = self._takeoff_check.check(t, state.rotation, setpoint.acceleration, unmet,
                                               height)
            if reason:
                events.append(FlightEvent('crash', 'error', f'{reason}: motors stopped, '
                                                            f'disarmed'))
                self.mode = 'disarmed'
                return True
        if sup.crash_check:
            if self.mode == 'failsafe':
                # horizontal errors only: the setpoint sinks below the ground on purpose and
                # the dead-reckoned height follows it after a touchdown the IMU missed (F,
                # hardware profile: 0.56 m below the take-off height); the ground contact
                # judges the vertical
                setpoint = replace(setpoint, position=np.array([
                    *setpoint.position[:2], state.position[2]]))
            # In the take-off a heavy platform lags its setpoint on the ground (D: 0.7 m after
            # 1.4 s); only its attitude can tell a tip-over there.
            reason = self._crash.check(t, state.rotation, state.position - setpoint.position,
                                       setpoint.acceleration, height,
                                       check_position=self.mode != 'takeoff',
                                       raw_mocap=self._raw_mocap_evidence(t, setpoint))
            if reason:
                events.append(FlightEvent('crash', 'error', f'{reason} in {self.mode}: motors '
                                                            f'stopped, disarmed'))
                self.mode = 'disarmed'
                return True
        detail = self._landed_detail(t, state, step, specific_force) if sup.landed_check \
            else None
        if detail is not None:
            events.append(FlightEvent('mode', 'info' if self.mode == 'landing' else 'warning',
                                      f'landed (detected) in {self.mode}: disarmed{detail}'))
            self.mode = 'disarmed'
            return True
        return False

    def _landed_detail(self, t: float, state: VehicleState, step: ControlStep,
                       specific_force: np.ndarray) -> Optional[str]:
        """None, or the landing is down long enough (the supervisor's landed checks) and this
        is what the event adds ('' or the ground contact's figures). In a
        landing: the estimate near the end height, slow, not rotating (LandedDetector). In the
        failsafe only the ground carrying the vehicle (GroundContactDetector), as in PX4 without
        a trusted vertical estimate: the dead-reckoned height and velocity miss the ground
        (dropout_permanent on D, ideal: the estimate climbed at 0.4 m/s on the ground; under
        the hardware profile A's estimate was down and still 21 cm up), so the setpoint sinks
        on (_sunk) until the thrust is cut and the accelerometer reads g."""
        if self.mode == 'landing':
            return '' if self._landed.check(
                t, float(state.position[2]) - self._landing_end_height, state.velocity,
                state.angular_velocity) else None
        if self.mode == 'failsafe':
            thrust_ratio = float(self.controller.a_hat[0] @ step.thrust) / self.controller.gravity
            if self._ground_contact.check(t, thrust_ratio, specific_force,
                                          state.angular_velocity):
                return (f' (the ground carries it: thrust {thrust_ratio:.0%} of the hover\'s, '
                        f'specific force {np.linalg.norm(specific_force):.1f} m/s^2)')
        return None

    def _setpoint(self, t: float) -> FlatOutput:
        """The mission's setpoint at t s; in the take-off, governed: with the newest position
        error e above takeoff_slow_error_m the take-off segment runs at the rate r = (wait - e) /
        (wait - slow) of real time (0 from wait on: the setpoint waits), its derivatives scaled by
        r^n (time scaling), at most takeoff_max_delay_s late in all. A vehicle that lags on the
        ground (the weight search) or tips at lift-off (a wrong A-hat) is not left behind by a
        setpoint that climbs on (docs/sim_profiles.md, "The take-off governor")."""
        wait, slow = self.config.takeoff_wait_error_m, self.config.takeoff_slow_error_m
        if self.mode == 'failsafe' and t > self._sink_start[0]:
            return self._sunk(t, self._mission.sample(t))
        if self.mode != 'takeoff' or not wait > 0.0:
            return self._mission.sample(t)
        error, last_t, delay_left = self._governor
        dt = max(t - last_t, 0.0)
        delay = min(dt * min(max((error - slow) / (wait - slow), 0.0), 1.0), delay_left)
        if delay > 0.0:
            self._mission.delay_takeoff(delay)
        self._governor = (error, t, delay_left - delay)
        setpoint = self._mission.sample(t)
        rate = 1.0 - delay / dt if dt > 0.0 else 1.0
        if rate == 1.0:
            return setpoint
        return FlatOutput(setpoint.position, setpoint.velocity * rate,
                          setpoint.acceleration * rate ** 2, setpoint.jerk * rate ** 3,
                          setpoint.snap * rate ** 4, setpoint.yaw, setpoint.yaw_rate * rate)

    def _vehicle_state(self, t, rotation, omega, events) -> VehicleState:
        if self.mode != 'failsafe' and self._mocap_stale(t):
            self._enter_failsafe(t, events)
        position, velocity = self._position_velocity(t)
        return VehicleState(position=position, velocity=velocity, rotation=rotation,
                            angular_velocity=omega)

    def _adapt(self, t: float, events) -> None:
        try:
            self.controller.adapt(self._adapt_dt)
        except SingularConfigurationError as err:
            self._adaptation_skipped += 1
            if t - self._adaptation_reported_at >= ADAPTATION_REPORT_INTERVAL_S:
                events.append(FlightEvent('adaptation', 'warning',
                                          f'{self._adaptation_skipped} adaptation step(s) '
                                          f'skipped, A-hat kept: {err}'))
                self._adaptation_skipped = 0
                self._adaptation_reported_at = t

    def _enter_failsafe(self, t: float, events) -> None:
        events.append(FlightEvent('failsafe', 'error', f'mocap stale ({self.filter.age(t):.2f} '
                                                       f's): failsafe landing by dead reckoning'))
        self.failsafe_count += 1
        self.mode = 'failsafe'
        self.controller.freeze_integral_on_saturation()
        self._start_landing(t, self.filter.estimate(t)[0])
        self._failsafe_end = (t + self._mission.landing_duration_s
                              + self.config.failsafe_disarm_after_s)
        self._sink_start = self._sink_start_of_landing(t)

    def _sink_start_of_landing(self, t0: float) -> tuple:
        """(s, z m) where the failsafe's setpoint leaves the landing segment started at t0 s to
        sink on at failsafe_sink_speed_m_s: in its decelerating half, where it has slowed to that
        speed (the velocity continuous; bisection, the speed falls monotonically there), or at
        its middle if it never was that fast."""
        speed = self.config.failsafe_sink_speed_m_s
        low = t0 + 0.5 * self._mission.landing_duration_s
        high = t0 + self._mission.landing_duration_s
        if -float(self._mission.sample(low).velocity[2]) <= speed:
            return low, float(self._mission.sample(low).position[2])
        for _ in range(40):
            middle = 0.5 * (low + high)
            if -float(self._mission.sample(middle).velocity[2]) > speed:
                low = middle
            else:
                high = middle
        return high, float(self._mission.sample(high).position[2])

    def _sunk(self, t: float, setpoint: FlatOutput) -> FlatOutput:
        """The failsafe's setpoint after the sink start: the landing's x, y and yaw, z sinking
        from failsafe_sink_speed_m_s, faster by failsafe_sink_acceleration_m_s2 (PX4's land:
        the setpoint goes on down until the land detector sees the ground; the dead-reckoned
        estimate reaching the end height says nothing, docs/safety.md). Speeding up: after a
        touchdown whose impulse the IMU missed, the estimate sinks on with a constant-speed
        setpoint at the hover thrust (dropout_permanent on A, ideal profile, with the setpoint
        held within 0.1 m below the estimate: stopped 10 cm up on the timer); a setpoint that
        outruns the estimate cuts the thrust."""
        start_s, start_z = self._sink_start
        since = t - start_s
        acceleration = self.config.failsafe_sink_acceleration_m_s2
        speed = self.config.failsafe_sink_speed_m_s + acceleration * since
        horizontal = np.array([1.0, 1.0, 0.0])    # keeps the landing's x and y, zeroes z
        position = setpoint.position * horizontal
        position[2] = start_z - (speed - 0.5 * acceleration * since) * since
        velocity = setpoint.velocity * horizontal
        velocity[2] = -speed
        sink = setpoint.acceleration * horizontal
        sink[2] = -acceleration
        return FlatOutput(position, velocity, sink, setpoint.jerk * horizontal,
                          setpoint.snap * horizontal, setpoint.yaw, setpoint.yaw_rate)

    def _advance_mode(self, t: float, events) -> None:
        phase = self._mission.phase(t)
        if self.mode == 'failsafe':
            if t >= self._failsafe_end:
                events.append(FlightEvent('mode', 'warning', 'failsafe landing finished: disarmed'))
                self.mode = 'disarmed'
        elif phase == 'landed':
            events.append(FlightEvent('mode', 'info', 'landed: disarmed'))
            self.mode = 'disarmed'
        elif phase in ('takeoff', 'hover', 'trajectory', 'landing'):
            if phase != self.mode:
                events.append(FlightEvent('mode', 'info', f'{self.mode} -> {phase}'))
                if self.mode == 'takeoff':
                    self.controller.let_yaw_slip()
            self.mode = phase
