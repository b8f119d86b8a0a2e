"""The demo's mission without DDS: sim engine, IMU alignment, calibration and flight stack in one
process, for sweeps and experiments that need hundreds of flights.

It drives the very objects the nodes wrap, in the order the lockstep graph delivers their inputs
(docs/architecture.md, "Lockstep"): per control tick the module IMU samples go to the
ImuAligner (imu_aggregator; up to the calibration's end, as the sim node delivers them), the
mocap deliveries and then the tick's attitude sample to the FlightStack (controller), whose
thrusts drive the next tick. The operator's calls come at the demo's pause ticks (the
Mission's timeline, ufo_sim.core.mission), after the flight stack has answered the tick, as the
demo makes them: the sets of the calibration window are solved at its end, then arm and take
off, then land.

Only the transport is left out, so a run is exactly repeatable for a seed. Units: s, m, N; world
ENU, body FLU.
"""

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np
from ufo_control.core.flight import FlightConfig, FlightStack
from ufo_common.core.rotation import quaternion_to_matrix
from ufo_common.core.stamps import message_time
from ufo_estimation.core.aggregator import ALIGNER_DEFAULTS, ImuAligner, missing_sets_error
from ufo_estimation.core.calibration import (CalibrationInputError, CalibrationOptions,
                                             CalibrationResult, Recording, check_fit,
                                             solve_calibration)
from ufo_common.core.modules import ModuleSpec
from ufo_estimation.core.model_error import ModelError

from .engine import SimConfig, SimulationEngine
from .faults import FaultSchedule
from .mission import CALIBRATE, LAND, TAKEOFF, Mission, MissionError
from .platform import RigidBodyModel
from .summary import crash_of, flight_summary
from .variants import DEFAULT_ALGORITHM, algorithm_settings

TRUTH_DIVIDER = 3               # ground truth kept at 50 Hz, as the sim publishes it
STATE_DIVIDER = 3               # setpoint and V_s kept every 3rd control step, as the controller
CRASH_CHECK_TICKS = 150         # with end_after_crash_s: the crash verdict once a second of sim


@dataclass(frozen=True, eq=False)
class ClosedLoopRun:
    """One run. truth (K, 8): t, position (3,) m world ENU of the reference point, quaternion
    [x, y, z, w] world-from-body, at 50 Hz; setpoints (L, 4): t, position (3,) m; lyapunov
    (L, 2): t, V_s of eqn.lyapunov; thrust (J, 1 + N): t and the commanded thrusts, N, every
    tick; calibration: the CalibrationResult flown; a_hat_final (4, N): A-hat at the end;
    events: (t, FlightEvent) of the flight stack; commands: (t, name, accepted, message);
    mission: the Mission flown; faults: the fault file's entries as given (empty without
    faults); attitude_missing: sim times, s, of the ticks without an /ufo/imu sample
    (imu_stale), on which the stack did not step."""
    truth: np.ndarray
    setpoints: np.ndarray
    lyapunov: np.ndarray
    thrust: np.ndarray
    calibration: CalibrationResult
    a_hat_final: np.ndarray
    events: tuple
    commands: tuple
    mission: Mission
    faults: tuple = ()
    attitude_missing: tuple = ()
    ended_after_crash_s: Optional[float] = None

    @property
    def takeoff_s(self) -> float:
        """Sim time of the take-off command, s (flight time 0)."""
        return self.mission.takeoff_s

    def flight_events(self) -> list:
        """(t, kind, message) of the run as the controller node reports them on
        /ufo/flight_events: the flight stack's events, and the operator's commands as 'command'
        (accepted) or 'refusal', '<name>: <message>', after the stack's events of the same
        tick."""
        stack_events = [(t, 0, e.kind, e.message) for t, e in self.events]
        commands = [(t, 1, 'command' if accepted else 'refusal', f'{name}: {message}')
                    for t, name, accepted, message in self.commands]
        merged = sorted(stack_events + commands, key=lambda event: event[:2])
        return [(t, kind, message) for t, _, kind, message in merged]

    def summary(self) -> dict:
        """The run's flight summary, as the demo's summary.json gives it
        (ufo_sim.core.summary.flight_summary)."""
        return flight_summary(self.mission, self.truth, self.setpoints, self.thrust,
                              self.flight_events(), self.faults)


