"""Upsets in the ROS-free closed loop with the default configuration: a dead rotor flips the
quadrotor A in the hover, a vehicle pinned on the ground and pushed along it, a take-off that tips
over; each time the motors stop within 1 s of the upset (tilt beyond 60 deg or ground contact,
from the sim's ground truth); a take-off that cannot hold its attitude is stopped near the
ground; an outlier burst in the hover stops nothing; the failsafe landing by dead reckoning
sets D down level and, under the hardware profile, F's motors stop on the ground. Short
missions: a few seconds each."""

from pathlib import Path

import numpy as np
import pytest
from ufo_control.core.flight import FlightConfig
from ufo_common.core.modules import load_modules
from ufo_common.core.yaml_files import load_node_parameters

from ufo_sim.core.closed_loop import Mission, fly_mission
from ufo_sim.core.engine import sim_config_from_parameters
from ufo_sim.core.faults import load_faults
from ufo_sim.core.metrics import tilt_angles
from ufo_sim.core.platform import build_model, load_platform, paper_platform_path

SRC = Path(__file__).resolve().parents[2]
MODULES = load_modules(SRC / 'ufo_bringup' / 'config' / 'modules_paper.yaml')
MODEL = build_model(load_platform(paper_platform_path('A')), MODULES)
# the take-off takes 5 s; hovering from 7 s, the land call at 9 s
MISSION = Mission(calibration_s=12.0, flight_s=10.0, landing_reserve_s=1.0)
FAULT_START_S = 7.0
UPSET_TILT_RAD = np.radians(60.0)
GROUND_M = 0.05         # truth within this of its take-off height: on the ground


def fly(*entries, end_after_crash_s=None, model=MODEL, mission=MISSION, seed=2, flight=None,
        profile='ideal'):
    sim = sim_config_from_parameters({**load_node_parameters(
        SRC / 'ufo_bringup' / 'config' / 'sim.yaml', 'sim'), 'profile': profile})
    flight = flight or FlightConfig.from_parameters(load_node_parameters(
        SRC / 'ufo_bringup' / 'config' / 'controller.yaml', 'controller'))
    return fly_mission(model, MODULES, mission, np.random.default_rng(seed), sim, flight,
                       faults=load_faults({'faults': list(entries)}, model.num_rotors),
                       end_after_crash_s=end_after_crash_s)


def fly_without_takeoff_check(*entries):
    flight = FlightConfig.from_parameters({**load_node_parameters(
        SRC / 'ufo_bringup' / 'config' / 'controller.yaml', 'controller'),
        'supervisor.takeoff_check': False})
    return fly(*entries, flight=flight)


def upset_s(run, after_s, contact=True):
    """Flight time, s, of the first truth sample after after_s tilted beyond 60 deg or, with
    contact, on the ground (None: neither)."""
    t = run.truth[:, 0] - run.takeoff_s
    height = run.truth[:, 3] - run.truth[np.searchsorted(t, 0.0), 3]
    upset = (t > after_s) & ((tilt_angles(run.truth[:, 4:8]) > UPSET_TILT_RAD)
                             | (contact & (height < GROUND_M)))
    return float(t[upset][0]) if upset.any() else None


def crash_events(run):
    return [e for e in run.summary()['events'] if e['kind'] == 'crash']


@pytest.mark.parametrize('fault, rule', [
    ({'type': 'rotor_degradation', 'start': FAULT_START_S, 'module': 1, 'factor': 0.0},
     'upset: tilted'),
    # pinned (40 N down beats full throttle) and pushed along x: mocap rejected, filter reset;
    # the on-the-ground rule stops it (raw mocap, or the estimate: the allocation gives way in
    # the collective before the attitude, so it stays level), or the tilt when the horizontal
    # observer's fight against the push tips it over first
    ({'type': 'force', 'start': FAULT_START_S, 'duration': 3.0, 'force': [6.0, 0.0, -40.0]},
     ('crash: on the ground', 'upset: tilted')),
])
def test_an_upset_in_the_hover_stops_the_motors_within_a_second(fault, rule):
    run = fly(fault)
    upset = upset_s(run, FAULT_START_S)
    stopped = run.summary()['motors_stopped_s']
    assert upset is not None and stopped is not None
    assert upset < stopped <= upset + 1.0
    crashes = crash_events(run)
    assert len(crashes) == 1 and crashes[0]['message'].startswith(rule)
    assert not run.thrust[run.thrust[:, 0] >= run.takeoff_s + stopped - 1e-9, 1:].any()


