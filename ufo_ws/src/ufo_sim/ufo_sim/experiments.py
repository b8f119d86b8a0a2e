"""experiments: the campaign of issue 9, the paper's flights and platforms nobody has seen, in the
ROS-free closed loop, for both sim profiles and the three algorithms side by side.

    ./scripts/experiments.sh [--quick] [--workers N | --scheduler ADDRESS] [--out DIR]
                             [--resume] [--report-only] [--kinds K,K] [--profile P]
                             [--algorithm A] [--faults FILE.yaml]
                             [--a-hat-error F] [--payload-guess-error F]

Every flight runs in ufo_sim.core.closed_loop (the nodes' cores without DDS, the same config
files; a lockstep ROS run of the same seed gives the same commands) on Dask distributed
(ufo_sim.campaign: a LocalCluster on all cores, or --scheduler ADDRESS for a running cluster).
Every finished flight is appended to DIR/results.jsonl, a flight that raises as a failure row;
DIR/experiments.md and DIR/figures/*.png are then written from that table alone
(--report-only: only that, from the table there). --resume: fly only the jobs the table does
not hold yet (failed ones again). The grid (KINDS, one entry per kind of job; docs/campaign.md):
for the profiles `hardware` (the main one) and `ideal` (the regression one), each kind with the
algorithms that apply (`ufo` ours, `paper` the paper's whole algorithm, `se3` our calibration
with the SE(3) baseline, ufo_sim.core.variants):
  hover        A-F: calibration, take-off to (0, 0, 0.8) m, 120 s of flight with the last 10 s
               for landing (the paper's protocol), config/controller.yaml;
  gains        ours with the paper's hover gains (ControllerGains.hover());
  ablation     Lambda = 0 (no adaptation) on A and D;
  model_error  A-F with every A-hat entry off by +-20 % (signs from the seed) and the payload
               guess 40 % low (ufo_estimation.core.model_error), 60 s of flight;
  helix        the paper's trajectory flight (S1-S4) on A and E, config/controller_trajectory.yaml;
  circle       a level 1 m circle at 1 m/s on average (CIRCLE_PLAN), A and E, the trajectory gains;
  random       random platforms (4-8 modules): 60 s of hover each.
--quick: one short flight per cell of every table. --kinds, --profile, --algorithm: only those
cells (--profile FILE.yaml: the main profile's cells flown with that profile file). --faults:
every flight with the faults of a fault file (ufo_sim.core.faults); each result then has the
summary's faults, events and motors_stopped_s. --a-hat-error, --payload-guess-error: every
flight with those model errors instead of its cell's.
"""

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Optional

import numpy as np
from ament_index_python.packages import get_package_share_directory
from ufo_control.core.config_matrix import cm_from_a_hat, mass_from_a_hat
from ufo_control.core.controller import ControllerGains
from ufo_control.core.flight import ConfigMatrixRejected, FlightConfig
from ufo_control.core.trajectory import HelixPlan
from ufo_estimation.core.calibration import CalibrationInputError
from ufo_common.core.modules import ModuleSpec, load_modules
from ufo_common.core.parameters import parameter_values
from ufo_common.core.yaml_files import load_node_parameters
from ufo_estimation.core.aggregator import AlignerConfig
from ufo_estimation.core.model_error import (ModelError, ModelErrorError, check_a_hat_error,
                                             check_payload_guess_error)

from ufo_sim import experiment_report as report
from ufo_sim.campaign import FAILED, TABLE_NAME, CampaignError, read_table, run_campaign
from ufo_sim.core.closed_loop import fly_mission
from ufo_sim.core.engine import SimConfig, sim_config_from_parameters
from ufo_sim.core.faults import FaultFileError, load_faults
from ufo_sim.core.metrics import calibration_errors
from ufo_sim.core.mission import Mission
from ufo_sim.core.platform import (Platform, PlatformError, build_model, load_platform,
                                   paper_platform_path)
