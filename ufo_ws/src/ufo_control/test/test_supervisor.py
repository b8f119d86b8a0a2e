"""The flight stack's supervisor on synthetic sequences: the mocap gate and its reset, frozen poses,
dropouts, upsets (a tumble too), a vehicle pinned on the ground, a take-off stuck on the ground,
the take-off check, landed detection, the IMU watchdog, and off()."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from ufo_control.core.flight import FlightConfig, FlightConfigError, FlightStack
from ufo_control.core.supervisor import (FrozenPoseDetector, GroundContactDetector,
                                         SupervisorConfig, SupervisorConfigError, TakeoffCheck)
from ufo_control.core.trajectory import RestToRestSegment

sys.path.insert(0, str(Path(__file__).parent))
from flight_inputs import A_CAD, LEVEL, MAX_THRUST, PERIOD, REST_FORCE  # noqa: E402
UNIT_QUATERNION = np.array([0.0, 0.0, 0.0, 1.0])


def about_x(angle_rad):
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def feed(stack, t0, duration, position=lambda t: np.zeros(3), mocap=lambda t: True,
         rotation=LEVEL, gyro=np.zeros(3), rng=None):
    """IMU at 150 Hz, mocap at 75 Hz captured 0.1 s before (of position(t) plus 0.5 mm noise
    when rng is given) while mocap(capture) says so. Returns the FlightOutputs."""
    outputs = []
    for k in range(int(round(duration / PERIOD))):
        t = t0 + k * PERIOD
        capture = t - 0.1
        if k % 2 == 0 and capture > 0 and mocap(capture):
            noise = rng.normal(0.0, 0.0005, 3) if rng is not None else np.zeros(3)
            stack.add_mocap(capture, position(capture) + noise, UNIT_QUATERNION)
        outputs.append(stack.step(t, rotation, gyro, REST_FORCE))
    return outputs


def events_of(outputs, kind):
    return [e for o in outputs for e in o.events if e.kind == kind]


def flying_stack(supervisor=None, **settings):
    """A stack armed and taken off at t = 1 s from the origin (the fed vehicle never moves, so a
    hover point 1 cm up keeps it near its setpoint)."""
    stack = FlightStack(FlightConfig(hover_position=(0.0, 0.0, 0.01), takeoff_duration_s=0.5,
                                     supervisor=supervisor or SupervisorConfig(), **settings))
    stack.set_config_matrix(A_CAD, MAX_THRUST)
    feed(stack, 0.0, 1.0)
    assert stack.arm() == (True, 'armed')
    assert stack.takeoff()[0]
    feed(stack, 1.0, 1.0)
    assert stack.mode == 'hover'
    return stack


def test_the_gate_rejects_an_outlier_and_takes_normal_noise():
    stack = flying_stack()
    rng = np.random.default_rng(1)
    outputs = feed(stack, 2.0, 3.0, rng=rng)
    assert stack.filter.rejected_mocap_gate == 0       # 0.5 mm noise: all fused
    used = stack.filter.mocap_used
    outlier_at = 5.0 - 0.1 + 2 * PERIOD
    outputs = feed(stack, 5.0, 1.0, rng=rng,
                   position=lambda t: np.array([0.5 if abs(t - outlier_at) < 1e-6 else 0.0,
                                                0.0, 0.0]))
    assert stack.filter.rejected_mocap_gate == 1
    assert stack.filter.mocap_used == used + 74        # the others of the second were fused
    assert len(events_of(outputs, 'rejection')) == 1
    assert np.linalg.norm(stack.filter.estimate(6.0)[0]) < 0.005
    assert stack.mode == 'hover'


def test_a_gate_cannot_reject_a_real_displacement_for_ever():
    """The truth jumps 0.5 m (what a displacement the IMU did not see looks like): rejected for
    gate_reset_s, then the filter resets to the mocap, and the rest is fused again."""
    # the fed vehicle hovers 1 cm up: 0.5 m off near the ground would be a crash
    stack = flying_stack(SupervisorConfig(crash_check=False))
    rng = np.random.default_rng(2)
    outputs = feed(stack, 2.0, 2.0, rng=rng, position=lambda t: np.array(
        [0.5 if t >= 2.5 else 0.0, 0.0, 0.0]))
    rejected = stack.filter.rejected_mocap_gate
    assert 30 <= rejected <= 40                        # 0.5 s of 75 Hz
    assert stack.filter.position_resets == 1
    assert any('filter reset' in e.message for e in events_of(outputs, 'rejection'))
    assert abs(stack.filter.estimate(4.0)[0][0] - 0.5) < 0.01
    assert stack.mode == 'hover'                       # the reset came before the timeout
    feed(stack, 4.0, 1.0, rng=rng, position=lambda t: np.array([0.5, 0.0, 0.0]))
    assert stack.filter.rejected_mocap_gate == rejected


def test_a_frozen_pose_while_the_imu_moves_is_missing_and_ends_in_the_failsafe():
    stack = flying_stack()
    frozen = np.array([0.001, 0.002, 0.0])
    outputs = feed(stack, 2.0, 2.0, position=lambda t: frozen, gyro=np.array([0.0, 0.05, 0.0]))
    rejections = events_of(outputs, 'rejection')
    assert len(rejections) == 1 and 'frozen' in rejections[0].message
    assert stack.health(4.0)['mocap_frozen'] > 100
    assert events_of(outputs, 'failsafe') and stack.mode in ('failsafe', 'disarmed')
    # the same repeated pose while the IMU is still: a vehicle at rest, accepted
    still = FrozenPoseDetector(0.02, 0.3)
    still.observe_imu(np.zeros(3), REST_FORCE)
    assert not still.is_frozen(frozen, UNIT_QUATERNION)
    still.observe_imu(np.zeros(3), REST_FORCE + 0.01)
    assert not still.is_frozen(frozen, UNIT_QUATERNION)
    still.observe_imu(np.array([0.0, 0.03, 0.0]), REST_FORCE)
    assert still.is_frozen(frozen, UNIT_QUATERNION)


def test_a_half_second_gap_is_ridden_through_and_off_restores_the_old_timeout():
    def gap(t):
        return not 3.0 <= t < 3.5
    stack = flying_stack()
    outputs = feed(stack, 2.0, 2.0, mocap=gap)
    assert not events_of(outputs, 'failsafe') and stack.mode == 'hover'
    before = flying_stack(SupervisorConfig.off())
    outputs = feed(before, 2.0, 2.0, mocap=gap)
    assert events_of(outputs, 'failsafe') and before.mode == 'failsafe'


def test_off_fuses_every_sample_and_checks_nothing():
    stack = flying_stack(SupervisorConfig.off())
    feed(stack, 2.0, 0.5, position=lambda t: np.array([0.5, 0.0, 0.0]))
    assert stack.filter.rejected_mocap_gate == 0
    assert stack.filter.estimate(2.5)[0][0] > 0.4
    outputs = feed(stack, 2.5, 1.0, rotation=about_x(math.radians(120)))
    assert not events_of(outputs, 'crash')


@pytest.mark.parametrize('angle_deg', [180.0, 90.0])
def test_upside_down_or_on_its_side_stops_the_motors(angle_deg):
    stack = flying_stack()
    outputs = feed(stack, 2.0, 1.0, rotation=about_x(math.radians(angle_deg) - 1e-3))
    crash = [k for k, o in enumerate(outputs) if any(e.kind == 'crash' for e in o.events)]
    assert crash and crash[0] * PERIOD <= 0.35
    assert 'upset' in events_of(outputs, 'crash')[0].message
    assert stack.mode == 'disarmed'
    assert all(not o.thrust.any() for o in outputs[crash[0]:])


HOVER = np.array([0.0, 0.0, 0.8])
TAKEOFF = RestToRestSegment(1.0, 2.0, np.zeros(3), HOVER, 0.0, 0.0)


def fly(stack, t0, duration, truth=lambda t: TAKEOFF.sample(t), mocap_offset=lambda t: None,
        rotation=lambda t: LEVEL):
    """IMU at 150 Hz with the specific force of truth(t) (a FlatOutput: level flight), mocap at
    75 Hz captured 0.1 s before of truth's position, plus mocap_offset(capture) (m) where that
    is not None. Returns the FlightOutputs."""
    outputs = []
    for k in range(int(round(duration / PERIOD))):
        t = t0 + k * PERIOD
        capture = t - 0.1
        if k % 2 == 0:
            offset = mocap_offset(capture)
            position = truth(capture).position + (0.0 if offset is None else offset)
            stack.add_mocap(capture, position, UNIT_QUATERNION)
        force = truth(t).acceleration + REST_FORCE
        outputs.append(stack.step(t, rotation(t), np.zeros(3), rotation(t).T @ force))
    return outputs


def airborne_stack(supervisor=None):
    """A stack that took off at t = 1 s from the origin to 0.8 m (2 s) and hovers there at 5 s,
    its IMU and mocap following the take-off segment."""
    stack = FlightStack(FlightConfig(takeoff_duration_s=2.0,
                                     supervisor=supervisor or SupervisorConfig()))
    stack.set_config_matrix(A_CAD, MAX_THRUST)
    fly(stack, 0.0, 1.0)
    assert stack.arm() == (True, 'armed')
    assert stack.takeoff()[0]
    outputs = fly(stack, 1.0, 4.0)
    assert stack.mode == 'hover' and not events_of(outputs, 'rejection')
    return stack


def first_crash_s(outputs):
    crash = [k for k, o in enumerate(outputs) if any(e.kind == 'crash' for e in o.events)]
    return crash[0] * PERIOD if crash else None


def tumbling(t0):
    """A tumble: 0.2 s beyond the upset tilt (90 deg), 0.1 s back at 20 deg, repeated."""
    return lambda t: about_x(math.radians(90.0 if (t - t0) % 0.3 < 0.2 else 20.0))


def test_a_tumble_through_the_upset_tilt_stops_the_motors_though_no_pass_lasts():
    # crash_angle 170: the near-ground rule out of the way (this hover is 1 cm up)
    stack = flying_stack(SupervisorConfig(crash_angle_deg=170.0))
    outputs = feed_rotations(stack, 2.0, 1.5, tumbling(2.0))
    assert first_crash_s(outputs) is not None and first_crash_s(outputs) <= 0.45
    assert 'of the last 1 s' in events_of(outputs, 'crash')[0].message
    assert all(not o.thrust.any() for o in outputs[round(0.45 / PERIOD):])
    unbroken = flying_stack(SupervisorConfig(crash_angle_deg=170.0, upset_window_s=0.3))
    assert first_crash_s(feed_rotations(unbroken, 2.0, 1.5, tumbling(2.0))) is None


def test_brief_over_tilts_far_apart_never_add_up_to_an_upset():
    stack = flying_stack(SupervisorConfig(crash_angle_deg=170.0))
    # 0.15 s at 70 deg every 1.2 s: 0.15 s in any 1 s window
    outputs = feed_rotations(stack, 2.0, 6.0, lambda t: about_x(math.radians(
        70.0 if (t - 2.0) % 1.2 < 0.15 else 0.0)))
    assert first_crash_s(outputs) is None and stack.mode == 'hover'


def feed_rotations(stack, t0, duration, rotation):
    """feed() with the rotation a function of t."""
    outputs = []
    for k in range(int(round(duration / PERIOD))):
        t = t0 + k * PERIOD
        if k % 2 == 0:
            stack.add_mocap(t - 0.1, np.zeros(3), UNIT_QUATERNION)
        outputs.append(stack.step(t, rotation(t), np.zeros(3), REST_FORCE))
    return outputs


def pinned(t):
    """The vehicle is on the ground from t = 5 s on, pushed along x at 0.5 m/s (the mocap shows
    it; the IMU, level and still, does not)."""
    return np.array([0.5 * (t - 5.0), 0.0, -0.8]) if t >= 5.0 else None


def test_a_vehicle_pinned_and_pushed_on_the_ground_is_stopped_on_its_raw_mocap():
    """The gate rejects the mocap that shows the vehicle on the ground; its resets put the
    estimate there only now and then. The raw samples, rejected or not, show it at once."""
    stack = airborne_stack()
    outputs = fly(stack, 5.0, 2.0, mocap_offset=pinned)
    assert stack.filter.rejected_mocap_gate > 0
    # the first pinned capture (5 s) arrives 0.1 s later; crash_time 0.5 s after that
    assert first_crash_s(outputs) == pytest.approx(0.6, abs=0.03)
    assert 'raw mocap' in events_of(outputs, 'crash')[0].message
    estimate_only = airborne_stack(SupervisorConfig(crash_raw_mocap=False))
    late = first_crash_s(fly(estimate_only, 5.0, 2.0, mocap_offset=pinned))
    assert late is None or late > 0.9


@pytest.mark.parametrize('offset', [[0.5, 0.0, 0.0], [0.0, 0.0, -0.8]])
def test_an_outlier_burst_in_the_air_is_no_crash_even_one_showing_the_ground(offset):
    """0.5 m outliers at 10 Hz for 1 s at hover height, and ones that put the vehicle on the
    ground: the good samples between them keep the raw mocap off the ground."""
    stack = airborne_stack()
    outputs = fly(stack, 5.0, 3.0, mocap_offset=lambda t: np.array(offset) if 5.0 <= t < 6.0
                  and round((t - 5.0) * 75.0) % 7 == 0 else None)
    assert stack.filter.rejected_mocap_gate >= 8
    assert not events_of(outputs, 'crash') and stack.mode == 'hover'


def test_a_take_off_that_tips_over_is_aborted_and_one_that_lags_is_not():
    stack = FlightStack(FlightConfig())            # hover at 0.8 m, the vehicle stays at 0
    stack.set_config_matrix(A_CAD, MAX_THRUST)
    feed(stack, 0.0, 1.0)
    stack.arm()
    stack.takeoff()
    outputs = feed(stack, 1.0, 3.0)
    assert not events_of(outputs, 'crash') and stack.mode == 'takeoff'
    # tipped 45 deg (below the upset) on the ground: the rotors saturate against it, so the
    # take-off check stops it after 0.3 s of that (from its first saturated step); without
    # that check the crash rule after 0.5 s
    for supervisor, within_s, said in (
            (SupervisorConfig(), 0.4, 'take-off: attitude not held'),
            (SupervisorConfig(takeoff_check=False), 0.55, 'attitude error of 45 deg')):
        tipped = FlightStack(FlightConfig(supervisor=supervisor))
        tipped.set_config_matrix(A_CAD, MAX_THRUST)
        feed(tipped, 0.0, 1.0)
        tipped.arm()
        tipped.takeoff()
        outputs = feed(tipped, 1.0, 1.0, rotation=about_x(math.radians(45)))
        crash = [k for k, o in enumerate(outputs) if any(e.kind == 'crash' for e in o.events)]
        assert crash and crash[0] * PERIOD <= within_s
        assert said in outputs[crash[0]].events[-1].message


@pytest.mark.parametrize('angle_deg, unmet, fires', [
    (20.0, (False, False, False, True), True),      # yaw given away: the rotors have no more
    (20.0, (True, False, False, False), True),
    (20.0, (False, False, False, False), False),    # tilted, but the thrusts still meet it
    (10.0, (False, True, True, True), False),       # saturated, but the attitude is held
])
def test_the_take_off_check_needs_the_attitude_off_and_the_rotors_saturated(angle_deg, unmet,
                                                                            fires):
    check = TakeoffCheck(SupervisorConfig())
    rotation = about_x(math.radians(angle_deg))
    fired = [k for k in range(150) if check.check(k * PERIOD, rotation, np.zeros(3),
                                                  np.array(unmet), 0.02)]
    if fires:
        assert fired and fired[0] * PERIOD == pytest.approx(0.3, abs=PERIOD)
        assert check.check(1.0, rotation, np.zeros(3), np.array(unmet), 0.02).startswith(
            'take-off: attitude not held')
    else:
        assert not fired


def test_the_take_off_check_counts_within_the_window():
    # failing for the last 0.1 s of every 0.2 s: 0.3 s of it within 1 s at the end of the third
    # (0.6 s); the last 0.1 s of every 0.5 s never adds up to 0.3 s within 1 s
    rotation = about_x(math.radians(20.0))
    for period_s, first_s in ((0.2, 0.6), (0.5, None)):
        check = TakeoffCheck(SupervisorConfig())
        fired = [k * PERIOD for k in range(300) if check.check(
            k * PERIOD, rotation, np.zeros(3), np.array([False, True, False, False])
            if (k * PERIOD + 1e-9) % period_s >= period_s - 0.1 else np.zeros(4, dtype=bool),
            0.02)]
        if first_s is None:
            assert not fired
        else:
            assert fired and fired[0] == pytest.approx(first_s, abs=2 * PERIOD)


def test_a_landing_disarms_once_down_before_the_timer():
    stack = flying_stack()
    assert stack.land() == (True, 'landing')
    outputs = feed(stack, 2.0, 3.0)
    landed = [k for k, o in enumerate(outputs) if any('landed (detected)' in e.message
                                                      for e in o.events)]
    assert landed and 1.0 <= landed[0] * PERIOD < 1.5           # landing_duration_s is 6 s
    assert stack.mode == 'disarmed' and not outputs[-1].thrust.any()
    accepted, message = stack.takeoff()
    assert not accepted
    assert stack.arm()[0] and 'landing segment' in stack.takeoff()[1]


def test_the_watchdog_holds_the_hover_trim_then_stops_the_motors():
    stack = flying_stack()
    last = feed(stack, 2.0, 0.1)[-1]
    t = 2.1 - PERIOD
    trim = stack.controller.hover_thrust()
    assert not np.allclose(last.thrust, trim, atol=1e-3)      # the last step had feedback
    late = stack.watchdog(t + 0.6 * PERIOD)                       # one sample missing: trim
    assert not late.events and np.array_equal(late.thrust, trim)
    assert not stack.watchdog(t + 0.05).events
    held = stack.watchdog(t + 0.15)
    assert [e.kind for e in held.events] == ['watchdog']
    assert 'hover trim' in held.events[0].message
    assert np.array_equal(held.thrust, trim) and stack.imu_watchdog_active
    assert not stack.watchdog(t + 0.3).events                       # reported once
    cut = stack.watchdog(t + 0.55)
    assert [e.kind for e in cut.events] == ['failsafe'] and not cut.thrust.any()
    assert stack.mode == 'disarmed'
    back = feed(stack, t + 0.6, 0.05)
    assert [e.kind for e in back[0].events] == ['watchdog'] and not stack.imu_watchdog_active


def test_a_short_imu_gap_is_held_without_a_failsafe_and_off_never_cuts():
    stack = flying_stack()
    feed(stack, 2.0, 0.1)
    for k in range(1, 45):                                           # 0.3 s of ticks
        stack.watchdog(2.1 + k * PERIOD)
    outputs = feed(stack, 2.4, 0.2)
    assert stack.mode == 'hover' and not events_of(outputs, 'failsafe')
    before = flying_stack(SupervisorConfig.off())
    feed(before, 2.0, 0.1)
    held = before.watchdog(5.0)
    assert not held.events and held.thrust.any() and before.mode == 'hover'


def test_supervisor_parameters_are_plumbed_and_bad_ones_named():
    config = FlightConfig.from_parameters({'supervisor.gate_sigma': 3.0,
                                           'supervisor.crash_check': False})
    assert config.supervisor.gate_sigma == 3.0 and not config.supervisor.crash_check
    assert FlightConfig.from_parameters({'supervisor.enabled': False,
                                         'supervisor.gate_sigma': 3.0}).supervisor \
        == SupervisorConfig.off()
    with pytest.raises(FlightConfigError, match='imu_timeout_s'):
        FlightConfig.from_parameters({'supervisor.imu_timeout': 0.05})
    with pytest.raises(SupervisorConfigError, match='gate_sigma'):
        SupervisorConfig(gate_sigma=math.nan)
    with pytest.raises(SupervisorConfigError, match='crash_check'):
        SupervisorConfig(crash_check=1)
    with pytest.raises(SupervisorConfigError, match='upset_window_s: must be >= upset_time_s'):
        SupervisorConfig(upset_time_s=0.5, upset_window_s=0.3)
    with pytest.raises(SupervisorConfigError, match='upset_window_s: must be >= takeoff_time_s'):
        SupervisorConfig(takeoff_time_s=1.5)
    assert not SupervisorConfig.off().takeoff_check


def blind_touchdown(rng, touchdown_s=1.0, bounce=None, steps=450):
    """(t, thrust ratio, specific force (3,), angular velocity (3,)) per 150 Hz step of a failsafe
    landing modelled on dropout_permanent on D (fault campaign, ideal profile): a descent at the
    hover thrust, a touchdown whose impact the accelerometer samples as spikes of 1.2-1.5 g and
    a roll rate of 35 deg/s, then on the ground the specific force g while the controller, blind
    to the ground, cuts the thrust to 30-40 % of the hover's; the vehicle turns about z on the
    ground (0.8 rad/s). bounce (start s, duration s): back in the air at 40 % of the hover thrust
    (the specific force is then that thrust per unit mass)."""
    for k in range(steps):
        t = k * PERIOD
        since = t - touchdown_s
        omega = np.array([rng.normal(0.0, 0.01), rng.normal(0.0, 0.01), 0.0])
        if since < 0.0:
            ratio, force = 1.0, 9.81
        elif bounce is not None and bounce[0] <= t < bounce[0] + bounce[1]:
            ratio, force = 0.4, 0.4 * 9.81
        else:
            ratio = 0.59 if since < 0.1 else max(0.3, 0.59 - 2.0 * since)
            force = 9.81
            if k % 7 == 0 and since < 0.4:      # the impact's samples
                force, omega = 14.5, np.array([0.6, 0.1, 0.0])
            omega[2] = min(0.8, 0.5 * since)
        specific_force = np.array([0.0, 0.0, force]) + rng.normal(0.0, 0.05, 3)
        yield t, ratio, specific_force, omega


def first_landed_s(detector, trace):
    return next((t for t, ratio, force, omega in trace
                 if detector.check(t, ratio, force, omega)), None)


def test_the_failsafe_detects_a_blind_touchdown_once_the_ground_has_carried_it_1_s():
    detector = GroundContactDetector(SupervisorConfig())
    landed = first_landed_s(detector, blind_touchdown(np.random.default_rng(1)))
    # the impact's last spike at 1.35 s, then 1 s (landed_time) carried by the ground
    assert landed == pytest.approx(1.36 + 1.0, abs=2 * PERIOD)


@pytest.mark.parametrize('ratio', [0.3, 0.6, 0.9, 1.0, 1.2])
def test_a_failsafe_descent_in_the_air_is_never_landed_whatever_its_thrust(ratio):
    # in the air the accelerometer reads the thrust per unit mass (a 10 % error of the thrust
    # model, vibration of 0.3 m/s^2): at 60 % of the hover thrust or below it reads <= 0.66 g
    rng = np.random.default_rng(2)
    detector = GroundContactDetector(SupervisorConfig())
    trace = [(k * PERIOD, ratio, np.array([0.0, 0.0, 1.1 * ratio * 9.81]) + rng.normal(
        0.0, 0.3, 3), rng.normal(0.0, 0.02, 3)) for k in range(600)]
    assert first_landed_s(detector, trace) is None


def test_a_bounce_restarts_the_hold_and_tipping_holds_it_off():
    rng = np.random.default_rng(3)
    detector = GroundContactDetector(SupervisorConfig())
    # down from 1.4 s, in the air again from 2.0 to 2.3 s (before the hold of 1 s was up):
    # landed 1 s after the second contact
    landed = first_landed_s(detector, blind_touchdown(rng, bounce=(2.0, 0.3), steps=600))
    assert landed == pytest.approx(2.3 + 1.0, abs=2 * PERIOD)
    # rocking on the ground (roll rate 0.5 rad/s = 29 deg/s): not down; yaw does not count
    detector.reset()
    rocking = [(k * PERIOD, 0.3, np.array([0.0, 0.0, 9.81]), np.array([0.5, 0.0, 2.0]))
               for k in range(300)]
    assert first_landed_s(detector, rocking) is None
    turning = [(k * PERIOD, 0.3, np.array([0.0, 0.0, 9.81]), np.array([0.0, 0.0, 2.0]))
               for k in range(300)]
    assert first_landed_s(detector, turning) == pytest.approx(1.0, abs=2 * PERIOD)
