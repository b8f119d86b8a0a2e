"""fault_report: every fault of the fault-file schema on platforms A, D and F, in the ROS-free
closed loop, and docs/faults.md from the results.

    ./scripts/faults.sh [--workers N] [--out DIR] [--platforms ADF] [--cases a,b]
                        [--record-before | --results FILE.json]

Each flight: 20 s of hand calibration, take-off, the fault FAULT_START_S s after the take-off
command, landing called LAND_AFTER_S s after it, the end FLIGHT_S s after it (short missions so
the campaign takes minutes on 2 cores). Per fault and platform the report gives the largest
distance from the setpoint after the fault started, the mean distance over the last
RECOVERED_WINDOW_S s before the landing call, when the motors stopped for good and what the
stack said; a module_imu fault acts on the calibration and shows what the calibration said.

--record-before writes the raw results to DIR/faults_before.json with the git commit they came
from instead of the report: the stack before issue 8's changes, the "before" column the report
renders beside each later run. --results FILE.json renders the report from such a file instead
of flying.
"""

import argparse
import datetime
import json
import multiprocessing
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402
from ufo_control.core.flight import ConfigMatrixRejected, FlightConfig  # noqa: E402
from ufo_estimation.core.calibration import (CalibrationInputError,  # noqa: E402
                                             InsufficientExcitationError)
from ufo_common.core.modules import load_modules  # noqa: E402
from ufo_common.core.parameters import parameter_values  # noqa: E402
from ufo_common.core.yaml_files import load_node_parameters  # noqa: E402
from ufo_common.topics import IMU, absolute  # noqa: E402
from ufo_estimation.core.aggregator import AlignerConfig  # noqa: E402

from ufo_sim.core.closed_loop import fly_mission  # noqa: E402
from ufo_sim.core.engine import sim_config_from_parameters  # noqa: E402
from ufo_sim.core.faults import load_faults  # noqa: E402
from ufo_sim.core.metrics import (AIRBORNE_AFTER_TAKEOFF_S, calibration_errors,  # noqa: E402
                                  max_error_cm, tilt_angles)
from ufo_sim.core.mission import Mission  # noqa: E402
from ufo_sim.core.platform import build_model, load_platform, paper_platform_path  # noqa: E402
from ufo_sim.experiments import config_file, run_all  # noqa: E402