from ufo_sim.core.profiles import (DEFAULT_PROFILE, PROFILE_NAMES, SimProfileError,
                                   load_sim_profile)
from ufo_sim.core.random_platform import random_platform
from ufo_sim.core.scaled_platform import SCALED_MASSES_KG, scaled_setup
from ufo_sim.core.variants import ALGORITHM_NAMES, DEFAULT_ALGORITHM
from ufo_sim.experiment_report import TRACE_STEP_S

MAIN_PROFILE = 'hardware'       # issue 9: the done-when figures are for this profile
REGRESSION_PROFILE = 'ideal'    # today's physics: the figures must not regress
CAMPAIGN_PROFILES = (MAIN_PROFILE, REGRESSION_PROFILE)
CALIBRATION_S = 30.0            # hand-held calibration window of every full-campaign flight, s
                                # (docs/sim_profiles.md's protocol; the solve does not improve
                                # measurably from 30 to 60 s, and it is a fifth of a flight's CPU)
HOVER_FLIGHT_S = 120.0          # the paper's: the 50-110 s window, then 10 s to land
SHORT_FLIGHT_S = 60.0           # take-off and the 20-50 s window, then 10 s to land
QUICK_CALIBRATION_S, QUICK_FLIGHT_S = 12.0, SHORT_FLIGHT_S   # --quick: the 20-50 s window
END_AFTER_CRASH_S = 2.0         # a crashed flight is a verdict: the rest of it is not flown

# The circle flight (issue 9): 20 s after the take-off command, 30 s of a level 1 m circle,
# 30 / (2 pi) turns: 1 m/s on average (the angle's 9th-order profile peaks at 2.46 m/s). It
# starts on the circle (centre start - [radius, 0, 0]): the vehicle takes off from and hovers at
# CIRCLE_START_XY so that the circle is centred in the paper's 3.6 m arena (metrics).
CIRCLE_PLAN = HelixPlan(start_after_s=20.0, duration_s=30.0, radius_m=1.0,
                        turns=30.0 / (2.0 * math.pi), climb_m=0.0)
CIRCLE_START_XY = (CIRCLE_PLAN.radius_m, 0.0)
CIRCLE_FLIGHT_S = 70.0          # s: 20 s of hover, the circle, 10 s of hover, the landing


def config_file(name: str) -> Path:
    """A shipped parameters file (ufo_bringup/config/NAME)."""
    return Path(get_package_share_directory('ufo_bringup')) / 'config' / name


@dataclass(frozen=True)
class Job:
    """One flight: kind (a key of KINDS), platform 'A'..'F' or None (random), seed (sim and,
    for 'random', the platform draw), calibration_s and flight_s (s), num_modules (random
    platforms), faults_file: a fault file to inject ('' none), profile: the sim profile's name
    or file; algorithm: 'ufo', 'paper' or 'se3' (ufo_sim.core.variants); a_hat_error,
    payload_guess_error: the model errors' F (0: none; seeded by ``seed``); mass_kg: the total
    mass of a 'scaled' job's vehicle (ufo_sim.core.scaled_platform)."""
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
        profile = self.profile if self.profile in PROFILE_NAMES else Path(self.profile).stem
        return f'{profile} {self.kind} {self.algorithm} {name} seed {self.seed}'


def _unchanged(flight_config: FlightConfig) -> FlightConfig:
    return flight_config


def _paper_gains(flight_config: FlightConfig) -> FlightConfig:
    return replace(flight_config, gains=ControllerGains.hover())


def _no_adaptation(flight_config: FlightConfig) -> FlightConfig:
    return replace(flight_config, gains=replace(
        flight_config.gains, lambda_z=0.0, lambda_phi=0.0, lambda_theta=0.0, lambda_psi=0.0))


