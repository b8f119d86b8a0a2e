"""summary.json figures: hover windows, crash verdicts, calibration errors."""

import numpy as np
import pytest

from ufo_sim.core.metrics import (airborne_until_s, calibration_errors, convergence_time_s,
                                  crash_verdict, hover_errors_cm, max_error_cm, missing_samples,
                                  resting_height_m, tilt_angles)


def _level(k):
    return np.tile([0.0, 0.0, 0.0, 1.0], (k, 1))


def test_hover_windows_average_the_absolute_error_and_stop_at_landing():
    t = np.arange(0.0, 120.0, 0.02)
    truth = np.column_stack([np.full_like(t, 0.03), -0.01 * np.ones_like(t), 0.8 + 0.0 * t])
    truth[t > 50.0, 0] = -0.01
    sp_t = np.arange(0.0, 120.0, 0.1)
    sp = np.tile([0.0, 0.0, 0.8], (sp_t.size, 1))
    errors = hover_errors_cm(t, truth, sp_t, sp, hover_until_s=110.0)
    assert errors['t20_50'] == pytest.approx({'x': 3.0, 'y': 1.0, 'z': 0.0}, abs=0.05)
    assert errors['t50_110'] == pytest.approx({'x': 1.0, 'y': 1.0, 'z': 0.0}, abs=0.05)
    short = hover_errors_cm(t, truth, sp_t, sp, hover_until_s=20.0)
    assert short['t20_50'] is None and short['t50_110'] is None


def test_max_error_is_the_largest_distance_in_the_window():
    t = np.linspace(0.0, 10.0, 101)
    truth = np.zeros((101, 3))
    truth[50] = [0.3, 0.4, 0.0]
    truth[95] = [3.0, 0.0, 0.0]          # outside the window
    assert max_error_cm(t, truth, t, np.zeros((101, 3)), 2.0, 8.0) == pytest.approx(50.0)
    assert max_error_cm(t, truth, t, np.zeros((101, 3)), 20.0, 30.0) is None


def test_crash_verdicts_name_the_first_violation():
    t = np.linspace(0.0, 30.0, 301)
    flying = np.column_stack([np.zeros(301), np.zeros(301), np.full(301, 0.8)])
    assert not crash_verdict(t, flying, np.zeros(301), 8.0, 25.0, 0.1).crashed
    dropped = flying.copy()
    dropped[150:, 2] = 0.05
    verdict = crash_verdict(t, dropped, np.zeros(301), 8.0, 25.0, 0.1)
    assert verdict.crashed and verdict.reason == 'hit the ground' and verdict.time_s == 15.0
    tilted = np.zeros(301)
    tilted[100:] = np.deg2rad(90.0)
    assert crash_verdict(t, flying, tilted, 8.0, 25.0, 0.1).reason == 'tilted past 75 deg'
    away = flying.copy()
    away[200:, 0] = 2.0
    assert crash_verdict(t, away, np.zeros(301), 8.0, 25.0, 0.1).reason == 'left the arena'


def test_a_tall_platform_back_on_its_legs_hit_the_ground():
    # random platform seed 82 rests with its reference point at 0.13 m: back there at 6 s of a
    # flight that should hover, it is on the ground however tall its legs
    t = np.linspace(-1.0, 30.0, 311)
    track = np.column_stack([np.zeros(311), np.zeros(311), np.full(311, 0.8)])
    track[t <= 0.0, 2] = 0.13
    track[t >= 6.0, 2] = 0.131
    assert resting_height_m(t, track) == pytest.approx(0.13)
    verdict = crash_verdict(t, track, np.zeros(311), 5.0, 25.0, resting_height_m(t, track))
    assert verdict.crashed and verdict.reason == 'hit the ground'
    assert verdict.time_s == pytest.approx(6.0)
    assert not crash_verdict(t, track, np.zeros(311), 5.0, 25.0, 0.1).crashed


def test_the_resting_height_is_the_height_before_the_take_off_command():
    t = np.array([-2.0, -1.0, 0.0, 1.0])
    positions = np.column_stack([np.zeros(4), np.zeros(4), [0.2, 0.1, 0.11, 0.5]])
    assert resting_height_m(t, positions) == pytest.approx(0.1)
    assert resting_height_m(t[2:] + 1.0, positions[2:]) == pytest.approx(0.11)
    with pytest.raises(ValueError):
        resting_height_m(t[:0], positions[:0])


def test_tilt_of_a_quarter_turn_about_x():
    q = np.array([[np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4)]])
    assert tilt_angles(q)[0] == pytest.approx(np.pi / 2)
    assert tilt_angles(_level(3)) == pytest.approx(np.zeros(3))
    with pytest.raises(ValueError):
        tilt_angles(np.zeros((3, 3)))


def test_calibration_errors_in_cm_and_degrees():
    positions = np.array([[0.0, 0.0, 0.0], [0.19, 0.0, 0.0], [-0.19, 0.0, 0.0]])
    shifted = positions + [[0.0, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.0]]
    c, s = np.cos(np.deg2rad(3.0)), np.sin(np.deg2rad(3.0))
    yawed = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    rotations = np.stack([np.eye(3)] * 3)
    estimated = np.stack([np.eye(3), yawed, np.eye(3)])
    errors = calibration_errors(shifted, positions, estimated, rotations)
    assert errors['position_rmse_cm'] == pytest.approx(2.0 / np.sqrt(3.0), abs=1e-3)
    assert errors['rotation_rmse_deg'] == pytest.approx(3.0 / np.sqrt(2.0), abs=1e-3)
    with pytest.raises(ValueError):
        calibration_errors(positions[:2], positions, estimated, rotations)


