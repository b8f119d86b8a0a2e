"""The demo's mission without DDS: sim engine, IMU alignment, calibration and flight stack in one
process, for sweeps and experiments that need hundreds of flights.

It drives the very objects the nodes wrap, in the order the lockstep graph delivers their inputs
(docs/architecture.md, "Lockstep"): per control tick the module IMU samples go to the
ImuAligner (imu_aggregator), the mocap deliveries and then the tick's attitude sample to the
FlightStack (controller), whose thrusts drive the next tick. The operator's calls come at the
demo's pause ticks, after the flight stack has answered the tick, as the demo makes them:

    0 .. T_cal            hand-held calibration; the sets of the window are solved at T_cal
    T_cal + settle        arm and take off to the hover point (or fly the trajectory)
    T_land                land (the last ``landing_reserve_s`` of the flight)

Only the transport is left out, so a run is exactly repeatable for a seed. Units: s, m, N; world
ENU, body FLU.
"""

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np
from ufo_control.core.flight import FlightConfig, FlightStack
from ufo_common.core.rotation import quaternion_to_matrix
from ufo_estimation.core.aggregator import ALIGNER_DEFAULTS, ImuAligner, missing_sets_error
from ufo_estimation.core.calibration import (CalibrationInputError, CalibrationOptions,
                                             CalibrationResult, check_fit, solve_calibration)
from ufo_common.core.modules import ModuleSpec

from .engine import SimConfig, SimulationEngine
from .faults import FaultSchedule
from .metrics import LANDING_RESERVE_SECONDS, SETTLE_SECONDS, fault_fields
from .platform import RigidBodyModel

TRUTH_DIVIDER = 3               # ground truth kept at 50 Hz, as the sim publishes it
STATE_DIVIDER = 3               # setpoint and V_s kept every 3rd control step, as the controller


class ClosedLoopError(ValueError):
    """A mission setting is out of range; the message names it."""


@dataclass(frozen=True)
class Mission:
    """calibration_s: hand-held calibration window, s (> 0); flight_s: from the take-off call to
    the end of the run, s, landing included (> landing_reserve_s); landing_reserve_s: the land
    call comes this long before the end, s; settle_s: on the ground between calibration and
    take-off, s."""
    calibration_s: float = 60.0
    flight_s: float = 120.0
    landing_reserve_s: float = LANDING_RESERVE_SECONDS
    settle_s: float = SETTLE_SECONDS

    def __post_init__(self):
        if not self.calibration_s > 0:
            raise ClosedLoopError(f'calibration_s: must be > 0, got {self.calibration_s}')
        if not self.flight_s > self.landing_reserve_s >= 0:
            raise ClosedLoopError(f'flight_s: must exceed landing_reserve_s '
                                  f'({self.landing_reserve_s} s), got {self.flight_s}')

    @property
    def takeoff_s(self) -> float:
        return self.calibration_s + self.settle_s

    @property
    def land_s(self) -> float:
        return self.takeoff_s + self.flight_s - self.landing_reserve_s

    @property
    def end_s(self) -> float:
        return self.takeoff_s + self.flight_s


@dataclass(frozen=True, eq=False)
class ClosedLoopRun:
    """One run. truth (K, 8): t, position (3,) m world ENU of the reference point, quaternion
    [x, y, z, w] world-from-body, at 50 Hz; setpoints (L, 4): t, position (3,) m; lyapunov
    (L, 2): t, V_s of eqn.lyapunov; thrust (J, 1 + N): t and the commanded thrusts, N, every
    tick; calibration: the CalibrationResult flown; a_hat_final (4, N): A-hat at the end;
    events: (t, FlightEvent) of the flight stack; commands: (t, name, accepted, message);
    takeoff_s: sim time of the take-off command, s (flight time 0); faults: the fault file's
    entries as given (empty without faults); attitude_missing: sim times, s, of the ticks
    without an /ufo/imu sample (imu_stale), on which the stack did not step."""
    truth: np.ndarray
    setpoints: np.ndarray
    lyapunov: np.ndarray
    thrust: np.ndarray
    calibration: CalibrationResult
    a_hat_final: np.ndarray
    events: tuple
    commands: tuple
    takeoff_s: float = 0.0
    faults: tuple = ()
    attitude_missing: tuple = ()

    def fault_summary(self) -> dict:
        """summary.json's ``faults``, ``events`` and ``motors_stopped_s`` of this run (the
        demo's definition: metrics.fault_fields). The operator's commands count as the
        controller node reports them: 'command' (accepted) or 'refusal', '<name>: <message>',
        after the flight stack's events of the same tick."""
        stack_events = [(t, 0, e.kind, e.message) for t, e in self.events]
        commands = [(t, 1, 'command' if accepted else 'refusal', f'{name}: {message}')
                    for t, name, accepted, message in self.commands]
        merged = sorted(stack_events + commands, key=lambda event: event[:2])
        return fault_fields(self.faults, ((t, kind, message) for t, _, kind, message in merged),
                            self.thrust[:, 0], self.thrust[:, 1:], self.takeoff_s)