def test_a_take_off_with_a_dead_rotor_stops_the_motors_on_the_ground():
    # module 1 dead from the start: it cannot lift, and the rotors that are left saturate while
    # it tilts on its skids (19 deg): the take-off check stops the motors at 3.6 s, before the
    # on-the-ground rule would at the take-off's end (its 5 s and the governor's 2 s; at 30 %
    # it lifts: the test below)
    run = fly({'type': 'rotor_degradation', 'start': 0.0, 'module': 1, 'factor': 0.0})
    assert upset_s(run, 0.0, contact=False) is None          # never tipped
    stopped = run.summary()['motors_stopped_s']
    assert stopped is not None and stopped <= 5.0
    crashes = crash_events(run)
    assert len(crashes) == 1 and crashes[0]['message'].startswith('take-off: attitude not held')
    assert not run.thrust[run.thrust[:, 0] >= run.takeoff_s + stopped - 1e-9, 1:].any()
    # without the take-off check it is stopped later, within the take-off, by the on-the-ground
    # rule or, once it has rolled over on its skids, by the upset rule
    without = fly_without_takeoff_check({'type': 'rotor_degradation', 'start': 0.0, 'module': 1,
                                         'factor': 0.0})
    stopped = without.summary()['motors_stopped_s']
    assert stopped is not None and stopped <= 8.0
    crashes = crash_events(without)
    assert len(crashes) == 1 and crashes[0]['message'].startswith(
        ('crash: on the ground', 'upset: tilted'))


def test_a_take_off_that_cannot_hold_its_attitude_is_stopped_near_the_ground():
    # module 1 at 30 % from the take-off command: the attitude-first allocation keeps roll and
    # pitch (it believes the rotor's full thrust) and gives yaw away; A lifted to 0.8 m and
    # flipped there. The take-off check (attitude error beyond 15 deg with the rotors saturated
    # for 0.3 s of 1 s) stops it near the ground, before it tips
    run = fly({'type': 'rotor_degradation', 'start': 0.0, 'module': 1, 'factor': 0.3})
    summary = run.summary()
    stopped = summary['motors_stopped_s']
    crashes = crash_events(run)
    assert len(crashes) == 1 and crashes[0]['message'].startswith('take-off: attitude not held')
    assert stopped is not None and stopped <= 5.0
    assert upset_s(run, 0.0, contact=False) is None or upset_s(run, 0.0, contact=False) > stopped
    t = run.truth[:, 0] - run.takeoff_s
    height = run.truth[:, 3] - run.truth[np.searchsorted(t, 0.0), 3]
    flown = (t >= 0.0) & (t <= stopped)
    assert height[flown].max() < 0.15                      # never left the ground's vicinity
    assert not run.thrust[run.thrust[:, 0] >= run.takeoff_s + stopped - 1e-9, 1:].any()


def test_an_outlier_burst_in_the_hover_cuts_nothing():
    """0.5 m mocap outliers at 10 Hz for 1 s: rejected by the gate, and no crash rule
    fires on the raw samples at hover height."""
    run = fly({'type': 'mocap_outlier', 'start': FAULT_START_S, 'duration': 1.0, 'rate': 10.0,
               'offset': [0.5, 0.0, 0.0]})
    summary = run.summary()
    assert any(e['kind'] == 'rejection' for e in summary['events'])
    assert not crash_events(run)
    assert summary['motors_stopped_s'] is None


