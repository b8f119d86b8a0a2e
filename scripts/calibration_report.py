#!/usr/bin/env python3
"""Regenerate docs/calibration.md: calibration accuracy under real IMU errors, ours vs the paper.

    . scripts/env.sh && python scripts/calibration_report.py [--recordings 5] [--random 10]
        [--seconds 90] [--jobs 2] [--output docs/calibration.md]

For each of the paper's platforms A-F, ``--recordings`` seeded hand calibrations are made with
the ROS-free sim core (SimulationEngine's calibration phase: the hand motion, the module IMUs
with the error model below), aligned into sets by the aggregator's core (ImuAligner, through
ufo_estimation.core.recording) and solved by solve_calibration twice: with our extensions and
with the paper's plain equations. The same is done for ``--random`` random platforms of
ufo_sim.core.random_platform (4-8 propelling modules at different heights). Progress goes to
stderr; the Markdown report to ``--output``. About 10 s of CPU per recording (the engine's 90 s
of hand motion dominate).
"""

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import yaml
from ament_index_python.packages import get_package_share_directory
from threadpoolctl import threadpool_limits
from ufo_estimation.core.calibration import MAX_FIT_RATIO, CalibrationOptions, solve_calibration
from ufo_common.core.constants import STANDARD_GRAVITY
from ufo_common.core.modules import load_modules
from ufo_estimation.core.recording import ModuleStream, align_streams
from ufo_sim.core.engine import PHASE_CALIBRATION, SimConfig, SimulationEngine
from ufo_sim.core.metrics import calibration_errors
from ufo_sim.core.platform import build_model, load_platform, paper_platform_path
from ufo_sim.core.random_platform import MAX_MODULES, MIN_MODULES, random_platform
from ufo_sim.core.sensors import ImuErrorConfig

ROOT = Path(__file__).resolve().parents[1]
TABLES = ROOT.parent / 'shared' / 'paper' / 'tables.yaml'
PLATFORMS = ('A', 'B', 'C', 'D', 'E', 'F')
# What real MPU9250-class modules read by a Raspberry Pi do, per IMU: the datasheet white noise,
# biases up to about 0.5 m/s^2 and 1 deg/s, 1-2 % scale factors, a constant read delay of a few
# ms, jitter of the sampled instant, a sampling phase of its own and noise on the stamps.
HARDWARE_ERRORS = ImuErrorConfig(
    gyro_noise_density=float(np.radians(0.01)),   # rad/s/sqrt(Hz)
    accel_noise_density=300e-6 * STANDARD_GRAVITY,  # m/s^2/sqrt(Hz)
    gyro_bias_sigma=float(np.radians(1.0)),       # rad/s
    accel_bias_sigma=0.25,                        # m/s^2 (2 sigma = 0.5)
    scale_factor_sigma=0.015,                     # fraction
    read_delay_max_s=0.005,
    time_jitter_sigma_s=0.0003,
    sample_phase_max_s=0.005,
    stamp_jitter_sigma_s=0.0005)
# Each extension added in turn, for the ablation table.
MODELS = {
    'paper': CalibrationOptions.paper(),
    '+ biases': CalibrationOptions.paper(estimate_biases=True),
    '+ biases, scale factors': CalibrationOptions(estimate_time_offsets=False,
                                                  estimate_rate_scale=False),
    '+ time offsets': CalibrationOptions(estimate_rate_scale=False),
    'ours (+ rate scale)': CalibrationOptions(),
}


def record(model, seed: int, seconds: float):
    """The module IMU streams of one hand calibration in the sim (calibration phase only)."""
    config = SimConfig(calibration_seconds=seconds, calibration_still_seconds=3.0,
                       imu_errors=HARDWARE_ERRORS)
    samples = []
    with SimulationEngine(model, config, np.random.default_rng(seed)) as engine:
        samples.extend(engine.start().module_imu)
        idle = np.zeros(model.num_rotors)
        while engine.phase == PHASE_CALIBRATION:
            tick = engine.advance(idle)
            if tick.phase == PHASE_CALIBRATION:
                samples.extend(tick.module_imu)
    streams = []
    for module in range(model.num_rotors + 1):
        own = [s for s in samples if s.module_id == module]
        streams.append(ModuleStream(f'/ufo/module_{module}/imu',
                                    np.array([s.stamp_s for s in own]),
                                    np.array([s.gyro for s in own]),
                                    np.array([s.accel for s in own])))
    return streams