def job_platform(job: Job, modules: ModuleSpec) -> Platform:
    """The platform of ``job``: the paper's ``job.platform``, or (None) the random platform
    of ``job.num_modules`` modules drawn from ``job.seed``."""
    if job.platform is None:
        return load_platform(random_platform(np.random.default_rng(job.seed), job.num_modules,
                                             modules))
    return load_platform(paper_platform_path(job.platform))


def cells(kind: str, platforms, seeds: int, algorithms, profile: str, calibration_s: float,
          flight_s: float, **fields) -> list:
    """The jobs of one cell per (algorithm, platform): ``seeds`` seeds each (1..seeds)."""
    return [Job(kind, platform, seed, calibration_s, flight_s, profile=profile,
                algorithm=algorithm, **fields)
            for algorithm in algorithms for platform in platforms
            for seed in range(1, seeds + 1)]


@dataclass(frozen=True)
class Kind:
    """One kind of job: how the campaign plans it, flies it and reports it. Adding a kind is
    one entry of KINDS (and, if it needs them, its functions).

    jobs(quick, profile): its jobs under ``profile`` (a name of CAMPAIGN_PROFILES) in a full
    campaign or in --quick; section(results, context): its markdown lines in the report from
    its results of one profile (ufo_sim.experiment_report.ReportContext); controller_files: the
    parameter files of the controller, later ones overriding; flight_config: what the kind
    changes in the FlightConfig of those files (before the algorithm's changes); platform(job,
    modules): the Platform flown; initial_xy_m: where it stands; setup: instead of platform,
    a kind that scales the modules and the sim with the vehicle builds all three."""
    name: str
    jobs: Callable[[bool, str], list]
    section: Callable[[list, 'report.ReportContext'], list]
    controller_files: tuple = ('controller.yaml',)
    flight_config: Callable[[FlightConfig], FlightConfig] = _unchanged
    platform: Callable[[Job, ModuleSpec], Platform] = job_platform
    initial_xy_m: tuple = (0.0, 0.0)    # m, world ENU: where the vehicle stands at the start
    setup: Optional[Callable] = None    # (job, modules, sim_config) -> the three, the model built


def _hover_jobs(quick: bool, profile: str) -> list:
    if quick:
        return cells('hover', 'A', 1, ALGORITHM_NAMES, profile, QUICK_CALIBRATION_S,
                     QUICK_FLIGHT_S)
    if profile == MAIN_PROFILE:     # ours: the done-when cells; the others: context
        return (cells('hover', 'ABCDEF', 5, ('ufo',), profile, CALIBRATION_S, HOVER_FLIGHT_S)
                + cells('hover', 'ABCDEF', 1, ('paper', 'se3'), profile, CALIBRATION_S,
                        HOVER_FLIGHT_S))
    # the regression profile: ours keeps today's figures (a done-when cell)
    return cells('hover', 'ABCDEF', 5, ('ufo',), profile, CALIBRATION_S, HOVER_FLIGHT_S)


def _gains_jobs(quick: bool, profile: str) -> list:
    if profile != MAIN_PROFILE:
        return []
    if quick:
        return cells('gains', 'D', 1, ('ufo',), profile, QUICK_CALIBRATION_S, QUICK_FLIGHT_S)
    return cells('gains', 'AD', 1, ('ufo',), profile, CALIBRATION_S, HOVER_FLIGHT_S)


def _ablation_jobs(quick: bool, profile: str) -> list:
    if quick:
        return cells('ablation', 'A', 1, ('ufo', 'paper'), profile, QUICK_CALIBRATION_S,
                     QUICK_FLIGHT_S)
    return cells('ablation', 'AD', 1, ('ufo', 'paper'), profile, CALIBRATION_S, HOVER_FLIGHT_S)