CALIBRATION_S = 20.0
FLIGHT_S = 70.0               # take-off command to the end of the run
MISSION = Mission(calibration_s=CALIBRATION_S, flight_s=FLIGHT_S)
LAND_AFTER_S = MISSION.landing_call_s   # the landing call, s of flight
FAULT_START_S = 20.0          # every platform hovers within 1.5 cm by 15 s (docs/experiments.md)
RECOVERED_WINDOW_S = 5.0
TRACE_STEP_S = 0.1
PLATFORMS = 'ADF'
SEED = 1
BEFORE_FILE = 'faults_before.json'
_OUTLIER = [0.5, 0.0, 0.0]
CASES = {   # name -> (what it is, the faults: list of file entries)
    'none': ('no fault', []),
    'dropout_0.5s': ('mocap gone for 0.5 s',
                     [{'type': 'mocap_dropout', 'start': FAULT_START_S, 'duration': 0.5}]),
    'dropout_permanent': ('mocap gone for good',
                          [{'type': 'mocap_dropout', 'start': FAULT_START_S}]),
    'freeze_permanent': ('mocap repeats its last pose (fresh stamps) for good',
                         [{'type': 'mocap_freeze', 'start': FAULT_START_S}]),
    'outlier_one': ('one 0.5 m mocap outlier',
                    [{'type': 'mocap_outlier', 'start': FAULT_START_S, 'duration': 0.01,
                      'rate': 10.0, 'offset': _OUTLIER}]),
    'outliers_10hz_1s': ('0.5 m mocap outliers at 10 Hz for 1 s',
                         [{'type': 'mocap_outlier', 'start': FAULT_START_S, 'duration': 1.0,
                           'rate': 10.0, 'offset': _OUTLIER}]),
    'rotor_70pct': ('module 1 at 70 % thrust for good',
                    [{'type': 'rotor_degradation', 'start': FAULT_START_S, 'module': 1,
                      'factor': 0.7}]),
    'payload_+30pct': ('total mass +30 % for good (CM unchanged)',
                       [{'type': 'payload_change', 'start': FAULT_START_S,
                         'mass_factor': 1.3}]),
    'gust_2N_3s': ('2 N along world x at the CM for 3 s',
                   [{'type': 'force', 'start': FAULT_START_S, 'duration': 3.0,
                     'force': [2.0, 0.0, 0.0]}]),
    # upsets: the supervisor must stop the motors within 1 s (docs/safety.md)
    'rotor1_dead': ('module 1 rotor dead (0 % thrust) for good: a quadrotor flips',
                    [{'type': 'rotor_degradation', 'start': FAULT_START_S, 'module': 1,
                      'factor': 0.0}]),
    'knock_1.5Nm': ('a knock: 1.5 N m about body x for 0.2 s tips it over',
                    [{'type': 'torque', 'start': FAULT_START_S, 'duration': 0.2,
                      'torque': [1.5, 0.0, 0.0]}]),
    'pinned_slide': ('pinned on the ground and pushed along it: 40 N down, 6 N along x for 6 s',
                     [{'type': 'force', 'start': FAULT_START_S, 'duration': 6.0,
                       'force': [6.0, 0.0, -40.0]}]),
    'takeoff_tip': ('module 1 at 30 % thrust from the take-off command: the take-off tips over',
                    [{'type': 'rotor_degradation', 'start': 0.0, 'module': 1, 'factor': 0.3}]),
    'imu_stale_0.3s': (f'{absolute(IMU.name)} silent for 0.3 s',
                       [{'type': 'imu_stale', 'start': FAULT_START_S, 'duration': 0.3}]),
    'module_imu_zeros': ('module 2 IMU reads zeros in the calibration',
                         [{'type': 'module_imu', 'module': 2, 'mode': 'zeros'}]),
    'module_imu_nan': ('module 2 IMU reads NaN in the calibration',
                       [{'type': 'module_imu', 'module': 2, 'mode': 'nan'}]),
    'module_imu_missing': ('module 2 IMU silent in the calibration',
                           [{'type': 'module_imu', 'module': 2, 'mode': 'missing'}]),
    'control_imu_zeros': ('control module IMU reads zeros in the calibration',
                          [{'type': 'module_imu', 'module': 0, 'mode': 'zeros'}]),
}
# What a calibration or the flight stack refuses with: a result of the campaign, not a bug of it.
REFUSALS = (CalibrationInputError, InsufficientExcitationError, ConfigMatrixRejected,
            np.linalg.LinAlgError)


@dataclass(frozen=True)
class FaultJob:
    case: str
    platform: str
    seed: int = SEED

    @property
    def label(self) -> str:
        return f'{self.case} {self.platform}'


def fly(job: FaultJob) -> dict:
    """One flight of the campaign: its figures, or the refusal that stopped it."""
    modules = load_modules(config_file('modules_paper.yaml'))
    flight_config = FlightConfig.from_parameters(load_node_parameters(
        config_file('controller.yaml'), 'controller'))
    aggregator = parameter_values(AlignerConfig, load_node_parameters(
        config_file('imu_aggregator.yaml'), 'imu_aggregator'))
    # The ideal profile, as the campaign's record of outcomes before (docs/faults.md).
    sim_config = sim_config_from_parameters(
        {**load_node_parameters(config_file('sim.yaml'), 'sim'), 'profile': 'ideal'})
    model = build_model(load_platform(paper_platform_path(job.platform)), modules)
    entries = CASES[job.case][1]
    faults = load_faults({'faults': entries}, model.num_rotors)
    mission = MISSION
    result = {'case': job.case, 'platform': job.platform, 'seed': job.seed, 'faults': entries}
    try:
        run = fly_mission(model, modules, mission, np.random.default_rng(job.seed), sim_config,
                          flight_config, aligner_period_s=aggregator['period'],
                          aligner_tolerance_s=aggregator['tolerance'],
                          aligner_max_age_s=aggregator['max_age'], faults=faults)
    except REFUSALS as err:
        result['refused'] = f'{type(err).__name__}: {err}'
        return result
    t = run.truth[:, 0] - mission.takeoff_s
    positions = run.truth[:, 1:4]
    sp_t, setpoints = run.setpoints[:, 0] - mission.takeoff_s, run.setpoints[:, 1:].copy()
    # the failsafe's setpoint sinks below the ground until the ground contact stops the motors
    # (core.flight): a vehicle is at best on the ground, the take-off height (the first setpoint)
    setpoints[:, 2] = np.maximum(setpoints[:, 2], setpoints[0, 2])
    flight_faults = [e for e in entries if 'start' in e]
    fault_start = min((e['start'] for e in flight_faults), default=AIRBORNE_AFTER_TAKEOFF_S)
    tilt = tilt_angles(run.truth[:, 4:8])
    result.update(run.summary())
    after = t >= fault_start
    result.update(             # the campaign's distances count from the fault on
        calibration=calibration_errors(run.calibration.positions, model.imu_positions_body,
                                       run.calibration.rotations, model.imu_rotations),
        fault_start_s=fault_start,
        max_error_cm=max_error_cm(t, positions, sp_t, setpoints, fault_start, LAND_AFTER_S),
        recovered_error_cm=_mean_distance_cm(t, positions, sp_t, setpoints,
                                             LAND_AFTER_S - RECOVERED_WINDOW_S, LAND_AFTER_S),
        max_tilt_deg=round(float(np.degrees(tilt[after].max())), 1) if after.any() else None,
        trace=_error_trace(t, positions, sp_t, setpoints))
    return result