def paper_metrics(estimated: np.ndarray, truth: np.ndarray):
    """The paper's two figures of r_i^gc over the propelling modules 1..N (the control module
    sits at the GC, where a direction means nothing): RMS error of the magnitude |r_i| (cm) and
    RMS error of its direction about the z axis (azimuth, deg)."""
    a, b = estimated[1:], truth[1:]
    magnitude = np.linalg.norm(a, axis=1) - np.linalg.norm(b, axis=1)
    azimuth = np.angle(np.exp(1j * (np.arctan2(a[:, 1], a[:, 0])
                                    - np.arctan2(b[:, 1], b[:, 0]))))
    return (float(100.0 * np.sqrt(np.mean(magnitude ** 2))),
            float(np.degrees(np.sqrt(np.mean(azimuth ** 2)))))


def evaluate(job):
    """One recording solved by every model: {model: (position cm, rotation deg, |r| cm,
    azimuth of r deg, worst residual / noise floor)}."""
    label, platform_source, seed, seconds = job
    modules = load_modules(Path(get_package_share_directory('ufo_bringup')) / 'config'
                           / 'modules_paper.yaml')
    model = build_model(load_platform(platform_source), modules)
    start = time.perf_counter()
    recording = align_streams(record(model, seed, seconds))
    results = {}
    for name, options in MODELS.items():
        with threadpool_limits(limits=1, user_api='blas'):     # as calibrate_bag runs it
            solved = solve_calibration(recording, modules, model.spins, options)
        errors = calibration_errors(solved.positions, model.imu_positions_body,
                                    solved.rotations, model.imu_rotations)
        results[name] = (errors['position_rmse_cm'], errors['rotation_rmse_deg'],
                         *paper_metrics(solved.positions, model.imu_positions_body),
                         float(solved.fit_ratios.max()))
    return label, model.num_rotors, seed, results, time.perf_counter() - start


def _mean_std(values, digits: int) -> str:
    values = np.asarray(values)
    return f'{values.mean():.{digits}f} +- {values.std():.{digits}f}'


