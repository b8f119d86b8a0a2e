"""experiments: the paper's flights, and platforms nobody has seen, in the ROS-free closed loop.

    ./scripts/experiments.sh [--quick] [--workers N] [--out DIR] [--faults FILE.yaml]
                             [--profile ideal|hardware|FILE.yaml] [--algorithm ufo|paper|se3]
                             [--a-hat-error F] [--payload-guess-error F]

Runs, in parallel across cores (ufo_sim.core.closed_loop: the nodes' cores without DDS, the same
config files; a lockstep ROS run of the same seed gives the same commands):
  hover      five flights on each of A-F: calibration, take-off to (0, 0, 0.8) m, 120 s of
             flight with the last 10 s for landing (the paper's protocol), our gains
             (config/controller.yaml: the paper's hover gains, 3x its adaptation gains);
  paper      the same flights with the paper's hover gains (ControllerGains.hover());
  ablation   Lambda = 0 (no adaptation) on A and D, three flights each;
  helix      the paper's trajectory flight (S1-S4) on A and E, five flights each, with the
             trajectory gains (config/controller_trajectory.yaml);
  random     100 random platforms (4-12 modules, payloads to 1.5 kg): 60 s of hover each.
Writes DIR/experiments.md (tables beside the paper's figures) and DIR/figures/*.png, printing
progress with an ETA. --quick: a few short flights, to try the pipeline. --faults: every flight
with the faults of a fault file (ufo_sim.core.faults); each result then has the summary's
faults, events and motors_stopped_s. --profile: the sim profile (ufo_sim.core.profiles,
docs/sim_profiles.md; default ideal, the one the tables' thresholds are for). --algorithm,
--a-hat-error, --payload-guess-error: every flight with that algorithm (ufo_sim.core.variants:
ours, the paper's whole algorithm, our calibration with the SE(3) baseline; 'paper' jobs then
differ from 'hover' only by the gains) and those model errors (ufo_estimation.core.model_error:
A-hat entries times 1 +- F, signs from the seed; the payload guess times 1 + F).
"""

import argparse
import multiprocessing
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from functools import partial
from typing import Callable, Optional

import numpy as np
from ament_index_python.packages import get_package_share_directory
from ufo_control.core.config_matrix import cm_from_a_hat, mass_from_a_hat
from ufo_control.core.controller import ControllerGains
from ufo_control.core.flight import ConfigMatrixRejected, FlightConfig
from ufo_estimation.core.calibration import CalibrationInputError
from ufo_common.core.modules import load_modules
from ufo_common.core.parameters import parameter_values
from ufo_common.core.yaml_files import load_node_parameters
from ufo_estimation.core.aggregator import AlignerConfig
from ufo_estimation.core.model_error import (ModelError, ModelErrorError, check_a_hat_error,
                                             check_payload_guess_error)

from ufo_sim.core.closed_loop import fly_mission
from ufo_sim.core.engine import sim_config_from_parameters
from ufo_sim.core.faults import FaultFileError, load_faults
from ufo_sim.core.metrics import calibration_errors
from ufo_sim.core.mission import Mission
from ufo_sim.core.platform import PlatformError, build_model, load_platform, paper_platform_path
from ufo_sim.core.profiles import (DEFAULT_PROFILE, PROFILE_NAMES, SimProfileError,
                                   load_sim_profile)
from ufo_sim.core.random_platform import random_platform
from ufo_sim.core.scaled_platform import scaled_setup
from ufo_sim.core.variants import ALGORITHM_NAMES, DEFAULT_ALGORITHM
from ufo_sim.experiment_report import TRACE_STEP_S, write_report



def config_file(name: str) -> Path:
    """A shipped parameters file (ufo_bringup/config/NAME)."""
    return Path(get_package_share_directory('ufo_bringup')) / 'config' / name


@dataclass(frozen=True)
class Job:
    """One flight: kind ('hover', 'ablation', 'random'), platform 'A'..'F' or None (random),
    seed (sim and, for 'random', the platform draw), num_modules (random platforms),
    calibration_s and flight_s (s), faults_file: a fault file to inject ('' none), profile: the
    sim profile's name or file; algorithm: 'ufo', 'paper' or 'se3' (ufo_sim.core.variants);
    a_hat_error, payload_guess_error: the model errors' F (0: none; seeded by ``seed``);
    mass_kg: the total mass of a 'scaled' job's vehicle (ufo_sim.scaled_experiments)."""
    kind: str
    platform: Optional[str]
    seed: int
    calibration_s: float
    flight_s: float
    num_modules: int = 0
    faults_file: str = ''
    profile: str = DEFAULT_PROFILE
    algorithm: str = DEFAULT_ALGORITHM
    a_hat_error: float = 0.0
    payload_guess_error: float = 0.0
    mass_kg: float = 0.0

    @property
    def label(self) -> str:
        name = self.platform or f'random N={self.num_modules}'
        return f'{self.kind} {name} seed {self.seed}'


