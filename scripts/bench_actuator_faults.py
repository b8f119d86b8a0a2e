#!/usr/bin/env python3
"""Actuator-fault benchmark of the controller's disturbance terms (docs/actuator_faults.md).

For each platform it calibrates once by hand motion (as the closed loop does), then flies the
hover at 0.8 m (config/controller.yaml, sim.yaml) once per controller variant and fault, in the
loop of ufo_sim.core.closed_loop.fly_mission, injecting the fault itself ``--fault-at`` s after
the take-off command:

- rotor: the commanded thrust of module ``--module`` (1..N, as /ufo/module_<i>/imu) times 0.7
  from then on (before engine.advance);
- push: a 2 N world-frame force along +x at the CM for 3 s (every physics step);
- payload: the body's mass and inertia times 1.3 (CM unchanged; PyBullet changeDynamics);
- none: the nominal hover.

Per run: max distance from the setpoint after the fault (cm), the time after the fault from which
it stays within 2 cm (s), the nominal hover error (mean absolute error of the worst axis over
10 s to the fault, cm), the max tilt after the fault (deg) and the thrust activity over the
nominal window (mean |u_k - u_(k-1)| over rotors and control steps, N). Variants (VARIANTS):
'baseline' (the new gains at 0: the paper's law), 'integral', 'integral-xy', 'observer' and
'both' (module docstring of ufo_control.core.controller, item 5), 'config' as controller.yaml.

The push and the payload reach into the engine's PyBullet body (SimulationEngine._physics):
written before the sim's own fault injection (ufo_sim.core.faults: gust, payload_change).

Run: . scripts/env.sh && python scripts/bench_actuator_faults.py [--platforms A D F]
     [--variants baseline integral integral-xy observer both config]
     [--faults none rotor push payload] [--module 1] [--seed 1] [--fault-at 20]
     [--flight-s 40] [--jobs 2]
"""

import argparse
import json
import multiprocessing
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pybullet
from ufo_control.core.flight import FlightConfig, FlightStack
from ufo_common.core.rotation import quaternion_to_matrix
from ufo_estimation.core.aggregator import AlignerConfig, ImuAligner
from ufo_estimation.core.calibration import CalibrationOptions, Recording, solve_calibration
from ufo_common.core.modules import load_modules
from ufo_common.core.parameters import parameter_values
from ufo_common.core.yaml_files import load_node_parameters
from ufo_common.core.stamps import message_time
from ufo_sim.core.engine import SimulationEngine, sim_config_from_parameters
from ufo_sim.core.metrics import tilt_angles
from ufo_sim.core.platform import build_model, load_platform, paper_platform_path

SRC = Path(__file__).resolve().parent.parent / 'ufo_ws' / 'src'
OFF = dict(integral_z=0.0, integral_attitude=0.0, observer_z=0.0, observer_attitude=0.0,
           disturbance_limit_z=0.0, disturbance_limit_attitude=0.0, integral_xy=0.0,
           observer_xy=0.0, disturbance_limit_xy=0.0)
LIMITS = dict(disturbance_limit_z=4.0, disturbance_limit_attitude=40.0, disturbance_limit_xy=4.0)
VARIANTS = {
    'baseline': OFF,
    # integral action on the altitude and attitude rows, the observer on the horizontal
    'integral': {**OFF, **LIMITS, 'integral_z': 10.0, 'integral_attitude': 25.0,
                 'observer_xy': 40.0},
    # the same with an integral of the horizontal position error instead of the observer
    'integral-xy': {**OFF, **LIMITS, 'integral_z': 10.0, 'integral_attitude': 25.0,
                    'integral_xy': 1.0},
    # the observer everywhere
    'observer': {**OFF, **LIMITS, 'observer_z': 10.0, 'observer_attitude': 25.0,
                 'observer_xy': 40.0},
    # both on the rows: the observer, and a slower integral for stiffness
    'both': {**OFF, **LIMITS, 'observer_z': 10.0, 'observer_attitude': 25.0,
             'integral_attitude': 10.0, 'observer_xy': 40.0},
    'config': None,    # as controller.yaml has them
    'custom': OFF,     # OFF with --gains on top
}
ROTOR_FACTOR = 0.7
PUSH_N, PUSH_S = np.array([2.0, 0.0, 0.0]), 3.0
MASS_FACTOR = 1.3
BACK_WITHIN_M = 0.02
NOMINAL_FROM_S = 10.0                         # s after take-off: the nominal window starts
SETTLE_S = 2.0                                # s on the ground before the take-off command