def _model_error_jobs(quick: bool, profile: str) -> list:
    errors = {'a_hat_error': 0.2, 'payload_guess_error': -0.4}     # issue 9's cell
    if quick:
        return cells('model_error', 'A', 1, ('ufo', 'se3'), profile, QUICK_CALIBRATION_S,
                     QUICK_FLIGHT_S, **errors)
    if profile != MAIN_PROFILE:
        return []
    return (cells('model_error', 'ABCDEF', 5, ('ufo',), profile, CALIBRATION_S,
                  SHORT_FLIGHT_S, **errors)
            + cells('model_error', 'A', 1, ('se3',), profile, CALIBRATION_S, SHORT_FLIGHT_S,
                    **errors))


def _helix_flight_s() -> float:
    helix = FlightConfig.from_parameters(_controller_parameters(KINDS['helix'])).helix
    return Mission.default_flight_s(helix)


def _helix_jobs(quick: bool, profile: str) -> list:
    seeds = {'ufo': 5, 'se3': 2, 'paper': 1} if profile == MAIN_PROFILE else \
        {'ufo': 5, 'se3': 0, 'paper': 0}
    calibration_s = QUICK_CALIBRATION_S if quick else CALIBRATION_S
    return [job for algorithm in ALGORITHM_NAMES
            for job in cells('helix', 'A' if quick else 'AE', 1 if quick else seeds[algorithm],
                             (algorithm,), profile, calibration_s, _helix_flight_s())]


def _circle_plan(flight_config: FlightConfig) -> FlightConfig:
    return replace(flight_config, helix=CIRCLE_PLAN,
                   hover_position=(*CIRCLE_START_XY, flight_config.hover_position[2]))


def _circle_jobs(quick: bool, profile: str) -> list:
    if quick:
        return cells('circle', 'A', 1, ('ufo', 'se3'), profile, QUICK_CALIBRATION_S,
                     CIRCLE_FLIGHT_S)
    if profile == MAIN_PROFILE:     # ours: the done-when cell; SE(3): the comparison
        return (cells('circle', 'AE', 5, ('ufo',), profile, CALIBRATION_S, CIRCLE_FLIGHT_S)
                + cells('circle', 'AE', 2, ('se3',), profile, CALIBRATION_S, CIRCLE_FLIGHT_S))
    return []


def _scaled_jobs(quick: bool, profile: str) -> list:
    # two vehicles per mass, 0.03-3 kg (seeds 1, 2, ... and 9, 10, ...; --quick: one of the
    # lightest and one of the heaviest), under the main profile only
    if profile != MAIN_PROFILE:
        return []
    masses = (0.03, 3.0) if quick else SCALED_MASSES_KG
    calibration_s, flight_s = ((QUICK_CALIBRATION_S, QUICK_FLIGHT_S) if quick
                               else (CALIBRATION_S, SHORT_FLIGHT_S))
    draws = (0,) if quick else (0, len(masses))
    return [Job('scaled', f'{mass:g} kg', seed + draw, calibration_s, flight_s, profile=profile,
                mass_kg=float(mass)) for draw in draws
            for seed, mass in enumerate(masses, start=1)]


def _scaled_setup(job: Job, modules: ModuleSpec, sim_config):
    return scaled_setup(job.seed, job.mass_kg, modules, sim_config)


def _random_jobs(quick: bool, profile: str) -> list:
    # the done-when's 100 platforms of 4-12 modules (60 s of flight, the last 10 s to land); 10
    # of them under the regression profile
    seeds = (1, 2) if quick else range(1, (100 if profile == MAIN_PROFILE else 10) + 1)
    calibration_s, flight_s = ((QUICK_CALIBRATION_S, QUICK_FLIGHT_S) if quick
                               else (CALIBRATION_S, SHORT_FLIGHT_S))
    return [Job('random', None, seed, calibration_s, flight_s, 4 + seed % 9, profile=profile)
            for seed in seeds]