def plan(quick: bool) -> list:
    """The jobs of a full run, or of --quick."""
    if quick:
        return ([Job('hover', p, 1, 12.0, 25.0) for p in ('A', 'D')]
                + [Job('paper', 'D', 1, 12.0, 25.0)]
                + [Job('ablation', 'A', 1, 12.0, 25.0), Job('helix', 'A', 1, 12.0, 70.0)]
                + [Job('random', None, s, 12.0, 25.0, 4 + s % 9) for s in (1, 2)])
    return ([Job('hover', p, s, 60.0, 120.0) for p in 'ABCDEF' for s in range(1, 6)]
            + [Job('paper', p, s, 60.0, 120.0) for p in 'ABCDEF' for s in range(1, 6)]
            + [Job('ablation', p, s, 60.0, 120.0) for p in 'AD' for s in range(1, 4)]
            + [Job('helix', p, s, 60.0, 70.0) for p in 'AE' for s in range(1, 6)]
            + [Job('random', None, s, 30.0, 70.0, 4 + s % 9) for s in range(1, 101)])


def fly(job: Job) -> dict:
    """Fly ``job``; its figures (a failure to calibrate or to take the A-hat is a result too)."""
    modules = load_modules(config_file('modules_paper.yaml'))
    controller = load_node_parameters(config_file('controller.yaml'),
                                      'controller')
    if job.kind == 'helix':
        controller.update(load_node_parameters(
            config_file('controller_trajectory.yaml'), 'controller'))
    flight_config = FlightConfig.from_parameters(controller)
    if job.kind == 'paper':
        flight_config = replace(flight_config, gains=ControllerGains.hover())
    if job.kind == 'ablation':
        gains = replace(flight_config.gains, lambda_z=0.0, lambda_phi=0.0, lambda_theta=0.0,
                        lambda_psi=0.0)
        flight_config = replace(flight_config, gains=gains)
    aggregator = parameter_values(AlignerConfig, load_node_parameters(
        config_file('imu_aggregator.yaml'), 'imu_aggregator'))
    sim_config = sim_config_from_parameters(
        {**load_node_parameters(config_file('sim.yaml'), 'sim'),
         'profile': job.profile})
    result = {'job': job.__dict__, 'label': job.label}
    try:
        if job.kind == 'scaled':
            modules, model, sim_config = scaled_setup(job.seed, job.mass_kg, modules, sim_config)
        elif job.platform is None:
            spec = random_platform(np.random.default_rng(job.seed), job.num_modules, modules)
            model = build_model(load_platform(spec), modules)
        else:
            model = build_model(load_platform(paper_platform_path(job.platform)), modules)
        mission = Mission(calibration_s=job.calibration_s, flight_s=job.flight_s,
                          helix=flight_config.helix)
        faults = load_faults(job.faults_file, model.num_rotors) if job.faults_file else None
        run = fly_mission(model, modules, mission, np.random.default_rng(job.seed), sim_config,
                          flight_config, aligner_period_s=aggregator['period'],
                          aligner_tolerance_s=aggregator['tolerance'],
                          aligner_max_age_s=aggregator['max_age'], faults=faults,
                          algorithm=job.algorithm,
                          model_error=ModelError(job.a_hat_error, job.payload_guess_error,
                                                 job.seed))
    except (PlatformError, CalibrationInputError, ConfigMatrixRejected) as err:
        result.update(crashed=True, crash_reason=f'{type(err).__name__}: {err}')
        return result
    t = run.truth[:, 0] - mission.takeoff_s
    sp_t = run.setpoints[:, 0] - mission.takeoff_s
    hover_until = mission.landing_call_s
    result.update(run.summary())
    result.update(
        calibration=calibration_errors(run.calibration.positions, model.imu_positions_body,
                                       run.calibration.rotations, model.imu_rotations),
        trace=_error_trace(t, run.truth[:, 1:4], sp_t, run.setpoints[:, 1:], hover_until),
        lyapunov=_resampled(run.lyapunov[:, 0] - mission.takeoff_s, run.lyapunov[:, 1],
                            hover_until))
    result['mass_kg'] = {'true': model.mass, 'calibrated': mass_from_a_hat(
        run.calibration.config_matrix), 'after_flight': mass_from_a_hat(run.a_hat_final)}
    result['cm_from_gc_m'] = {
        'true': (-model.gc_from_cm[:2]).tolist(),
        'after_flight': cm_from_a_hat(run.a_hat_final, run.calibration.inertia,
                                      run.calibration.positions[1:]).tolist()}
    return result


def _num_rotors(job: Job) -> int:
    if job.platform is None:
        return job.num_modules
    return load_platform(paper_platform_path(job.platform)).num_rotors


def _error_trace(t, truth, sp_t, setpoints, until_s) -> list:
    """Absolute error per axis, cm, every TRACE_STEP_S s of flight up to ``until_s``."""
    grid = np.arange(0.0, until_s, TRACE_STEP_S)
    if sp_t.size == 0:
        return []
    index = np.clip(np.searchsorted(sp_t, t, side='right') - 1, 0, sp_t.size - 1)
    error = np.abs(truth - setpoints[index]) * 100.0
    return [np.interp(grid, t, error[:, axis]).round(3).tolist() for axis in range(3)]