def configs():
    controller = load_node_parameters(SRC / 'ufo_bringup/config/controller.yaml', 'controller')
    sim = sim_config_from_parameters(
        load_node_parameters(SRC / 'ufo_bringup/config/sim.yaml', 'sim'))
    aggregator = parameter_values(AlignerConfig, load_node_parameters(
        SRC / 'ufo_bringup/config/imu_aggregator.yaml', 'imu_aggregator'))
    modules = load_modules(SRC / 'ufo_bringup/config/modules_paper.yaml')
    return controller, sim, aggregator, modules


def calibrate(platform: str, seed: int, calibration_s: float):
    """A-hat (4, N) and max thrust (N,) of a hand calibration of ``platform``."""
    _, sim, aggregator, modules = configs()
    model = build_model(load_platform(paper_platform_path(platform)), modules)
    engine = SimulationEngine(model, replace(sim, calibration_seconds=calibration_s),
                              np.random.default_rng(seed))
    aligner = ImuAligner(model.num_rotors + 1, period_s=aggregator['period'],
                         tolerance_s=aggregator['tolerance'], max_age_s=aggregator['max_age'])
    sets = []
    out = engine.start()
    while True:
        for sample in out.module_imu:
            aligner.add(sample.module_id, message_time(sample.stamp_s), sample.gyro,
                        sample.accel)
        sets.extend(aligner.pop_sets())
        if out.time_s >= calibration_s - 1e-9:
            break
        out = engine.advance(np.zeros(model.num_rotors))
    engine.close()
    recording = Recording.from_sets([replace(s, stamp_s=message_time(s.stamp_s)) for s in sets])
    result = solve_calibration(recording, modules, model.spins, CalibrationOptions())
    return result.config_matrix, result.max_thrust


def _push_physics(engine: SimulationEngine, active):
    """Wrap the engine's physics step so ``active()`` (a bool) adds PUSH_N at the CM, world."""
    physics = engine._physics
    original = physics.step

    def step(thrust_cmd, num_steps=1):
        for _ in range(num_steps):
            if active():
                position, _ = pybullet.getBasePositionAndOrientation(
                    physics._body, physicsClientId=physics._client)
                pybullet.applyExternalForce(physics._body, -1, PUSH_N.tolist(), position,
                                            pybullet.WORLD_FRAME, physicsClientId=physics._client)
            original(thrust_cmd, 1)
    physics.step = step