def render(rows: dict, random_rows: list, tables: dict, args, elapsed_s: float) -> str:
    """The Markdown report. rows: platform -> [(N, results)]; random_rows: [(N, results,
    label)]; results: model -> (position cm, rotation deg, |r| cm, azimuth of r deg, worst
    residual / noise floor)."""
    ours, paper = 'ours (+ rate scale)', 'paper'
    e = HARDWARE_ERRORS
    lines = [
        '# Calibration accuracy under real IMU errors',
        '',
        '<!-- Generated by scripts/calibration_report.py; do not edit. -->',
        '',
        f'Regenerate: `. scripts/env.sh && python scripts/calibration_report.py` '
        f'({args.recordings} recordings per platform, {args.random} random platforms, '
        f'{args.seconds:.0f} s each; {elapsed_s / 60.0:.1f} min on this machine).',
        '',
        'Each recording is a hand calibration made by the ROS-free sim core '
        '(`SimulationEngine`, calibration phase: 3 s still, then smooth random rotations about '
        'all three axes and a few cm of translation, ending at rest), aligned into sets by the '
        "aggregator's core (`ImuAligner`) and solved by `solve_calibration` (the calibration "
        "node's and `calibrate_bag`'s core) with our model and with the paper's plain "
        'equations (`CalibrationOptions.paper()`). Seeds 1..N per platform.',
        '',
        '## IMU errors (per module IMU, `ufo_sim.core.sensors.ImuErrorConfig`)',
        '',
        '| error | value |',
        '| --- | --- |',
        f'| white noise | gyro {np.degrees(e.gyro_noise_density):.3f} deg/s/sqrt(Hz), accel '
        f'{e.accel_noise_density / STANDARD_GRAVITY * 1e6:.0f} ug/sqrt(Hz) (MPU9250 datasheet) |',
        f'| bias, 1 sigma per axis | gyro {np.degrees(e.gyro_bias_sigma):.1f} deg/s, accel '
        f'{e.accel_bias_sigma} m/s^2 (so up to about 0.5 m/s^2) |',
        f'| scale factor, 1 sigma per axis | {100 * e.scale_factor_sigma:.1f} % (gyro and accel) |',
        f'| read delay, constant per IMU | uniform 0-{1e3 * e.read_delay_max_s:.0f} ms |',
        f'| jitter of the sampled instant | {1e3 * e.time_jitter_sigma_s:.1f} ms RMS |',
        f'| sampling phase per IMU (samples at different times) | uniform '
        f'0-{1e3 * e.sample_phase_max_s:.0f} ms |',
        f'| noise on the stamps | {1e3 * e.stamp_jitter_sigma_s:.1f} ms RMS (clipped at 3 '
        f'sigma) |',
        '',
        '## Platforms A-F (mean +- std over the recordings)',
        '',
        'Position: RMS over all N+1 IMUs of the length of the position error vector (cm). '
        'Rotation: RMS over the propelling modules of the angle of the rotation error (deg). '
        "|r| and azimuth: the paper's own figures (its Fig. of the IMU location estimates: "
        'RMSE of the magnitude of r_i^gc, and of its orientation measured about the z axis), '
        'here over the propelling modules (the control module sits at the GC, where a '
        'direction means nothing). Paper hardware: its figures for the six prototypes '
        '(tables.yaml `imu_location_rmse`, 5 trials each); the paper calls the first both the '
        "RMSE of the magnitude of r and of the modules' locations, so compare it with either "
        'of our two columns. Fit: the worst module\'s accelerometer residual of eqn.imualgorithm '
        'over its noise floor (`CalibrationResult.fit_ratios`; `check_fit` refuses above '
        f'{MAX_FIT_RATIO:g}).',
        '',
        '| platform | N | ours: position (cm) | ours: rotation (deg) | ours: \\|r\\| (cm) | '
        "ours: azimuth (deg) | ours: fit | paper's equations: position (cm) | paper's "
        "equations: rotation (deg) | paper's equations: \\|r\\| (cm) | paper's equations: "
        "azimuth (deg) | paper's equations: fit | paper hardware: location (cm) | paper "
        'hardware: azimuth (deg) |',
        '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |',
    ]
    for name in PLATFORMS:
        results = rows[name]
        paper_hw = tables['imu_location_rmse'][name]
        cells = [name, str(results[0][0])]
        for model in (ours, paper):
            cells += [_mean_std([r[1][model][0] for r in results], 3),
                      _mean_std([r[1][model][1] for r in results], 3),
                      _mean_std([r[1][model][2] for r in results], 3),
                      _mean_std([r[1][model][3] for r in results], 2),
                      _mean_std([r[1][model][4] for r in results], 2)]
        cells += [f"{paper_hw['distance_cm']}", f"{paper_hw['angle_deg']}"]
        lines.append('| ' + ' | '.join(cells) + ' |')
    every = [r for name in PLATFORMS for r in rows[name]] + random_rows
    lines += [
        '',
        '## What each extension buys (all recordings above and below)',
        '',
        '| model | position RMSE (cm): mean | worst | rotation RMSE (deg): mean | worst | '
        'fit (residual / floor): worst |',
        '| --- | --- | --- | --- | --- | --- |',
    ]
    for model in MODELS:
        positions = np.array([r[1][model][0] for r in every])
        rotations = np.array([r[1][model][1] for r in every])
        fits = np.array([r[1][model][4] for r in every])
        lines.append(f'| {model} | {positions.mean():.3f} | {positions.max():.3f} | '
                     f'{rotations.mean():.3f} | {rotations.max():.3f} | {fits.max():.2f} |')
    if random_rows:
        lines += [
            '',
            f'## Random platforms ({len(random_rows)}, `ufo_sim.core.random_platform`: 4-8 '
            'propelling modules on the rim of a box or cylinder payload, each at its own height '
            '(+-4 cm) and angle, yaw within 35 deg of outwards, CM off the GC, payloads of '
            '0.05-1.5 kg)',
            '',
            '| platform | N | ours: position (cm) | ours: rotation (deg) | ours: fit | paper\'s '
            'equations: position (cm) | paper\'s equations: rotation (deg) |',
            '| --- | --- | --- | --- | --- | --- | --- |',
        ]
        for num_rotors, results, label in random_rows:
            lines.append(f'| {label} | {num_rotors} | {results[ours][0]:.3f} | '
                         f'{results[ours][1]:.3f} | {results[ours][4]:.2f} | '
                         f'{results[paper][0]:.3f} | {results[paper][1]:.3f} |')
        worst = max(r[1][ours][0] for r in random_rows)
        worst_rotation = max(r[1][ours][1] for r in random_rows)
        lines += ['', f'Worst random platform: {worst:.3f} cm position RMSE, '
                      f'{worst_rotation:.3f} deg rotation RMSE (goal: 1.0 cm and 1 deg).']
    lines += ['', MODEL_NOTES]
    return '\n'.join(lines) + '\n'


