"""The experiment pipeline: short flights through fly(), the campaign's plan, and the report
written from a results table."""

from ufo_sim.core.closed_loop import Mission
from ufo_sim.core.metrics import HOVER_WINDOWS_S
from ufo_sim.core.platform import paper_platform_path
from ufo_sim.core.random_platform import MAX_MODULES, MIN_MODULES
from ufo_sim.campaign import TABLE_NAME, ResultsTable, failure_row, flight_row
from ufo_sim.core.variants import ALGORITHM_NAMES
from ufo_sim.experiments import (MAIN_PROFILE, REGRESSION_PROFILE, Job, fly,
                                 main, plan)


def test_the_report_is_regenerated_from_the_results_table_alone(tmp_path):
    """Two real flights and a failure row in a table file; --report-only writes the report from
    it: the profile's part, the algorithm's row beside the paper's, the failure, the figures."""
    hover = Job('hover', 'A', 1, calibration_s=12.0, flight_s=40.0, profile=REGRESSION_PROFILE)
    result = fly(hover)
    assert result['crashed'] is False, result['crash_reason']
    errors = result['hover_error_cm']['t20_50']
    assert errors is not None and max(errors.values()) < 3.0
    assert result['calibration']['position_rmse_cm'] < 1.0
    assert len(result['trace']) == 3 and len(result['trace'][0]) == len(result['lyapunov'])
    random_job = Job('random', None, 2, 12.0, 25.0, num_modules=6,
                     profile=REGRESSION_PROFILE)
    broken = Job('helix', 'E', 3, 12.0, 70.0, profile=REGRESSION_PROFILE, algorithm='se3')
    table = ResultsTable(tmp_path / TABLE_NAME)
    table.append(flight_row(hover, result))
    table.append(flight_row(random_job, fly(random_job)))
    table.append(failure_row(broken, ValueError('no luck')))
    assert main(['--report-only', '--out', str(tmp_path)]) == 0
    text = (tmp_path / 'experiments.md').read_text()
    assert '## Profile `ideal`' in text and '## Profile `hardware`' not in text
    assert '| A | ufo | 1 | 0 |' in text
    assert "paper's hardware, all 30" in text and '9.8 / 7.0 / 2.5' in text
    assert 'random platforms' in text and '3 flights, 1 of them failed' in text
    assert '| ideal | helix | se3 | E | 3 | ValueError: no luck |' in text
    for name in ('hover_ufo_errors.png', 'hover_ufo_lyapunov.png'):
        assert (tmp_path / 'figures' / f'ideal_{name}').stat().st_size > 0


def test_the_full_plan_hovers_through_every_window_the_report_measures():
    """Every flight of the full plan is its own (no two alike), each hover flight reaches the
    report's last window before its land call, and the random platforms span every module count
    the generator makes; the main profile has ours beside the paper's and SE(3) in every hover,
    helix and circle cell, the regression profile ours in the hover and helix cells; the model
    error cell on A-F for ours with 5 seeds; 100 random platforms under the main profile."""
    jobs = plan(quick=False)
    assert len({job.label for job in jobs}) == len(jobs)
    last_window_end_s = max(end for _, end in HOVER_WINDOWS_S.values())
    for job in jobs:
        if job.kind in ('hover', 'gains', 'ablation'):
            assert paper_platform_path(job.platform).is_file(), job.label
            mission = Mission(calibration_s=job.calibration_s, flight_s=job.flight_s)
            assert mission.land_s - mission.takeoff_s >= last_window_end_s, job.label
    random = [job for job in jobs if job.kind == 'random']
    assert {job.num_modules for job in random} == set(range(MIN_MODULES, MAX_MODULES + 1))
    for kind, algorithms in (('hover', ALGORITHM_NAMES), ('helix', ALGORITHM_NAMES),
                             ('circle', ('ufo', 'se3'))):
        assert {job.algorithm for job in jobs if job.kind == kind
                and job.profile == MAIN_PROFILE} == set(algorithms), kind
        assert {(job.platform, job.seed) for job in jobs if job.kind == kind
                and job.profile == MAIN_PROFILE and job.algorithm == 'ufo'} == {
            (p, s) for p in ('ABCDEF' if kind == 'hover' else 'AE') for s in range(1, 6)}
    assert sum(job.profile == MAIN_PROFILE for job in random) == 100
    assert {job.kind for job in jobs if job.profile != MAIN_PROFILE} >= {'hover', 'helix'}
    assert all(job.algorithm == 'ufo' for job in jobs
               if job.profile != MAIN_PROFILE and job.kind in ('hover', 'helix'))
    model_error = [job for job in jobs if job.kind == 'model_error' and job.algorithm == 'ufo'
                   and job.profile == MAIN_PROFILE]
    assert {(job.platform, job.seed) for job in model_error} == {
        (p, s) for p in 'ABCDEF' for s in range(1, 6)}
    assert {(job.a_hat_error, job.payload_guess_error) for job in model_error} == {(0.2, -0.4)}


