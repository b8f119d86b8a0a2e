"""The flight summary shared by the demo, the closed loop and the experiments, on tracks whose
figures are known."""

import numpy as np
import pytest
from ufo_control.core.trajectory import HelixPlan

from ufo_sim.core.mission import Mission
from ufo_sim.core.summary import flight_summary

MISSION = Mission(calibration_s=10.0, flight_s=40.0)      # take-off at 12 s, land call at 30 s
HOVER = np.array([0.0, 0.0, 0.8])


def tracks(mission, offset, tilt_from_s=None, drop_from_s=None):
    """Truth (K, 8) and setpoints (L, 4) at 50 Hz: the setpoint HOVER from the take-off, the
    vehicle at HOVER + offset (m) in flight; tilted 80 deg about x from ``tilt_from_s`` and on
    the ground from ``drop_from_s`` (s of flight)."""
    t = np.arange(0.0, mission.end_s + 1e-9, 0.02)
    flight = t - mission.takeoff_s
    positions = np.where((flight >= 0.0)[:, None], HOVER + offset, [0.0, 0.0, 0.05])
    if drop_from_s is not None:
        positions[flight >= drop_from_s, 2] = 0.05
    quaternions = np.tile([0.0, 0.0, 0.0, 1.0], (t.size, 1))
    if tilt_from_s is not None:
        half = np.deg2rad(80.0) / 2.0
        quaternions[flight >= tilt_from_s] = [np.sin(half), 0.0, 0.0, np.cos(half)]
    truth = np.column_stack([t, positions, quaternions])
    flying = flight >= 0.0
    setpoints = np.column_stack([t[flying], np.tile(HOVER, (flying.sum(), 1))])
    return truth, setpoints


def thrusts(mission, stop_at_s, num_rotors=4):
    """Commands (J, 1 + N) every tick: 2.4 N per rotor from the take-off to ``stop_at_s`` s of
    flight, zero otherwise."""
    t = np.arange(0.0, mission.end_s + 1e-9, 1.0 / 150.0)
    flight = t - mission.takeoff_s
    running = (flight >= 0.0) & (flight < stop_at_s)
    return np.column_stack([t, np.where(running[:, None], 2.4, 0.0) * np.ones(num_rotors)])


def test_a_steady_hover_reports_its_offset():
    truth, setpoints = tracks(MISSION, [0.01, -0.005, 0.002])
    events = [(MISSION.takeoff_s, 'command', 'arm: armed')]
    summary = flight_summary(MISSION, truth, setpoints, thrusts(MISSION, 35.0), events,
                             faults=[{'type': 'force', 'start': 8.0}])
    assert summary['crashed'] is False and summary['crash_reason'] is None
    assert summary['crash_time_s'] is None
    # 20-50 s of flight, cut at the land call (30 s); 50-110 s: nothing left
    assert summary['hover_error_cm'] == {'t20_50': {'x': 1.0, 'y': 0.5, 'z': 0.2},
                                         't50_110': None}
    assert summary['max_error_cm'] == pytest.approx(np.linalg.norm([1.0, 0.5, 0.2]), abs=1e-3)
    assert summary['convergence_s'] == 0.0   # within 1.5 cm from the take-off command on
    assert summary['faults'] == [{'type': 'force', 'start': 8.0}]
    assert summary['events'] == [{'t': 0.0, 'kind': 'command', 'message': 'arm: armed'}]
    assert summary['motors_stopped_s'] == pytest.approx(35.0, abs=1.0 / 150.0)
    assert 'stage_error_cm' not in summary


def test_a_tilt_past_75_degrees_is_a_crash_at_its_time():
    truth, setpoints = tracks(MISSION, [0.0, 0.0, 0.0], tilt_from_s=15.0)
    summary = flight_summary(MISSION, truth, setpoints, thrusts(MISSION, 15.5), [])
    assert summary['crashed'] is True and summary['crash_reason'] == 'tilted past 75 deg'
    assert summary['crash_time_s'] == pytest.approx(15.0, abs=0.02)
    assert summary['convergence_s'] is None


def test_a_failsafe_landing_before_the_land_call_is_a_landing_not_a_crash():
    truth, setpoints = tracks(MISSION, [0.0, 0.0, 0.0], drop_from_s=22.0)
    failsafe = [(MISSION.takeoff_s + 20.0, 'failsafe', 'failsafe landing: mocap lost')]
    assert flight_summary(MISSION, truth, setpoints, thrusts(MISSION, 23.0),
                          failsafe)['crashed'] is False
    without = flight_summary(MISSION, truth, setpoints, thrusts(MISSION, 23.0), [])
    assert without['crashed'] is True and without['crash_reason'] == 'hit the ground'


def test_a_helix_mission_reports_its_stages():
    mission = Mission(calibration_s=10.0, flight_s=70.0, helix=HelixPlan())
    truth, setpoints = tracks(mission, [0.02, 0.0, -0.01])
    summary = flight_summary(mission, truth, setpoints, thrusts(mission, 65.0), [])
    assert list(summary['stage_error_cm']) == ['S1', 'S2', 'S3', 'S4']
    assert summary['stage_error_cm']['S3']['mean'] == {'x': 2.0, 'y': 0.0, 'z': -1.0}


def test_a_run_that_never_took_off_has_no_figures_but_a_verdict():
    truth, setpoints = tracks(MISSION, [0.0, 0.0, 0.0])
    before = truth[:, 0] < MISSION.takeoff_s
    summary = flight_summary(MISSION, truth[before], np.zeros((0, 4)), np.zeros((0, 1)), [])
    assert summary['crashed'] is False
    assert summary['hover_error_cm'] == {'t20_50': None, 't50_110': None}
    assert summary['max_error_cm'] is None and summary['convergence_s'] is None
    assert summary['motors_stopped_s'] is None