# The kinds, in the report's order. Each entry: name -> how its jobs are planned, flown and
# reported (Kind); another kind is one more entry here.
KINDS = {kind.name: kind for kind in (
    Kind('hover', _hover_jobs, report.hover_section),
    Kind('gains', _gains_jobs, report.gains_section, flight_config=_paper_gains),
    Kind('ablation', _ablation_jobs, report.ablation_section, flight_config=_no_adaptation),
    Kind('model_error', _model_error_jobs, report.model_error_section),
    Kind('helix', _helix_jobs, report.helix_section,
         controller_files=('controller.yaml', 'controller_trajectory.yaml')),
    Kind('circle', _circle_jobs, report.circle_section,
         controller_files=('controller.yaml', 'controller_trajectory.yaml'),
         flight_config=_circle_plan, initial_xy_m=CIRCLE_START_XY),
    Kind('scaled', _scaled_jobs, report.scaled_section, setup=_scaled_setup),
    Kind('random', _random_jobs, report.random_section),
)}


def plan(quick: bool, profiles=CAMPAIGN_PROFILES, kinds=None) -> list:
    """The jobs of a full campaign, or of --quick: every kind of ``kinds`` (default all of
    KINDS) under every profile of ``profiles``."""
    return [job for profile in profiles for name in (kinds or KINDS)
            for job in KINDS[name].jobs(quick, profile)]


def _controller_parameters(kind: Kind) -> dict:
    parameters = {}
    for name in kind.controller_files:
        parameters.update(load_node_parameters(config_file(name), 'controller'))
    return parameters


def fly(job: Job) -> dict:
    """Fly ``job``; its figures (a failure to calibrate or to take the A-hat is a result too:
    crashed, with its crash_reason)."""
    kind = KINDS[job.kind]
    modules = load_modules(config_file('modules_paper.yaml'))
    flight_config = kind.flight_config(FlightConfig.from_parameters(
        _controller_parameters(kind)))
    aggregator = parameter_values(AlignerConfig, load_node_parameters(
        config_file('imu_aggregator.yaml'), 'imu_aggregator'))
    sim_config = sim_config_from_parameters(
        {**load_node_parameters(config_file('sim.yaml'), 'sim'),
         'profile': job.profile})
    sim_config = replace(sim_config, initial_xy_m=kind.initial_xy_m)
    result = {'job': job.__dict__, 'label': job.label}
    try:
        modules, model, sim_config = _vehicle(job, modules, sim_config)
        mission = Mission(calibration_s=job.calibration_s, flight_s=job.flight_s,
                          helix=flight_config.helix)
        faults = load_faults(job.faults_file, model.num_rotors) if job.faults_file else None
        run = fly_mission(model, modules, mission, np.random.default_rng(job.seed), sim_config,
                          flight_config, aligner_period_s=aggregator['period'],
                          aligner_tolerance_s=aggregator['tolerance'],
                          aligner_max_age_s=aggregator['max_age'], faults=faults,
                          algorithm=job.algorithm,
                          model_error=ModelError(job.a_hat_error, job.payload_guess_error,
                                                 job.seed),
                          end_after_crash_s=END_AFTER_CRASH_S)
    except (PlatformError, CalibrationInputError, ConfigMatrixRejected) as err:
        result.update(crashed=True, crash_reason=f'{type(err).__name__}: {err}')
        return result
    t = run.truth[:, 0] - mission.takeoff_s
    sp_t = run.setpoints[:, 0] - mission.takeoff_s
    hover_until = min(mission.landing_call_s, t[-1])
    result.update(run.summary(), ended_after_crash_s=run.ended_after_crash_s)
    result.update(
        calibration=calibration_errors(run.calibration.positions, model.imu_positions_body,
                                       run.calibration.rotations, model.imu_rotations),
        trace=_error_trace(t, run.truth[:, 1:4], sp_t, run.setpoints[:, 1:], hover_until),
        lyapunov=_resampled(run.lyapunov[:, 0] - mission.takeoff_s, run.lyapunov[:, 1],
                            hover_until))
    result['num_rotors'] = model.num_rotors
    result['mass_kg'] = {'true': model.mass, 'calibrated': mass_from_a_hat(
        run.calibration.config_matrix), 'after_flight': mass_from_a_hat(run.a_hat_final)}
    result['cm_from_gc_m'] = {
        'true': (-model.gc_from_cm[:2]).tolist(),
        'after_flight': cm_from_a_hat(run.a_hat_final, run.calibration.inertia,
                                      run.calibration.positions[1:]).tolist()}
    return result