def test_the_quick_plan_fills_every_table_of_the_full_one():
    cells = {(job.profile, job.kind, job.algorithm) for job in plan(quick=False)}
    assert {(job.profile, job.kind, job.algorithm) for job in plan(quick=True)} >= cells


def test_a_flight_with_a_fault_file_reports_the_summary_s_fault_fields(tmp_path):
    path = tmp_path / 'faults.yaml'
    path.write_text('faults:\n  - {type: rotor_degradation, start: 8.0, module: 1, '
                    'factor: 0.8}\n')
    result = fly(Job('hover', 'A', 1, calibration_s=12.0, flight_s=20.0,
                     faults_file=str(path)))
    assert result['faults'] == [{'type': 'rotor_degradation', 'start': 8.0, 'module': 1,
                                 'factor': 0.8}]
    assert result['events'][0] == {'t': 0.0, 'kind': 'command', 'message': 'arm: armed'}
    # the 5 s take-off, up to the take-off governor's 2 s later (FlightConfig.takeoff_max_delay_s)
    hover_from = [e['t'] for e in result['events']
                  if e['kind'] == 'mode' and e['message'] == 'takeoff -> hover']
    assert len(hover_from) == 1 and 5.0 <= hover_from[0] <= 7.0
    assert result['motors_stopped_s'] is not None and result['motors_stopped_s'] > 10.0


def test_a_bad_fault_file_stops_the_experiments_before_any_flight(tmp_path, capsys):
    path = tmp_path / 'faults.yaml'
    path.write_text('faults:\n  - {type: payload_change, start: 8.0, mass_factor: -1}\n')
    assert main(['--quick', '--faults', str(path), '--out', str(tmp_path / 'out')]) == 2
    error = capsys.readouterr().err.strip()
    assert error == (f'experiments: --faults {path}: faults[0].mass_factor: must be > 0 and '
                     f'<= 10, got -1')
    assert not (tmp_path / 'out').exists()


def test_bad_model_errors_stop_the_experiments_before_any_flight(tmp_path, capsys):
    for args, expected in ((['--a-hat-error', '1.5'], '--a-hat-error: must be in [0, 0.9], got '
                                                       '1.5'),
                           (['--payload-guess-error', '-1'], '--payload-guess-error: must be in '
                                                             '(-1, 10), got -1')):
        assert main(['--quick', *args, '--out', str(tmp_path / 'out')]) == 2
        assert capsys.readouterr().err.strip() == f'experiments: {expected}'
    assert not (tmp_path / 'out').exists()


def test_a_flight_takes_the_algorithm_and_model_error_of_its_job():
    job = Job('hover', 'A', 1, calibration_s=12.0, flight_s=16.0, algorithm='se3',
              a_hat_error=0.2, payload_guess_error=-0.4)
    result = fly(job)
    assert result['job']['algorithm'] == 'se3' and not result['crashed']
    ours = fly(Job('hover', 'A', 1, calibration_s=12.0, flight_s=16.0))
    calibrated = result['mass_kg']['calibrated']       # the mass the A-hat flown says
    assert abs(calibrated / ours['mass_kg']['calibrated'] - 1.0) > 0.01
    # SE(3) does not adapt: the A-hat flown stays the perturbed calibration
    assert result['mass_kg']['after_flight'] == calibrated