MODEL_NOTES = '''## The model (ufo_estimation/core/calibration/)

The paper's Section IV solves eqn.modulerationmatrix (R_i w_i = w_0) and eqn.imualgorithm
(W(t) r_i = R_i a_i - mean_j R_j a_j, W = w_bar x w_bar x + w_bar_dot x) on 4 Hz low-passed
data. On top of that, `solve_calibration` models what real IMUs do (the code is one module per
step: `preprocessing.py` for gaps, resampling and filters, `estimators.py` for the paper's two
equations with their bias columns, `extensions.py` for time offsets, scale factors and the
rate scale, `geometry.py` for mass, inertia and A, `checks.py` and `fit.py` for the checks
below, `solve.py` for their order; the input is one `Recording`, `recording.py`; A and the
parallel-axis theorem are `ufo_common.core.rigid_body`'s, shared with the sim):

- **Time.** Each module is resampled onto the set grid by its own sample stamps (an aggregated
  set holds samples up to half a tick apart), shifted by its time offset to module 0, estimated
  from the gyros as one least-squares problem per module (w_0(t) = L_i w_i(t) + c_i +
  tau_i w_0'(t), two linearised rounds). A cross-correlation of the rate magnitudes, tried
  first, was thrown off by up to 1 ms by bias and scale differences.
- **Gyro biases** enter eqn.modulerationmatrix as a constant column; the least-squares matrix
  L_i takes up relative gyro scale errors, and its polar factor (the SO(3) projection) is the
  rotation to second order in the scale errors.
- **The averaged rate's scale.** w_bar = mean_i R_i w_i carries the modules' mean gyro scale
  error G (symmetric, body axes), which no gyro-to-gyro comparison sees; W's two terms scale
  differently with it (w x w x twice, w_dot x once), so eqn.imualgorithm does. Its six
  elements join the joint least squares below through the derivative of W r_i (one
  Gauss-Newton step; the estimate matched the drawn G to 1e-4 in a synthetic check).
- **Accelerometer biases and scale factors** enter eqn.imualgorithm per module: a reading is
  (I + diag(e_i)) a_true + b_i, so y_i = W r_i + d_i + R_i diag(a_i) e_i + f(t), with f(t) the
  specific force at the GC removed by subtracting the mean over modules. The e_i then couple all
  modules: one joint least squares of 9 (N+1) unknowns from sums of products (no large design
  matrix). A common isotropic scale error of all accelerometers is indistinguishable from a
  scaled geometry; it is fixed at zero, and the e_i carry a prior of `scale_factor_sigma` (2 %).
- **Filtering and differentiation.** The regressor W is built from the unfiltered averaged
  rates and then passes the same zero-phase Butterworth (4 Hz, the paper's) as the
  accelerometers, so both sides of eqn.imualgorithm see one linear filter; w_bar_dot by
  fourth-order central differences; one cutoff period trimmed at both ends of each segment.
  On one recording of platform C, cut-offs of 2 and 8 Hz gave the same errors to 0.01 mm:
  with these errors the noise is not the limit.

What is left is mostly the accelerometers' common isotropic scale error (about
sigma / sqrt(3 (N+1))), which no relative measurement can see and which scales the geometry:
up to about 1 mm with 2 % scale factors. Without scale-factor errors the positions come out to
about 0.1 mm (noise 0.07 mm, biases 0.05 mm, timing 0.03 mm on one recording of platform C).

## What is checked before and after the solve

- **Each module's IMU** (before the solve, named by its index as in /ufo/module_<i>/imu, 0 =
  control module): non-finite readings or stamps (a NaN or missing IMU), readings beyond any
  IMU's range, a gyro or accelerometer reading exactly zero or one constant value throughout
  while the other modules' do not (dead or stuck), a gyro that stays still while the others
  turn, an accelerometer whose mean magnitude is far from the others'. A dead control module is
  named as such, not taken for too little rotation; a least squares that is still singular is
  a named error, never a LinAlgError.
- **The fit.** For each module, the RMS residual of eqn.imualgorithm (m/s^2, after the 4 Hz
  low-pass) is compared with its noise floor: the residual that the accelerometers' white noise
  alone leaves, from the data (each accelerometer's noise from its third differences, through
  the low-pass's noise gain and the subtraction of the module mean; at least 0.002 m/s^2 per
  sample). From the data, because the node and `calibrate_bag` do not know the IMUs, and the
  estimate takes in every white error of the readings. Good recordings give ratios of 1.0-1.7
  (the tables above; the tests' synthetic recordings 0.9-1.6); `check_fit` refuses above
  `MAX_FIT_RATIO`, naming the worst module (`calibrate_bag --accept-poor-fit` and the node's
  `accept_poor_fit` write it anyway, with a warning). In the tests, recordings the model does
  not fit gave: lever-arm terms in the wrong frame 160 x, an accelerometer axis map turned
  90 deg 740 x, two accelerometers swapped 250 x, a module rocking 1.5 deg at 2 Hz on its mount
  27 x. The paper's equations (no biases) do not fit IMUs with biases of 0.25 m/s^2: 30-100 x.
  The gyro residual of eqn.modulerationmatrix (rad/s) is reported but not judged: gyro scale
  errors and delays, not noise, set it.
'''


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--recordings', type=int, default=5, help='recordings per platform')
    parser.add_argument('--random', type=int, default=10, help='random platforms')
    parser.add_argument('--seconds', type=float, default=90.0,
                        help='hand motion per recording, s (the paper: 90)')
    parser.add_argument('--jobs', type=int, default=2, help='worker processes')
    parser.add_argument('--output', type=Path, default=ROOT / 'docs' / 'calibration.md')
    args = parser.parse_args()
    if args.recordings < 1 or args.random < 0 or args.jobs < 1 or args.seconds <= 10.0:
        parser.error('--recordings and --jobs must be at least 1, --random at least 0 and '
                     '--seconds more than 10')
    tables = yaml.safe_load(TABLES.read_text())
    jobs = [(name, str(paper_platform_path(name)), seed, args.seconds)
            for name in PLATFORMS for seed in range(1, args.recordings + 1)]
    modules = load_modules(Path(get_package_share_directory('ufo_bringup')) / 'config'
                           / 'modules_paper.yaml')
    rng = np.random.default_rng(2026)
    for k in range(args.random):
        num_modules = int(rng.integers(MIN_MODULES, MAX_MODULES + 1))
        jobs.append((f'R{k + 1}', random_platform(rng, num_modules, modules, name=f'R{k + 1}'),
                     100 + k, args.seconds))
    rows = {name: [] for name in PLATFORMS}
    random_rows = []
    start = time.perf_counter()
    ours = 'ours (+ rate scale)'
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for done, (label, num_rotors, seed, results, seconds) in enumerate(
                pool.map(evaluate, jobs), start=1):
            if label in rows:
                rows[label].append((num_rotors, results))
            else:
                random_rows.append((num_rotors, results, label))
            elapsed = time.perf_counter() - start
            eta = elapsed / done * (len(jobs) - done)
            print(f'[{done}/{len(jobs)}] {label} seed {seed} (N = {num_rotors}): ours '
                  f'{results[ours][0]:.3f} cm / {results[ours][1]:.3f} deg, paper '
                  f'{results["paper"][0]:.3f} cm; {seconds:.0f} s; elapsed {elapsed:.0f} s, '
                  f'ETA {eta:.0f} s', file=sys.stderr, flush=True)
    text = render(rows, random_rows, tables, args, time.perf_counter() - start)
    args.output.write_text(text)
    print(f'wrote {args.output}', file=sys.stderr)


if __name__ == '__main__':
    main()
