"""The experiment pipeline: one short flight through fly() and the report it feeds."""

from ufo_sim.core.closed_loop import Mission
from ufo_sim.core.metrics import HOVER_WINDOWS_S
from ufo_sim.core.platform import paper_platform_path
from ufo_sim.core.random_platform import MAX_MODULES, MIN_MODULES
from ufo_sim.experiment_report import write_report
from ufo_sim.experiments import Job, fly, main, plan


def test_a_short_hover_flight_reports_its_figures(tmp_path):
    result = fly(Job('hover', 'A', 1, calibration_s=12.0, flight_s=40.0))
    assert result['crashed'] is False, result['crash_reason']
    errors = result['hover_error_cm']['t20_50']
    assert errors is not None and max(errors.values()) < 3.0
    assert result['calibration']['position_rmse_cm'] < 1.0
    assert len(result['trace']) == 3 and len(result['trace'][0]) == len(result['lyapunov'])
    random_result = fly(Job('random', None, 2, 12.0, 25.0, num_modules=6))
    path = write_report([result, random_result], tmp_path, wall_s=12.0, workers=1, quick=True)
    text = path.read_text()
    assert '| A | 1 | 0 |' in text
    assert 'paper, all 30' in text and '9.8 / 7.0 / 2.5' in text
    assert 'random platforms' in text
    for name in ('hover_errors.png', 'hover_lyapunov.png'):
        assert (tmp_path / 'figures' / name).stat().st_size > 0


def test_the_full_plan_hovers_through_every_window_the_report_measures():
    """Every flight of the full plan is its own (no two alike), each hover flight reaches the
    report's last window before its land call, and the random platforms span every module count
    the generator makes."""
    jobs = plan(quick=False)
    assert len({job.label for job in jobs}) == len(jobs)
    last_window_end_s = max(end for _, end in HOVER_WINDOWS_S.values())
    for job in jobs:
        if job.kind in ('hover', 'paper', 'ablation'):
            assert paper_platform_path(job.platform).is_file(), job.label
            mission = Mission(calibration_s=job.calibration_s, flight_s=job.flight_s)
            assert mission.land_s - mission.takeoff_s >= last_window_end_s, job.label
    random = [job for job in jobs if job.kind == 'random']
    assert {job.num_modules for job in random} == set(range(MIN_MODULES, MAX_MODULES + 1))


def test_a_flight_with_a_fault_file_reports_the_summary_s_fault_fields(tmp_path):
    path = tmp_path / 'faults.yaml'
    path.write_text('faults:\n  - {type: rotor_degradation, start: 8.0, module: 1, '
                    'factor: 0.8}\n')
    result = fly(Job('hover', 'A', 1, calibration_s=12.0, flight_s=20.0,
                     faults_file=str(path)))
    assert result['faults'] == [{'type': 'rotor_degradation', 'start': 8.0, 'module': 1,
                                 'factor': 0.8}]
    assert result['events'][0] == {'t': 0.0, 'kind': 'command', 'message': 'arm: armed'}
    assert {'t': 5.0, 'kind': 'mode', 'message': 'takeoff -> hover'} in result['events']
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