def test_the_failsafe_landing_by_dead_reckoning_sets_d_down_level():
    # mocap frozen from 7 s: the failsafe lands by dead reckoning from 8 s. At touchdown the
    # estimate, blind to the ground, climbed away from the setpoint, the collective gave way and
    # the roll and pitch integrals wound up on the ground's reaction: D tipped 29 deg on its
    # skids (seed 1). From the failsafe on, a saturated step holds every row's integral: 4 deg
    platform_d = build_model(load_platform(paper_platform_path('D')), MODULES)
    run = fly({'type': 'mocap_freeze', 'start': FAULT_START_S}, model=platform_d, seed=1,
              mission=Mission(calibration_s=12.0, flight_s=16.0, landing_reserve_s=1.0))
    events = run.summary()['events']
    assert [e['kind'] for e in events if e['kind'] in ('failsafe', 'crash')] == ['failsafe']
    t = run.truth[:, 0] - run.takeoff_s
    assert np.degrees(tilt_angles(run.truth[t >= FAULT_START_S, 4:8])).max() < 10.0
    # On the ground the estimate climbs on (blind to the ground), so only the ground contact
    # (thrust cut, specific force g) can tell it landed: the motors stop 1.8 s after the
    # touchdown (seed 1), long before the failsafe's timer (the segment's end + 4 s).
    height = run.truth[:, 3] - run.truth[np.searchsorted(t, 0.0), 3]
    touchdown = float(t[(t > FAULT_START_S + 1.0) & (height < 0.005)][0])
    stopped = run.summary()['motors_stopped_s']
    assert stopped is not None and touchdown < stopped < touchdown + 2.0
    assert any('the ground carries it' in e['message'] for e in events)


def test_the_failsafe_landing_under_vibration_stops_the_motors_on_the_ground():
    # the hardware profile, mocap lost from 7 s on F (seed 1): its dead-reckoned height reached
    # the landing's end with F 32 cm up, and the estimate alone stopped the motors there. The
    # setpoint now sinks on until the ground carries F (thrust cut, the accelerometer reads g)
    platform_f = build_model(load_platform(paper_platform_path('F')), MODULES)
    run = fly({'type': 'mocap_dropout', 'start': FAULT_START_S}, model=platform_f, seed=1,
              mission=Mission(calibration_s=12.0, flight_s=16.0, landing_reserve_s=1.0),
              profile='hardware')
    events = run.summary()['events']
    assert [e['kind'] for e in events if e['kind'] in ('failsafe', 'crash')] == ['failsafe']
    assert any('the ground carries it' in e['message'] for e in events)
    t = run.truth[:, 0] - run.takeoff_s
    height = run.truth[:, 3] - run.truth[np.searchsorted(t, 0.0), 3]
    stopped = run.summary()['motors_stopped_s']
    assert stopped is not None and height[np.searchsorted(t, stopped)] < 0.03
    assert np.degrees(tilt_angles(run.truth[t >= FAULT_START_S, 4:8])).max() < 10.0


def test_a_crashed_flight_ends_early_with_the_verdict_of_the_whole_flight():
    dead_rotor = {'type': 'rotor_degradation', 'start': FAULT_START_S, 'module': 1,
                  'factor': 0.0}
    whole, cut = fly(dead_rotor), fly(dead_rotor, end_after_crash_s=0.5)
    verdict = whole.summary()
    assert verdict['crashed'] and whole.ended_after_crash_s is None
    assert {key: cut.summary()[key] for key in ('crashed', 'crash_reason', 'crash_time_s')} == {
        key: verdict[key] for key in ('crashed', 'crash_reason', 'crash_time_s')}
    # checked once a second of sim: ended 0.5-1.5 s after the crash, before the mission's end
    assert verdict['crash_time_s'] + 0.5 <= cut.ended_after_crash_s
    assert cut.ended_after_crash_s <= verdict['crash_time_s'] + 1.5
    assert cut.truth[-1, 0] < whole.truth[-1, 0] - 1.0
    np.testing.assert_array_equal(cut.truth, whole.truth[:len(cut.truth)])