def _resampled(t, values, until_s) -> list:
    grid = np.arange(0.0, until_s, TRACE_STEP_S)
    if t.size == 0:
        return []
    return np.interp(grid, t, values).tolist()


def _progress(job, result: dict) -> str:
    return f'{result["label"]:<28} {_one_line(result):<34}'


def run_all(jobs: list, workers: int, fly_job: Callable = fly, describe: Callable = _progress,
            tag: str = 'experiments') -> list:
    """``fly_job(job)`` (a module-level function: it is pickled) for every job on ``workers``
    processes, printing progress with ETA (``describe(job, result)`` names each flight);
    results in job order. The fault campaign runs its flights through this too."""
    results = [None] * len(jobs)
    start = time.monotonic()
    context = multiprocessing.get_context('spawn')    # PyBullet: a fresh process per worker
    with context.Pool(workers) as pool:
        for done, (index, result) in enumerate(
                pool.imap_unordered(partial(_indexed, fly_job), list(enumerate(jobs))),
                start=1):
            results[index] = result
            elapsed = time.monotonic() - start
            eta = elapsed / done * (len(jobs) - done)
            print(f'[{tag}] {done:3d}/{len(jobs)}  {describe(jobs[index], result)} '
                  f'elapsed {elapsed:5.0f} s  ETA {eta:5.0f} s', flush=True)
    return results


def _indexed(fly_job: Callable, item):
    index, job = item
    return index, fly_job(job)


def _one_line(result: dict) -> str:
    if result['crashed']:
        return f'CRASHED ({(result["crash_reason"] or "")[:24]})'
    helix = (result.get('stage_error_cm') or {}).get('S3')
    if helix:
        return 'flew, S3 {x:.2f}/{y:.2f}/{z:.2f} cm'.format(**helix['mean_abs'])
    late = result['hover_error_cm'].get('t50_110') or result['hover_error_cm'].get('t20_50')
    if not late:
        return 'flew'
    return 'flew, {x:.2f}/{y:.2f}/{z:.2f} cm'.format(**late)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='experiments', description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='a few short flights')
    parser.add_argument('--workers', type=int, default=multiprocessing.cpu_count(),
                        help='parallel flights (default: one per core)')
    parser.add_argument('--out', type=Path, default=Path('docs'),
                        help='where experiments.md and figures/ go (default: docs)')
    parser.add_argument('--faults', type=Path, default=None, metavar='FILE.yaml',
                        help='inject the faults of this fault file in every flight')
    parser.add_argument('--profile', default=DEFAULT_PROFILE, metavar='ideal|hardware|FILE',
                        help=f'the sim profile (default {DEFAULT_PROFILE}; docs/sim_profiles.md)')
    parser.add_argument('--algorithm', choices=ALGORITHM_NAMES, default=DEFAULT_ALGORITHM,
                        help="ufo (ours), paper (the paper's whole algorithm) or se3 (our "
                             "calibration, the SE(3) baseline)")
    parser.add_argument('--a-hat-error', type=float, default=0.0, metavar='F',
                        help='every A-hat entry times 1 + F or 1 - F (signs from the seed)')
    parser.add_argument('--payload-guess-error', type=float, default=0.0, metavar='F',
                        help='the payload-mass guess times 1 + F (-0.4: 40 %% low)')
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.workers < 1:
        print(f'experiments: --workers must be >= 1, got {args.workers}', file=sys.stderr)
        return 2
    try:
        load_sim_profile(args.profile)
    except SimProfileError as err:
        print(f'experiments: --profile {err}', file=sys.stderr)
        return 2
    profile = (args.profile if args.profile in PROFILE_NAMES
               else str(Path(args.profile).resolve()))   # the workers may not share the cwd
    try:
        check_a_hat_error(args.a_hat_error, '--a-hat-error')
        check_payload_guess_error(args.payload_guess_error, '--payload-guess-error')
    except ModelErrorError as err:
        print(f'experiments: {err}', file=sys.stderr)
        return 2
    jobs = [replace(job, profile=profile, algorithm=args.algorithm,
                    a_hat_error=args.a_hat_error, payload_guess_error=args.payload_guess_error)
            for job in plan(args.quick)]
    if args.faults is not None:
        jobs = [replace(job, faults_file=str(args.faults.resolve())) for job in jobs]
        try:
            for num_rotors in sorted({_num_rotors(job) for job in jobs}):
                load_faults(args.faults, num_rotors)
        except FaultFileError as err:
            print(f'experiments: --faults {err}', file=sys.stderr)
            return 2
    print(f'[experiments] {len(jobs)} flights on {args.workers} workers', flush=True)
    started = time.monotonic()
    results = run_all(jobs, args.workers)
    path = write_report(results, args.out, wall_s=time.monotonic() - started,
                        workers=args.workers, quick=args.quick)
    print(f'[experiments] wrote {path} and {args.out / "figures"}/', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