def _setpoint_error(t, positions, sp_t, setpoints) -> np.ndarray:
    """(K,) m distance of each truth sample from the latest earlier setpoint (NaN before any)."""
    if sp_t.size == 0:
        return np.full(t.size, np.nan)
    index = np.clip(np.searchsorted(sp_t, t, side='right') - 1, 0, sp_t.size - 1)
    distance = np.linalg.norm(positions - setpoints[index], axis=1)
    return np.where(t >= sp_t[0], distance, np.nan)


def _mean_distance_cm(t, positions, sp_t, setpoints, start_s, end_s) -> Optional[float]:
    selected = (t >= start_s) & (t <= end_s)
    distance = _setpoint_error(t, positions, sp_t, setpoints)[selected]
    if not np.any(np.isfinite(distance)):
        return None
    return round(float(np.nanmean(distance)) * 100.0, 3)


def _error_trace(t, positions, sp_t, setpoints) -> list:
    """Distance from the setpoint, cm, every TRACE_STEP_S s of flight (None before a setpoint)."""
    grid = np.arange(0.0, FLIGHT_S, TRACE_STEP_S)
    error = np.interp(grid, t, _setpoint_error(t, positions, sp_t, setpoints) * 100.0)
    return [None if not np.isfinite(e) else round(float(e), 2) for e in error]


def plan(platforms: str, cases) -> list:
    return [FaultJob(case, platform) for case in cases for platform in platforms]


def _progress(job: FaultJob, result: dict) -> str:
    return f'{job.label:<24} {_one_line(result)[:60]:<60}'


def _one_line(result: dict) -> str:
    if 'refused' in result:
        return f'refused: {result["refused"]}'
    return (f'max {_cm(result["max_error_cm"])}, after {_cm(result["recovered_error_cm"])}, '
            f'motors stopped {_s(result["motors_stopped_s"])}'
            + (f', {result["crash_reason"]}' if result['crashed'] else ''))


def _cm(value) -> str:
    return '-' if value is None else f'{value:.1f} cm'


def _s(value) -> str:
    return '-' if value is None else f'{value:.1f} s'


def _events_cell(result: dict, limit: int = 4) -> str:
    """The events after the take-off routine, abbreviated: 't kind: message' (first 60 chars)."""
    if 'refused' in result:
        return _escape(result['refused'][:160])
    routine = ('takeoff -> hover', 'arm: armed', 'land: landing')
    events = [e for e in result['events'] if e['message'] not in routine
              and not e['message'].startswith('takeoff: taking off')]
    cells = [f'{e["t"]:.1f} {e["kind"]}: {e["message"][:60]}' for e in events[:limit]]
    if len(events) > limit:
        cells.append(f'(+{len(events) - limit} more)')
    return _escape('; '.join(cells) or '-')


def _escape(text: str) -> str:
    return text.replace('|', '\\|').replace('\n', ' ')