def fly_mission(model: RigidBodyModel, modules: ModuleSpec, mission: Mission,
                rng: np.random.Generator, sim_config: Optional[SimConfig] = None,
                flight_config: Optional[FlightConfig] = None,
                calibration_options: Optional[CalibrationOptions] = None,
                aligner_period_s: float = ALIGNER_DEFAULTS.period_s,
                aligner_tolerance_s: float = ALIGNER_DEFAULTS.tolerance_s,
                aligner_max_age_s: float = ALIGNER_DEFAULTS.max_age_s,
                faults: Optional[FaultSchedule] = None,
                accept_poor_fit: bool = False, algorithm: str = DEFAULT_ALGORITHM,
                model_error: Optional[ModelError] = None,
                end_after_crash_s: Optional[float] = None) -> ClosedLoopRun:
    """Calibrate ``model`` by hand motion, then fly ``mission`` with the flight stack, seeded by
    ``rng`` (the sim's Generator: the same seed as the demo's gives the same sim). sim_config's
    calibration_seconds is replaced by mission.calibration_s. Raises what the calibration raises
    (InsufficientExcitationError, CalibrationInputError) when it cannot solve, and
    ConfigMatrixRejected when the flight stack refuses the A-hat. As the calibration node, it
    refuses a calibration the rigid-body model does not fit (PoorFitError) unless
    ``accept_poor_fit``. ``faults``: a FaultSchedule for ``model`` (times from
    mission.takeoff_s), injected by the sim engine. ``mission.helix`` must be the flight
    config's (MissionError otherwise): the summary's stages are those the stack flies.
    ``algorithm`` ('ufo', 'paper', 'se3': ufo_sim.core.variants) turns flight_config and
    calibration_options into that algorithm's; ``model_error`` (a ModelError of
    ufo_estimation.core.model_error) scales the payload guess before the calibration and
    perturbs the A-hat flown (ClosedLoopRun.calibration is then the perturbed one).
    ``end_after_crash_s``: end the run this long, s, after it crashed (summary.crash_of, checked
    every CRASH_CHECK_TICKS ticks), for sweeps whose crashed flights are only a verdict; None
    flies every mission to its end."""
    settings = algorithm_settings(algorithm, flight_config or FlightConfig(),
                                  calibration_options or CalibrationOptions())
    flight_config = settings.flight_config
    model_error = model_error or ModelError()
    guessed_modules = model_error.modules(modules)
    if mission.helix != flight_config.helix:
        raise MissionError(f'mission.helix: {mission.helix} differs from the flight config\'s '
                           f'{flight_config.helix}')
    base = sim_config or SimConfig()
    sim_config = replace(base, calibration_seconds=mission.calibration_s)
    engine = SimulationEngine(model, sim_config, rng, faults=faults,
                              takeoff_s=mission.takeoff_s)
    # As the sim node (its default): no module IMU sample after the calibration, whose sets
    # are all this loop aligns them for; the rest of the run is bit for bit the same
    # (test_engine), and the aligner's work in flight was a third of a random platform's CPU.
    engine.module_imus_in_flight = False
    stack = FlightStack(flight_config)
    aligner = ImuAligner(model.num_rotors + 1, period_s=aligner_period_s,
                         tolerance_s=aligner_tolerance_s, max_age_s=aligner_max_age_s)
    sets, events, commands, attitude_missing = [], [], [], []
    truth, setpoints, lyapunov, thrusts = [], [], [], []
    calibration = None
    ended_after_crash_s = None
    pauses = list(mission.timeline())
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
            flown = stack.step(t, quaternion_to_matrix(*attitude.quaternion.tolist()),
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
            step = pauses.pop(0)[1]
            if step == CALIBRATE:
                calibration = _solve(sets, t, guessed_modules, model,
                                     settings.calibration_options, aligner.module_counts())
                if not (accept_poor_fit or settings.accept_poor_fit):
                    check_fit(calibration)
                calibration = model_error.calibration(calibration)
                stack.set_config_matrix(calibration.config_matrix, calibration.max_thrust)
            elif step in (TAKEOFF, LAND):
                for name in (('arm', 'takeoff') if step == TAKEOFF else ('land',)):
                    accepted, message = getattr(stack, name)()
                    commands.append((t, name, accepted, message))
        if not pauses:                  # END was the last step of the timeline
            break
        if (end_after_crash_s is not None and tick % CRASH_CHECK_TICKS == 0
                and t > mission.takeoff_s):
            ended_after_crash_s = _crashed_long_enough(mission, truth, events, t,
                                                       end_after_crash_s)
            if ended_after_crash_s is not None:
                break
        out = engine.advance(thrust)
        tick += 1
    return ClosedLoopRun(
        truth=np.array(truth), setpoints=np.array(setpoints).reshape(-1, 4),
        lyapunov=np.array(lyapunov).reshape(-1, 2), thrust=np.array(thrusts),
        calibration=calibration, a_hat_final=stack.controller.a_hat.copy(),
        events=tuple(events), commands=tuple(commands), mission=mission,
        faults=faults.given if faults is not None else (),
        attitude_missing=tuple(attitude_missing), ended_after_crash_s=ended_after_crash_s)


def _crashed_long_enough(mission, truth, events, t, margin_s) -> Optional[float]:
    """The flight time, s, of sim time ``t`` when the run so far crashed at least ``margin_s``
    s before it; None otherwise."""
    verdict = crash_of(mission, np.array(truth), [
        {'t': at - mission.takeoff_s, 'kind': event.kind, 'message': event.message}
        for at, event in events])
    flight_s = t - mission.takeoff_s
    if verdict.crashed and flight_s >= verdict.time_s + margin_s:
        return flight_s
    return None


def _solve(sets, t_end, modules, model, options, module_counts) -> CalibrationResult:
    """The calibration of the sets up to t_end, s. With too few sets for it, the module whose
    samples the aligner could not use (module_counts: its counts of the window) is named, as the
    calibration node names it."""
    window = [s for s in sets if message_time(s.stamp_s) <= t_end + 1e-9]
    if len(window) < options.min_samples:
        error = missing_sets_error(module_counts, f' ({len(window)} IMU sets in the '
                                                  f'{t_end:.1f} s calibration window)')
        if error is not None:
            raise error
        if not window:
            raise CalibrationInputError(f'no IMU set in the {t_end:.1f} s calibration window')
    # The ticks as the calibration node reads them back from the sets' header stamps.
    recording = Recording.from_sets([replace(s, stamp_s=message_time(s.stamp_s))
                                     for s in window])
    return solve_calibration(recording, modules, model.spins, options)