def _vehicle(job: Job, modules: ModuleSpec, sim_config: SimConfig) -> tuple:
    """(modules, model, sim_config) of ``job``: its kind's setup, or its platform's model."""
    kind = KINDS[job.kind]
    if kind.setup is not None:
        return kind.setup(job, modules, sim_config)
    return modules, build_model(kind.platform(job, modules), modules), sim_config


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


def _describe(job: Job, row: dict) -> str:
    """A finished flight on the progress line."""
    if row['status'] == FAILED:
        return f'{row["label"]:<40} FAILED ({row["error_type"]}: {row["error"]})'[:86]
    return f'{row["label"]:<40} {_one_line(row):<44}'


def run_all(jobs: list, workers: int, fly_job: Callable = fly,
            describe: Optional[Callable] = None,
            tag: str = 'experiments', scheduler: Optional[str] = None) -> list:
    """``fly_job(job)`` (a module-level function: it is pickled) for every job on Dask
    (ufo_sim.campaign.run_campaign: ``workers`` local processes, or the cluster of
    ``scheduler``), printing progress with ETA (``describe(job, result)`` names each flight);
    results in job order, no table. The fault campaign runs its flights through this. Raises
    CampaignError naming the first flight that raised, once every flight has finished."""
    rows = run_campaign(jobs, fly_job, workers=workers, scheduler=scheduler, describe=describe,
                        tag=tag)
    failed = [row for row in rows if row['status'] == FAILED]
    if failed:
        raise CampaignError(f'{len(failed)} flights raised; {failed[0]["label"]}: '
                            f'{failed[0]["error_type"]}: {failed[0]["error"]}')
    return rows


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


def _fail(message: str) -> int:
    print(f'experiments: {message}', file=sys.stderr)
    return 2