def fly_mission(model: RigidBodyModel, modules: ModuleSpec, mission: Mission,
                rng: np.random.Generator, sim_config: Optional[SimConfig] = None,
                flight_config: Optional[FlightConfig] = None,
                calibration_options: Optional[CalibrationOptions] = None,
                aligner_period_s: float = ALIGNER_DEFAULTS.period_s,
                aligner_tolerance_s: float = ALIGNER_DEFAULTS.tolerance_s,
                aligner_max_age_s: float = ALIGNER_DEFAULTS.max_age_s,
                faults: Optional[FaultSchedule] = None,
                accept_poor_fit: bool = False) -> ClosedLoopRun:
    """Calibrate ``model`` by hand motion, then fly ``mission`` with the flight stack, seeded by
    ``rng`` (the sim's Generator: the same seed as the demo's gives the same sim). sim_config's
    calibration_seconds is replaced by mission.calibration_s. Raises what the calibration raises
    (InsufficientExcitationError, CalibrationInputError) when it cannot solve, and
    ConfigMatrixRejected when the flight stack refuses the A-hat. As the calibration node, it
    refuses a calibration the rigid-body model does not fit (PoorFitError) unless
    ``accept_poor_fit``. ``faults``: a FaultSchedule for ``model`` (times from
    mission.takeoff_s), injected by the sim engine."""
    base = sim_config or SimConfig()
    sim_config = replace(base, calibration_seconds=mission.calibration_s)
    engine = SimulationEngine(model, sim_config, rng, faults=faults,
                              takeoff_s=mission.takeoff_s)
    stack = FlightStack(flight_config or FlightConfig())
    aligner = ImuAligner(model.num_rotors + 1, period_s=aligner_period_s,
                         tolerance_s=aligner_tolerance_s, max_age_s=aligner_max_age_s)
    sets, events, commands, attitude_missing = [], [], [], []
    truth, setpoints, lyapunov, thrusts = [], [], [], []
    calibration = None
    pauses = [(mission.calibration_s, 'calibrate'), (mission.takeoff_s, 'takeoff'),
              (mission.land_s, 'land')]
    out = engine.start()
    tick = 0
    while True:
        t = message_time(out.time_s)
        for sample in out.module_imu:
            aligner.add(sample.module_id, message_time(sample.stamp_s), sample.gyro,
                        sample.accel)
        sets.extend(aligner.pop_sets())
        for sample in out.mocap:
            stack.add_mocap(message_time(sample.stamp_s), sample.position, sample.quaternion)
        attitude = out.attitude
        if attitude is None:
            # no /ufo/imu this tick: the flight IMU watchdog answers, as the controller node's
            # timer does (the held command, or zeros once the IMU is gone too long)
            attitude_missing.append(t)
            flown = stack.watchdog(t)
        else:
            flown = stack.step(t, quaternion_to_matrix(*attitude.quaternion),
                               attitude.gyro, attitude.accel)
        events.extend((t, event) for event in flown.events)
        # no A-hat yet: the stack commands no rotor, the sim applies zeros
        thrust = flown.thrust if flown.thrust.size else np.zeros(model.num_rotors)
        thrusts.append(np.concatenate([[t], thrust]))
        if tick % TRUTH_DIVIDER == 0:
            truth.append(np.concatenate([[t], out.truth.position, out.truth.quaternion]))
        if flown.step is not None and stack.steps % STATE_DIVIDER == 0:
            setpoints.append(np.concatenate([[t], flown.setpoint.position]))
            lyapunov.append([t, flown.step.v_s])
        while pauses and t >= pauses[0][0] - 1e-9:
            action = pauses.pop(0)[1]
            if action == 'calibrate':
                calibration = _solve(sets, t, modules, model, calibration_options,
                                     aligner.module_counts())
                if not accept_poor_fit:
                    check_fit(calibration)
                stack.set_config_matrix(calibration.config_matrix, calibration.max_thrust)
            else:
                for name in (('arm', 'takeoff') if action == 'takeoff' else ('land',)):
                    accepted, message = getattr(stack, name)()
                    commands.append((t, name, accepted, message))
        if t >= mission.end_s - 1e-9:
            break
        out = engine.advance(thrust)
        tick += 1
    return ClosedLoopRun(
        truth=np.array(truth), setpoints=np.array(setpoints).reshape(-1, 4),
        lyapunov=np.array(lyapunov).reshape(-1, 2), thrust=np.array(thrusts),
        calibration=calibration, a_hat_final=stack.controller.a_hat.copy(),
        events=tuple(events), commands=tuple(commands), takeoff_s=mission.takeoff_s,
        faults=faults.given if faults is not None else (),
        attitude_missing=tuple(attitude_missing))


def _solve(sets, t_end, modules, model, options, module_counts) -> CalibrationResult:
    """The calibration of the sets up to t_end, s. With too few sets for it, the module whose
    samples the aligner could not use (module_counts: its counts of the window) is named, as the
    calibration node names it."""
    options = options or CalibrationOptions()
    window = [s for s in sets if message_time(s.stamp_s) <= t_end + 1e-9]
    if len(window) < options.min_samples:
        error = missing_sets_error(module_counts, f' ({len(window)} IMU sets in the '
                                                  f'{t_end:.1f} s calibration window)')
        if error is not None:
            raise error
        if not window:
            raise CalibrationInputError(f'no IMU set in the {t_end:.1f} s calibration window')
    return solve_calibration(np.array([message_time(s.stamp_s) for s in window]),
                             np.array([s.gyro for s in window]),
                             np.array([s.accel for s in window]), modules, model.spins,
                             options,
                             module_stamps=np.array([s.stamps for s in window]))


def message_time(seconds: float) -> float:
    """``seconds`` as a node reads it back from a builtin_interfaces/Time stamp (integer
    nanoseconds, then sec + nanosec * 1e-9): the graph's nodes compute on these values."""
    nanoseconds = int(round(seconds * 1e9))
    return nanoseconds // 1_000_000_000 + (nanoseconds % 1_000_000_000) * 1e-9
