"""Tests of the flat-output setpoints: 9th-order rest-to-rest segments and the hover mission."""

import math

import numpy as np
import pytest

from ufo_control.core.trajectory import (FlatOutput, HoverMission, MissionPhaseError,
                                         RestToRestSegment, TrajectoryInputError)

DERIVATIVES = ('position', 'velocity', 'acceleration', 'jerk', 'snap')


def segment():
    return RestToRestSegment(start_time_s=2.0, duration_s=3.0, start=[0.1, -0.2, 0.05],
                             end=[0.6, 0.4, 0.85], start_yaw=0.3, end_yaw=-0.5)


def test_position_is_the_smoothstep_polynomial():
    seg = segment()
    for tau in (0.1, 0.37, 0.5, 0.93):
        sigma = 126 * tau ** 5 - 420 * tau ** 6 + 540 * tau ** 7 - 315 * tau ** 8 + 70 * tau ** 9
        sample = seg.sample(2.0 + 3.0 * tau)
        np.testing.assert_allclose(sample.position, seg.start + (seg.end - seg.start) * sigma,
                                   atol=1e-15)
        assert sample.yaw == pytest.approx(0.3 - 0.8 * sigma)
    # peak speed of the blend: sigma'(1/2) = 630 / 256
    np.testing.assert_allclose(seg.sample(3.5).velocity, (seg.end - seg.start) * 630 / 256 / 3.0)


@pytest.mark.parametrize('t', [2.3, 3.1, 3.5, 4.2, 4.9])
def test_derivatives_match_finite_differences(t):
    seg = segment()
    delta = 1e-5
    before, after = seg.sample(t - delta), seg.sample(t + delta)
    here = seg.sample(t)
    for lower, higher in zip(DERIVATIVES, DERIVATIVES[1:]):
        finite_difference = (getattr(after, lower) - getattr(before, lower)) / (2 * delta)
        np.testing.assert_allclose(finite_difference, getattr(here, higher), rtol=1e-6,
                                   atol=1e-6)
    assert (after.yaw - before.yaw) / (2 * delta) == pytest.approx(here.yaw_rate, rel=1e-6)


def test_rest_at_both_ends_and_hold_outside():
    seg = segment()
    for t, point, yaw in ((2.0, seg.start, 0.3), (5.0, seg.end, -0.5),
                          (-10.0, seg.start, 0.3), (100.0, seg.end, -0.5)):
        sample = seg.sample(t)
        np.testing.assert_allclose(sample.position, point, atol=1e-15)
        assert sample.yaw == pytest.approx(yaw, abs=1e-15)
        assert sample.yaw_rate == 0.0
        for name in DERIVATIVES[1:]:
            np.testing.assert_allclose(getattr(sample, name), 0.0, atol=1e-12)


def test_c4_at_the_joins():
    """Velocity..snap approach 0 continuously at both ends: snap ~ eps, jerk ~ eps^2, ..."""
    seg = segment()
    for eps in (1e-3, 1e-4):
        for t in (2.0 + eps, 5.0 - eps):
            sample = seg.sample(t)
            for order, name in enumerate(DERIVATIVES[1:], start=1):
                bound = 1e3 * eps ** (5 - order)
                assert np.abs(getattr(sample, name)).max() < bound, (name, eps)
    assert np.abs(seg.sample(3.0).snap).max() > 1e-2   # and it does move in between


def test_segment_validation():
    with pytest.raises(TrajectoryInputError, match='duration_s'):
        RestToRestSegment(0.0, 0.0, np.zeros(3), np.ones(3), 0.0, 0.0)
    with pytest.raises(TrajectoryInputError, match='end'):
        RestToRestSegment(0.0, 1.0, np.zeros(3), [1.0, math.nan, 0.0], 0.0, 0.0)
    with pytest.raises(TrajectoryInputError, match='start'):
        RestToRestSegment(0.0, 1.0, np.zeros(2), np.ones(3), 0.0, 0.0)
    with pytest.raises(TrajectoryInputError, match='t'):
        segment().sample(math.nan)


def test_flat_output_validation_and_hold():
    hold = FlatOutput.hold([1.0, 2.0, 3.0], 0.5)
    np.testing.assert_array_equal(hold.position, [1.0, 2.0, 3.0])
    assert hold.yaw == 0.5 and hold.yaw_rate == 0.0
    for name in DERIVATIVES[1:]:
        np.testing.assert_array_equal(getattr(hold, name), 0.0)
    with pytest.raises(TrajectoryInputError, match='snap'):
        FlatOutput(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), [0, 0, math.inf], 0.0, 0.0)
    with pytest.raises(TrajectoryInputError, match='yaw_rate'):
        FlatOutput(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), 0.0,
                   math.nan)
    with pytest.raises(ValueError):
        hold.position[0] = 0.0