def _names(text: str, allowed, flag: str) -> list:
    """The comma-separated names of ``text``, each one of ``allowed``, else ValueError."""
    names = [name.strip() for name in text.split(',') if name.strip()]
    unknown = [name for name in names if name not in allowed]
    if unknown or not names:
        raise ValueError(f'{flag}: one or more of {", ".join(allowed)}, got {text!r}')
    return names


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='experiments', description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true',
                        help='one short flight per cell of every table')
    parser.add_argument('--workers', type=int, default=os.cpu_count(),
                        help='local cluster size, processes (default: one per core)')
    parser.add_argument('--scheduler', default=None, metavar='ADDRESS',
                        help='a running Dask scheduler (tcp://host:8786) instead of a local '
                             'cluster; its workers need this workspace')
    parser.add_argument('--out', type=Path, default=Path('docs'),
                        help=f'where {TABLE_NAME}, experiments.md and figures/ go '
                             '(default: docs)')
    parser.add_argument('--resume', action='store_true',
                        help=f'fly only the jobs OUT/{TABLE_NAME} does not hold yet')
    parser.add_argument('--report-only', action='store_true',
                        help=f'no flight: the report from OUT/{TABLE_NAME}')
    parser.add_argument('--kinds', default=','.join(KINDS), metavar='K,K',
                        help=f'only these kinds (default all: {",".join(KINDS)})')
    parser.add_argument('--profile', default=None, metavar='ideal|hardware|FILE',
                        help='only this profile\'s cells (default: '
                             f'{" and ".join(CAMPAIGN_PROFILES)}; a file: the main profile\'s '
                             'cells with it)')
    parser.add_argument('--algorithm', default=','.join(ALGORITHM_NAMES), metavar='A,A',
                        help='only these algorithms: ufo (ours), paper (the paper\'s whole '
                             'algorithm), se3 (our calibration, the SE(3) baseline)')
    parser.add_argument('--faults', type=Path, default=None, metavar='FILE.yaml',
                        help='inject the faults of this fault file in every flight')
    parser.add_argument('--a-hat-error', type=float, default=None, metavar='F',
                        help='every flight: every A-hat entry times 1 + F or 1 - F (signs from '
                             'the seed)')
    parser.add_argument('--payload-guess-error', type=float, default=None, metavar='F',
                        help='every flight: the payload-mass guess times 1 + F (-0.4: 40 %% low)')
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    table = args.out / TABLE_NAME
    if args.report_only:
        return _report(table, args.out, quick=args.quick)
    if args.workers < 1:
        return _fail(f'--workers must be >= 1, got {args.workers}')
    try:
        kinds = _names(args.kinds, tuple(KINDS), '--kinds')
        algorithms = _names(args.algorithm, ALGORITHM_NAMES, '--algorithm')
    except ValueError as err:
        return _fail(str(err))
    profiles, profile_file = CAMPAIGN_PROFILES, None
    if args.profile is not None:
        try:
            load_sim_profile(args.profile)
        except SimProfileError as err:
            return _fail(f'--profile {err}')
        if args.profile in PROFILE_NAMES:
            profiles = (args.profile,)
        else:
            # the main profile's cells with this file; the workers may not share the cwd
            profiles, profile_file = (MAIN_PROFILE,), str(Path(args.profile).resolve())
    errors = {}
    try:
        if args.a_hat_error is not None:
            errors['a_hat_error'] = check_a_hat_error(args.a_hat_error, '--a-hat-error')
        if args.payload_guess_error is not None:
            errors['payload_guess_error'] = check_payload_guess_error(
                args.payload_guess_error, '--payload-guess-error')
    except ModelErrorError as err:
        return _fail(str(err))
    jobs = [replace(job, profile=profile_file or job.profile, **errors)
            for job in plan(args.quick, profiles, kinds) if job.algorithm in algorithms]
    if args.faults is not None:
        jobs = [replace(job, faults_file=str(args.faults.resolve())) for job in jobs]
        try:
            modules = load_modules(config_file('modules_paper.yaml'))
            for num_rotors in sorted({_vehicle(job, modules, SimConfig())[1].num_rotors
                                      for job in jobs}):
                load_faults(args.faults, num_rotors)
        except FaultFileError as err:
            return _fail(f'--faults {err}')
    jobs = list(dict.fromkeys(jobs))    # the flags may make two cells' jobs one
    # the longest flights first (Dask starts them in submission order): no long tail at the end
    jobs.sort(key=lambda job: -(job.calibration_s + job.flight_s))
    print(f'[experiments] {len(jobs)} flights, table {table}', flush=True)
    started = time.monotonic()
    try:
        run_campaign(jobs, fly, table=table, workers=args.workers, scheduler=args.scheduler,
                     resume=args.resume, describe=_describe, tag='experiments')
    except (CampaignError, OSError) as err:      # a bad table, an unreachable scheduler
        return _fail(str(err))
    return _report(table, args.out, quick=args.quick, wall_s=time.monotonic() - started,
                   workers=None if args.scheduler else args.workers)


def _report(table: Path, out: Path, quick: bool, wall_s: Optional[float] = None,
            workers: Optional[int] = None) -> int:
    """DIR/experiments.md and DIR/figures/ from the table alone."""
    try:
        rows = read_table(table)
    except CampaignError as err:
        return _fail(str(err))
    if not rows:
        return _fail(f'{table}: no flight in the table')
    sections = [(name, kind.section) for name, kind in KINDS.items()]
    path = report.write_report(rows, out, sections, quick=quick, wall_s=wall_s,
                               workers=workers)
    print(f'[experiments] wrote {path} and {out / "figures"}/ from {table}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