def fly(job) -> dict:
    platform, variant, fault, seed, a_hat, max_thrust, flight_s, fault_at, custom, module = job
    controller, sim, _, modules = configs()
    if VARIANTS[variant] is not None:
        controller.update({f'gains.{name}': value for name, value in VARIANTS[variant].items()})
    if variant == 'custom':
        controller.update({f'gains.{name}': value for name, value in custom.items()})
    stack = FlightStack(FlightConfig.from_parameters(controller))
    model = build_model(load_platform(paper_platform_path(platform)), modules)
    engine = SimulationEngine(model, replace(sim, calibration_seconds=0.0),
                              np.random.default_rng(seed + 1000))
    stack.set_config_matrix(a_hat, max_thrust)
    clock = {'t': 0.0}
    fault_s = SETTLE_S + fault_at
    if fault == 'push':
        _push_physics(engine, lambda: fault_s <= clock['t'] < fault_s + PUSH_S)
    mass_changed = False
    rows, tilts, commands = [], [], []
    out = engine.start()
    took_off = False
    while True:
        t = message_time(out.time_s)
        clock['t'] = t
        for sample in out.mocap:
            stack.add_mocap(message_time(sample.stamp_s), sample.position, sample.quaternion)
        attitude = out.attitude
        flown = stack.step(t, quaternion_to_matrix(*attitude.quaternion), attitude.gyro,
                           attitude.accel)
        thrust = flown.thrust.copy() if flown.thrust.size else np.zeros(model.num_rotors)
        if flown.setpoint is not None:
            error = out.truth.position - flown.setpoint.position
            rows.append((t - SETTLE_S, *error))
            tilts.append(out.truth.quaternion)
            commands.append(flown.thrust)
        if not took_off and t >= SETTLE_S - 1e-9:
            for name in ('arm', 'takeoff'):
                accepted, message = getattr(stack, name)()
                if not accepted:
                    raise SystemExit(f'{platform}: {name} refused: {message}')
            took_off = True
        if t >= SETTLE_S + flight_s - 1e-9:
            break
        if t >= fault_s:
            if fault == 'rotor':
                thrust[module - 1] *= ROTOR_FACTOR
            elif fault == 'payload' and not mass_changed:
                physics = engine._physics
                inertia = np.linalg.eigh(model.inertia)[0] * MASS_FACTOR
                pybullet.changeDynamics(physics._body, -1, mass=model.mass * MASS_FACTOR,
                                        localInertiaDiagonal=inertia.tolist(),
                                        physicsClientId=physics._client)
                mass_changed = True
        out = engine.advance(thrust)
    engine.close()
    rows = np.array(rows)
    times, errors = rows[:, 0], rows[:, 1:]
    distance = np.linalg.norm(errors, axis=1)
    tilt = np.degrees(tilt_angles(np.array(tilts)))
    after = times >= fault_at
    nominal = (times >= NOMINAL_FROM_S) & (times < fault_at)
    outside = np.flatnonzero(after & (distance > BACK_WITHIN_M))
    # thrust activity in the nominal hover: mean |u_k - u_(k-1)| over rotors and steps, N
    activity = np.abs(np.diff(np.array(commands)[nominal], axis=0)).mean()
    back = 0.0 if outside.size == 0 else float(times[outside[-1]] - fault_at)
    return {'platform': platform, 'variant': variant, 'fault': fault,
            'max_error_cm': round(100.0 * float(distance[after].max()), 2),
            'back_within_2cm_s': (round(back, 2) if outside.size == 0
                                  or outside[-1] < len(times) - 1 else None),
            'nominal_error_cm': round(100.0 * float(np.abs(errors[nominal]).mean(axis=0).max()),
                                      3),
            'max_tilt_deg': round(float(tilt[after].max()), 1),
            'thrust_step_n': round(float(activity), 3)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--platforms', nargs='+', default=['A', 'D', 'F'])
    parser.add_argument('--variants', nargs='+', choices=sorted(VARIANTS),
                        default=['baseline', 'integral', 'integral-xy', 'observer', 'both'])
    parser.add_argument('--faults', nargs='+', default=['none', 'rotor', 'push', 'payload'],
                        choices=['none', 'rotor', 'push', 'payload'])
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--module', type=int, default=1,
                        help='the module of the rotor fault, 1..N (the platform\'s smallest N)')
    parser.add_argument('--calibration-s', type=float, default=20.0)
    parser.add_argument('--flight-s', type=float, default=40.0,
                        help='s from the take-off command to the end of the run')
    parser.add_argument('--fault-at', type=float, default=20.0,
                        help='s after the take-off command')
    parser.add_argument('--jobs', type=int, default=1)
    parser.add_argument('--gains', nargs='+', default=[], metavar='NAME=VALUE',
                        help="gains of the 'custom' variant (the others at 0)")
    parser.add_argument('--json', type=Path, help='also write the rows here')
    args = parser.parse_args(argv)
    if not NOMINAL_FROM_S < args.fault_at < args.flight_s:
        parser.error(f'--fault-at: must lie between {NOMINAL_FROM_S} and --flight-s')
    try:
        custom = {name: float(value) for name, value in (g.split('=', 1) for g in args.gains)}
    except ValueError:
        parser.error(f'--gains: expected NAME=VALUE pairs, got {args.gains}')
    calibrations = {p: calibrate(p, args.seed, args.calibration_s) for p in args.platforms}
    if args.module < 1 or any(args.module > calibration[1].size
                              for calibration in calibrations.values()):
        parser.error(f'--module: 1..N, got {args.module}')
    jobs = [(p, v, f, args.seed, *calibrations[p], args.flight_s, args.fault_at, custom,
             args.module)
            for p in args.platforms for v in args.variants for f in args.faults]
    with multiprocessing.Pool(args.jobs) as pool:
        results = pool.map(fly, jobs)
    print('| platform | variant | fault | max error after fault, cm | back within 2 cm, s '
          '| nominal error (worst axis, 10 s to fault), cm | max tilt after fault, deg '
          '| nominal thrust step, N |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- |')
    for r in results:
        back = 'never' if r['back_within_2cm_s'] is None else r['back_within_2cm_s']
        print(f"| {r['platform']} | {r['variant']} | {r['fault']} | {r['max_error_cm']} | "
              f"{back} | {r['nominal_error_cm']} | {r['max_tilt_deg']} | {r['thrust_step_n']} |")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