def _row(result: Optional[dict]) -> list:
    if result is None:
        return ['', '', '', '', '']
    if 'refused' in result:
        return ['-', '-', '-', '-', '**refused**: ' + _events_cell(result)]
    crash = f' ({result["crash_reason"]} at {result["crash_time_s"]:.1f} s)' \
        if result['crashed'] else ''
    return [_cm(result['max_error_cm']), _cm(result['recovered_error_cm']),
            f'{result["max_tilt_deg"]:.0f} deg' if result['max_tilt_deg'] is not None else '-',
            _s(result['motors_stopped_s']), _events_cell(result) + crash]


def git_commit() -> str:
    """The commit of the working tree this runs from ('+dirty' when it has changes), or
    'unknown' outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=here, capture_output=True,
                                text=True, check=True).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                               cwd=here, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'
    return commit + ('+dirty' if dirty.strip() else '')


def write_report(results: list, out: Path, wall_s: float, workers: int,
                 before: Optional[dict], commit: str) -> Path:
    """out/faults.md and out/figures/faults_<case>.png; ``before``: the faults_before.json
    document or None; ``commit``: what the flights ran. Returns the markdown's path."""
    figures = out / 'figures'
    figures.mkdir(parents=True, exist_ok=True)
    before_results = {(r['case'], r['platform']): r for r in (before or {}).get('results', [])}
    cases = list(dict.fromkeys(r['case'] for r in results))
    lines = [
        '# Faults',
        '',
        f'Generated by `./scripts/faults.sh` on {datetime.date.today().isoformat()} from commit '
        f'`{commit}`: {len(results)} flights in {wall_s / 60:.1f} min on {workers} '
        f'workers, in the ROS-free closed loop (`ufo_sim.core.closed_loop`, the nodes\' cores '
        f'and config files), seed {SEED}. Each flight: {CALIBRATION_S:.0f} s of hand '
        f'calibration, take-off to (0, 0, 0.8) m, the fault {FAULT_START_S:.0f} s after the '
        f'take-off command, the landing call at {LAND_AFTER_S:.0f} s, the end at '
        f'{FLIGHT_S:.0f} s. The faults come from the fault-file schema (`ufo_sim.core.faults`; '
        f'`./scripts/demo.sh --faults FILE.yaml` injects the same in the ROS graph).',
        '',
        'Columns: **max** the largest distance of the reference point from the setpoint after '
        'the fault started (module IMU faults: after 8 s of flight) until the landing call; '
        f'**after** the mean distance over the last {RECOVERED_WINDOW_S:.0f} s before the '
        'landing call; **tilt** the largest tilt after the fault; **motors stopped** the flight '
        'time from which every rotor command stayed zero (a normal landing disarms about 6 s '
        'after the landing call); **the stack said** the flight events after take-off (time, '
        'kind, message, abbreviated), or what refused the calibration. A crash verdict '
        '(tilted past 75 deg, left the arena, touched the ground while it should fly) is '
        'appended.',
        '',
    ]
    label = 'now'
    if before and before['commit'] == commit:
        label = 'before'
        lines += [f'These are the **before** results (`docs/{BEFORE_FILE}`): the flight stack '
                  f'before issue 8 (no supervisor, no integral action). A run of '
                  f'`./scripts/faults.sh` on a later commit shows them beside its own.', '']
        before_results = {}
    elif before:
        lines += [f'**Before**: the same campaign on commit `{before["commit"]}` '
                  f'({before["date"]}), the flight stack before issue 8 (no supervisor, no '
                  f'integral action), from `docs/{BEFORE_FILE}`.', '']
    for case in cases:
        description = CASES[case][0] if case in CASES else case
        rows = [r for r in results if r['case'] == case]
        lines += [f'## {case}: {description}', '',
                  f'`{json.dumps(rows[0]["faults"])}`', '',
                  '| platform | run | max | after | tilt | motors stopped | the stack said |',
                  '| --- | --- | --- | --- | --- | --- | --- |']
        for result in rows:
            lines.append('| ' + ' | '.join([result['platform'], label] + _row(result)) + ' |')
            old = before_results.get((case, result['platform']))
            if old is not None:
                lines.append('| ' + ' | '.join([result['platform'], 'before'] + _row(old))
                             + ' |')
        if _plot_case(case, rows, before_results, figures / f'faults_{case}.png', label):
            lines += ['', f'![{case}](figures/faults_{case}.png)']
        lines.append('')
    path = out / 'faults.md'
    path.write_text('\n'.join(lines) + '\n')
    return path