def test_hover_mission_phases_and_setpoints():
    mission = HoverMission(takeoff_duration_s=5.0, landing_duration_s=6.0,
                           hover_position=[0.0, 0.0, 0.8])
    assert mission.phase(0.0) == 'idle'
    with pytest.raises(MissionPhaseError):
        mission.sample(0.0)
    with pytest.raises(MissionPhaseError):
        mission.land(0.0, np.zeros(3))
    ground = np.array([0.1, -0.1, 0.04])
    mission.takeoff(10.0, ground, yaw=0.2)
    assert [mission.phase(t) for t in (10.0, 14.9, 15.0, 40.0)] == \
        ['takeoff', 'takeoff', 'hover', 'hover']
    np.testing.assert_allclose(mission.sample(10.0).position, ground)
    np.testing.assert_allclose(mission.sample(15.0).position, [0.0, 0.0, 0.8])
    np.testing.assert_allclose(mission.sample(30.0).position, [0.0, 0.0, 0.8])
    assert mission.sample(12.0).velocity[2] > 0 and mission.sample(12.0).yaw == 0.2
    with pytest.raises(MissionPhaseError, match='takeoff'):
        mission.takeoff(20.0, ground, yaw=0.0)
    here = np.array([0.03, 0.02, 0.78])
    mission.land(40.0, here)
    assert [mission.phase(t) for t in (40.0, 45.9, 46.0)] == ['landing', 'landing', 'landed']
    np.testing.assert_allclose(mission.sample(40.0).position, here)
    np.testing.assert_allclose(mission.sample(46.0).position, [0.03, 0.02, 0.04])
    assert mission.sample(43.0).velocity[2] < 0 and mission.sample(43.0).yaw == 0.2
    # landed: a new take-off is allowed
    mission.takeoff(50.0, [0.03, 0.02, 0.04], yaw=0.0)
    assert mission.phase(50.0) == 'takeoff'


def test_landing_replans_and_never_climbs():
    mission = HoverMission(5.0, 6.0, [0.0, 0.0, 0.8])
    mission.takeoff(0.0, [0.0, 0.0, 0.1], yaw=0.0)
    mission.land(2.0, [0.0, 0.0, 0.4])                # abort during take-off
    mission.land(3.0, [0.0, 0.0, 0.05])               # failsafe re-plan, below take-off height
    np.testing.assert_allclose(mission.sample(9.0).position, [0.0, 0.0, 0.05])
    assert mission.phase(9.0) == 'landed'


def test_mission_validation():
    with pytest.raises(TrajectoryInputError, match='takeoff_duration_s'):
        HoverMission(0.0, 6.0, [0, 0, 0.8])
    with pytest.raises(TrajectoryInputError, match='hover_position'):
        HoverMission(5.0, 6.0, [0, 0.8])
    mission = HoverMission(5.0, 6.0, [0, 0, 0.8])
    with pytest.raises(TrajectoryInputError, match='current_position'):
        mission.takeoff(0.0, [0, 0, 1.0], yaw=0.0)
    assert (mission.takeoff_duration_s, mission.landing_duration_s) == (5.0, 6.0)


def test_helix_derivatives_match_finite_differences_and_rest_at_both_ends():
    from ufo_control.core.trajectory import HelixSegment
    helix = HelixSegment(20.0, 30.0, np.array([0.0, 0.0, 0.8]), 0.5, 2.0, 0.4, 0.0)
    h = 1e-4
    for t in (21.0, 27.3, 35.0, 48.9):
        samples = [helix.sample(t + k * h) for k in (-2, -1, 0, 1, 2)]
        fields = ('position', 'velocity', 'acceleration', 'jerk', 'snap')
        for lower, higher in zip(fields, fields[1:]):
            values = [getattr(s, lower) for s in samples]
            numeric = (values[3] - values[1]) / (2 * h)
            assert np.allclose(numeric, getattr(samples[2], higher), rtol=1e-5, atol=1e-6), \
                (t, higher)
    start, end = helix.sample(20.0), helix.sample(50.0)
    assert np.allclose(start.position, [0.0, 0.0, 0.8])
    assert np.allclose(end.position, [0.0, 0.0, 1.2], atol=1e-12)
    for point in (start, end, helix.sample(10.0), helix.sample(60.0)):
        for field in ('velocity', 'acceleration', 'jerk', 'snap'):
            assert np.allclose(getattr(point, field), 0.0, atol=1e-12)
    radii = [np.linalg.norm(helix.sample(t).position[:2] - [-0.5, 0.0])
             for t in np.linspace(20, 50, 31)]
    assert np.allclose(radii, 0.5)


def test_a_mission_with_a_helix_hovers_flies_it_and_lands_from_it():
    from ufo_control.core.trajectory import HelixPlan
    mission = HoverMission(5.0, 6.0, [0.0, 0.0, 0.8], helix=HelixPlan())
    names = [name for name, _ in mission.plan(100.0, [0.0, 0.0, 0.05], 0.0)]
    assert names == ['takeoff', 'helix']
    assert mission.phase(100.0) == 'idle'                  # plan() does not take off
    mission.takeoff(100.0, [0.0, 0.0, 0.05], 0.0)
    assert [mission.phase(t) for t in (102.0, 110.0, 125.0, 155.0)] == \
        ['takeoff', 'hover', 'trajectory', 'hover']
    assert np.allclose(mission.sample(155.0).position, [0.0, 0.0, 1.2])
    mission.land(130.0, mission.sample(130.0).position)
    assert mission.phase(131.0) == 'landing'
    assert mission.sample(140.0).position[2] == pytest.approx(0.05)
    with pytest.raises(TrajectoryInputError, match='start_after_s'):
        HoverMission(5.0, 6.0, [0.0, 0.0, 0.8], helix=HelixPlan(start_after_s=3.0))
    with pytest.raises(TrajectoryInputError, match='radius_m'):
        HelixPlan(radius_m=0.0)
