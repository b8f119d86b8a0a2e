"""The mission timeline shared by the demo, the closed loop and the experiments."""

import pytest
from ufo_control.core.trajectory import HelixPlan

from ufo_sim.core.mission import (CALIBRATE, END, LAND, TAKEOFF, Mission, MissionError)


def test_the_timeline_runs_calibration_settle_flight_and_landing_in_order():
    mission = Mission(calibration_s=12.0, flight_s=22.0, landing_reserve_s=10.0, settle_s=2.0)
    assert mission.timeline() == ((12.0, CALIBRATE), (14.0, TAKEOFF), (26.0, LAND),
                                  (36.0, END))
    assert (mission.takeoff_s, mission.land_s, mission.end_s) == (14.0, 26.0, 36.0)
    assert mission.landing_call_s == 12.0
    assert mission.stages_s() is None


def test_the_default_flights_are_the_paper_s():
    assert Mission.default_flight_s(None) == 120.0
    plan = HelixPlan(start_after_s=20.0, duration_s=30.0)
    # S1 take-off and S2 hover up to the helix, S3 the helix, S4 10 s of hover, the landing
    assert Mission.default_flight_s(plan) == 70.0
    mission = Mission(calibration_s=20.0, flight_s=70.0, helix=plan)
    assert mission.stages_s() == {'S1': (0.0, 10.0), 'S2': (10.0, 20.0), 'S3': (20.0, 50.0),
                                  'S4': (50.0, 60.0)}
    assert mission.landing_call_s == 60.0


@pytest.mark.parametrize('settings, name', [
    ({'calibration_s': 0.0}, 'calibration_s'), ({'calibration_s': float('nan')}, 'calibration_s'),
    ({'flight_s': 5.0}, 'flight_s'), ({'flight_s': float('inf')}, 'flight_s'),
    ({'landing_reserve_s': -1.0}, 'flight_s'), ({'settle_s': -0.5}, 'settle_s'),
])
def test_a_bad_setting_is_refused_by_name(settings, name):
    with pytest.raises(MissionError, match=name):
        Mission(**settings)