def test_missing_samples_counts_the_gaps_of_a_fixed_rate_stream():
    period = 1.0 / 150.0
    stamps = np.arange(300) * period + 20.0
    assert missing_samples(stamps, period) == 0
    assert missing_samples(np.concatenate([stamps, stamps[:5]]), period) == 0  # repeats
    assert missing_samples(np.delete(stamps, [10, 11, 200]), period) == 3
    assert missing_samples(np.array([]), period) == 0


def test_missing_samples_rejects_bad_input():
    with pytest.raises(ValueError, match='period_s'):
        missing_samples(np.zeros(3), 0.0)
    with pytest.raises(ValueError, match='stamps_s'):
        missing_samples(np.array([0.0, np.nan]), 0.01)


def test_convergence_is_the_end_of_the_last_window_over_the_threshold():
    t = np.arange(0.0, 60.0, 0.02)
    sp_t, sp = t, np.tile([0.0, 0.0, 0.8], (t.size, 1))
    truth = sp.copy()
    truth[:, 0] += np.where(t < 20.0, 0.05, 0.002)       # 5 cm off until 20 s, then 2 mm
    converged = convergence_time_s(t, truth, sp_t, sp, start_s=5.0, end_s=55.0)
    # the 2 s mean, (5 (22 - t) + 0.2 (t - 20)) / 2 cm, falls under 1.5 cm at t = 21.46 s
    assert converged == pytest.approx(21.46, abs=0.03)
    assert convergence_time_s(t, sp, sp_t, sp, start_s=5.0, end_s=55.0) == 5.0
    truth[t > 54.0, 2] += 0.1                                # diverges at the end: never
    assert convergence_time_s(t, truth, sp_t, sp, start_s=5.0, end_s=55.0) is None
    with pytest.raises(ValueError, match='window_s'):
        convergence_time_s(t, sp, sp_t, sp, start_s=5.0, end_s=5.0)


def test_convergence_from_the_take_off_command_is_a_measurement_not_a_floor():
    from ufo_sim.core.metrics import CONVERGENCE_FROM_S
    t = np.arange(0.0, 60.0, 0.02)
    sp_t, sp = t, np.tile([0.0, 0.0, 0.8], (t.size, 1))
    truth = sp.copy()
    truth[:, 2] += np.where(t < 3.0, -0.04, 0.001)      # 4 cm low in the take-off, then 1 mm
    converged = convergence_time_s(t, truth, sp_t, sp, start_s=CONVERGENCE_FROM_S, end_s=55.0)
    # the 2 s mean, (4 (5 - t) + 0.1 (t - 3)) / 2 cm, falls under 1.5 cm at t = 4.282 s: an
    # 8 s start (the old floor) would have reported 8 s for this flight
    assert converged == pytest.approx(4.282, abs=0.03)
    assert CONVERGENCE_FROM_S == 0.0


def test_stage_errors_are_signed_means_and_absolute_means_per_stage():
    from ufo_sim.core.metrics import helix_stages_s, stage_errors_cm
    stages = helix_stages_s(20.0, 30.0)
    assert stages == {'S1': (0.0, 10.0), 'S2': (10.0, 20.0), 'S3': (20.0, 50.0),
                      'S4': (50.0, 60.0)}
    t = np.arange(0.0, 60.0, 0.02)
    sp = np.tile([0.0, 0.0, 0.8], (t.size, 1))
    truth = sp.copy()
    truth[:, 0] += np.where((t >= 20.0) & (t <= 50.0), -0.02, 0.0)          # 2 cm behind in S3
    truth[:, 1] += np.where(t < 10.0, 0.01 * np.sign(np.sin(t * 7.0)), 0.0)   # +-1 cm in S1
    errors = stage_errors_cm(t, truth, t, sp, stages)
    assert errors['S3']['mean']['x'] == pytest.approx(-2.0, abs=1e-6)
    assert errors['S2']['mean_abs']['x'] < 0.01       # only the shared boundary sample is off
    assert errors['S1']['mean_abs']['y'] == pytest.approx(1.0, abs=0.02)
    assert abs(errors['S1']['mean']['y']) < 0.1
    assert stage_errors_cm(t, truth, t, sp, {'late': (70.0, 80.0)})['late'] is None


def test_a_failsafe_landing_ends_the_airborne_window_and_a_motor_stop_does_not():
    events = [{'t': 3.0, 'kind': 'mode', 'message': 'takeoff -> hover'},
              {'t': 21.0, 'kind': 'failsafe',
               'message': 'mocap stale (1.01 s): failsafe landing by dead reckoning'},
              {'t': 30.0, 'kind': 'failsafe', 'message': 'no /ufo/imu for 0.51 s: no attitude '
                                                         'to land on, motors stopped, disarmed'}]
    assert airborne_until_s(events, 60.0) == 21.0
    assert airborne_until_s(events[2:], 60.0) == 60.0
    assert airborne_until_s([], 60.0) == 60.0