def _plot_case(case, rows, before_results, path: Path, label: str) -> bool:
    """Distance from the setpoint vs flight time per platform, the results (solid, ``label``)
    and before (dashed); False when no flight of the case has a trace."""
    traced = [r for r in rows if r.get('trace')]
    if not traced:
        return False
    figure, axis = plt.subplots(figsize=(8, 3.2))
    grid = np.arange(0.0, FLIGHT_S, TRACE_STEP_S)
    for k, result in enumerate(traced):
        color = f'C{k}'
        trace = np.array([np.nan if v is None else v for v in result['trace']])
        axis.plot(grid, trace, color=color, label=f'{result["platform"]} {label}')
        old = before_results.get((case, result['platform']))
        if old is not None and old.get('trace'):
            axis.plot(grid, [np.nan if v is None else v for v in old['trace']], color=color,
                      linestyle='--', label=f'{result["platform"]} before')
    if any('start' in e for e in traced[0]['faults']):
        axis.axvline(FAULT_START_S, color='grey', linewidth=0.8)
    axis.axvline(LAND_AFTER_S, color='grey', linewidth=0.8, linestyle=':')
    axis.set_yscale('symlog', linthresh=1.0)
    axis.set_ylim(bottom=0.0)
    axis.set_xlabel('flight time, s')
    axis.set_ylabel('distance from setpoint, cm')
    axis.set_title(case)
    axis.legend(fontsize=7, ncol=2)
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='faults.sh', description=__doc__.split('\n')[0])
    parser.add_argument('--workers', type=int, default=multiprocessing.cpu_count(),
                        help='parallel flights (default: one per core)')
    parser.add_argument('--out', type=Path, default=Path('docs'),
                        help='where faults.md, figures/ and faults_before.json are (docs)')
    parser.add_argument('--platforms', default=PLATFORMS, help='paper platforms (default ADF)')
    parser.add_argument('--cases', default=','.join(CASES),
                        help='comma-separated cases (default: all)')
    parser.add_argument('--record-before', action='store_true',
                        help=f'write the raw results to OUT/{BEFORE_FILE} instead of the report')
    parser.add_argument('--results', type=Path, default=None, metavar='FILE.json',
                        help=f'render the report from a results file (as {BEFORE_FILE}) '
                             f'instead of flying')
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    before_path = args.out / BEFORE_FILE
    before = json.loads(before_path.read_text()) if before_path.is_file() else None
    if args.results is not None:
        document = json.loads(args.results.read_text())
        path = write_report(document['results'], args.out, document['wall_s'],
                            document['workers'], before, document['commit'])
        print(f'[faults] wrote {path}', flush=True)
        return 0
    cases = [c for c in args.cases.split(',') if c]
    unknown = [c for c in cases if c not in CASES]
    if unknown or not cases:
        parser.error(f'--cases: unknown {unknown}; known {list(CASES)}')
    if args.workers < 1:
        parser.error(f'--workers must be >= 1, got {args.workers}')
    bad = [p for p in args.platforms if p not in 'ABCDEF']
    if bad or not args.platforms:
        parser.error(f'--platforms: letters of A..F, got {args.platforms!r}')
    commit = git_commit()    # now: the flights run this code, whatever changes meanwhile
    jobs = plan(args.platforms, cases)
    print(f'[faults] {len(jobs)} flights on {args.workers} workers', flush=True)
    started = time.monotonic()
    results = run_all(jobs, args.workers, fly, _progress, tag='faults')
    wall = time.monotonic() - started
    args.out.mkdir(parents=True, exist_ok=True)
    if args.record_before:
        path = args.out / BEFORE_FILE
        document = {'commit': commit, 'date': datetime.date.today().isoformat(),
                    'mission': {'calibration_s': CALIBRATION_S, 'flight_s': FLIGHT_S,
                                'land_after_s': LAND_AFTER_S, 'fault_start_s': FAULT_START_S,
                                'seed': SEED}, 'wall_s': round(wall, 1),
                    'workers': args.workers, 'results': results}
        path.write_text(json.dumps(document, indent=1) + '\n')
    else:
        path = write_report(results, args.out, wall, args.workers, before, commit)
    print(f'[faults] wrote {path}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
