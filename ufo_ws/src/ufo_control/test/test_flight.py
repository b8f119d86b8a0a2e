"""The ROS-free flight stack: arming rules, the mission's modes, the failsafe, A-hat rules."""

import sys
from pathlib import Path

import numpy as np
import pytest

from ufo_control.core.flight import (ConfigMatrixRejected, FlightConfig, FlightConfigError,
                                     FlightStack)
from ufo_control.core.supervisor import SupervisorConfig

sys.path.insert(0, str(Path(__file__).parent))
from flight_inputs import A_CAD, LEVEL, MAX_THRUST, PERIOD, REST_FORCE  # noqa: E402


def run(stack, t0, duration, mocap=True):
    """Feed a vehicle at rest at the origin: IMU at 150 Hz, mocap at 75 Hz (0.1 s late)."""
    outputs = []
    for k in range(int(round(duration / PERIOD))):
        t = t0 + k * PERIOD
        if mocap and k % 2 == 0 and t - 0.1 > 0:
            stack.add_mocap(t - 0.1, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        outputs.append(stack.step(t, LEVEL, np.zeros(3), REST_FORCE))
    return outputs


def test_arming_needs_an_a_hat_an_imu_sample_and_fresh_mocap():
    stack = FlightStack(FlightConfig())
    assert stack.arm() == (False, 'refused: no A-hat on config_matrix yet (run the '
                                  'calibration first)')
    stack.set_config_matrix(A_CAD, MAX_THRUST)
    accepted, message = stack.arm()
    assert not accepted and 'no imu sample' in message
    run(stack, 0.0, 0.5, mocap=False)
    accepted, message = stack.arm()
    assert not accepted and 'mocap' in message
    run(stack, 0.5, 0.5)
    assert stack.arm() == (True, 'armed')


def test_a_repeated_command_is_accepted_and_changes_nothing():
    # a client that lost the answer asks again (call_trigger): the repeat must not fail it, and
    # the flight is the one flown without it, sample for sample
    flights = []
    for repeat in (False, True):
        stack = FlightStack(FlightConfig())
        stack.set_config_matrix(A_CAD, MAX_THRUST)
        run(stack, 0.0, 1.0)
        answers = [stack.arm(), stack.arm() if repeat else None, stack.takeoff()]
        out = run(stack, 1.0, 0.5)
        answers += [stack.takeoff() if repeat else None, stack.land()]
        out += run(stack, 1.5, 0.2)
        answers.append(stack.land() if repeat else None)
        out += run(stack, 1.7, 0.5)
        answers += [stack.disarm(), stack.disarm() if repeat else None]
        flights.append(([o.thrust for o in out], answers))
    (plain, _), (repeated, answers) = flights
    np.testing.assert_array_equal(plain, repeated)
    assert [answers[k] for k in (1, 3, 5, 7)] == [
        (True, 'already armed'), (True, 'already taking off'), (True, 'already landing'),
        (True, 'disarmed: motors stopped')]
    stack = FlightStack(FlightConfig())
    stack.set_config_matrix(A_CAD, MAX_THRUST)
    run(stack, 0.0, 1.0)
    stack.arm()
    stack.takeoff()
    assert stack.arm() == (False, 'refused: already takeoff')   # not what was asked for


def test_takeoff_flies_the_mission_and_the_a_hat_is_locked_in_flight():
    stack = FlightStack(FlightConfig())
    stack.set_config_matrix(A_CAD, MAX_THRUST)
    run(stack, 0.0, 1.0)
    assert run(stack, 1.0, 0.1)[-1].thrust.tolist() == [0.0] * 4   # disarmed: zero thrust
    stack.arm()
    accepted, message = stack.takeoff()
    assert accepted and message.startswith('taking off from')
    out = run(stack, 1.1, 0.5)
    assert stack.mode == 'takeoff'
    assert np.all(out[-1].thrust > 0.5) and out[-1].step is not None
    with pytest.raises(ConfigMatrixRejected, match='only on the ground'):
        stack.set_config_matrix(A_CAD, MAX_THRUST)
    assert stack.land() == (True, 'landing')


def test_stale_mocap_in_flight_lands_by_dead_reckoning_then_disarms():
    stack = FlightStack(FlightConfig(landing_duration_s=1.0, failsafe_disarm_after_s=0.5))
    stack.set_config_matrix(A_CAD, MAX_THRUST)
    run(stack, 0.0, 1.0)
    stack.arm()
    stack.takeoff()
    out = run(stack, 1.0, 1.0, mocap=False)
    events = [event.message for o in out for event in o.events]
    assert any('failsafe landing' in text for text in events)
    assert stack.failsafe_count == 1
    run(stack, 2.0, 1.5, mocap=False)
    assert stack.mode == 'disarmed'


def failsafe_on_the_ground(**supervisor):
    """A stack whose mocap stops 1 s after the take-off command of a vehicle that never left the
    ground (at rest at the origin): the failsafe's landing segment starts at the ground."""
    config = FlightConfig(landing_duration_s=1.0, supervisor=SupervisorConfig(**supervisor))
    stack = FlightStack(config)
    stack.set_config_matrix(A_CAD, MAX_THRUST)
    run(stack, 0.0, 1.0)
    stack.arm()
    stack.takeoff()
    run(stack, 1.0, 1.0)
    return stack, run(stack, 2.0, 8.0, mocap=False)


def test_the_failsafe_setpoint_sinks_below_the_ground_until_the_ground_carries_it():
    stack, out = failsafe_on_the_ground()
    config = stack.config
    t = 2.0 + PERIOD * np.arange(len(out))
    entered = next(k for k, o in enumerate(out) if any(e.kind == 'failsafe' for e in o.events))
    landed = next(k for k, o in enumerate(out) if any('the ground carries it' in e.message
                                                      for e in o.events))
    # the segment has no length (the estimate is at the ground): the sink starts at its middle
    sink_start = t[entered] + 0.5 * config.landing_duration_s
    flown = [(tk, o.setpoint) for tk, o in zip(t[:landed], out[:landed])
             if o.setpoint is not None and tk > sink_start + PERIOD]
    assert flown
    for tk, setpoint in flown:
        since = tk - sink_start
        speed = config.failsafe_sink_speed_m_s + config.failsafe_sink_acceleration_m_s2 * since
        assert setpoint.velocity[2] == pytest.approx(-speed, abs=1e-9)
        assert setpoint.position[2] == pytest.approx(
            -(config.failsafe_sink_speed_m_s + 0.5 * (speed - config.failsafe_sink_speed_m_s))
            * since, abs=1e-9)                             # below the end height (0)
    # the ground contact (thrust cut, the accelerometer reads g) stops the motors before the
    # failsafe's timer (the segment's end + failsafe_disarm_after_s, 4 s): the take-off's
    # integral (1.5 x the hover thrust on the ground) unwinds first
    assert t[landed] < t[entered] + config.landing_duration_s + \
        config.failsafe_disarm_after_s - 0.5
    assert stack.mode == 'disarmed' and out[-1].thrust.tolist() == [0.0] * 4


def test_in_the_failsafe_the_estimate_at_the_ground_alone_does_not_disarm():
    # the estimate down and still from the start (what a landing's LandedDetector takes for
    # landed), but with a ground contact that cannot be met only the timer ends it
    stack, out = failsafe_on_the_ground(ground_force_tolerance_m_s2=0.0)
    messages = [e.message for o in out for e in o.events if e.kind == 'mode']
    assert messages[-1] == 'failsafe landing finished: disarmed'
    assert not any('landed (detected)' in m for m in messages)


def test_bad_settings_and_a_hat_are_named():
    with pytest.raises(FlightConfigError, match='position_source'):
        FlightConfig(position_source='gps')
    with pytest.raises(FlightConfigError, match='hover_position'):
        FlightConfig(hover_position=(0.0, np.nan, 1.0))
    stack = FlightStack(FlightConfig())
    with pytest.raises(ConfigMatrixRejected, match='4 x N'):
        stack.set_config_matrix(A_CAD[:, :3], MAX_THRUST[:3])
    with pytest.raises(ConfigMatrixRejected):
        stack.set_config_matrix(np.zeros((4, 4)), MAX_THRUST)      # singular


def test_the_controller_parameters_file_builds_the_stack():
    from pathlib import Path

    from ufo_common.core.yaml_files import load_node_parameters
    from ufo_common.core.parameters import parameter_table
    from ufo_control.controller_node import ControllerNodeConfig
    config_dir = Path(__file__).resolve().parents[2] / 'ufo_bringup' / 'config'
    values = load_node_parameters(config_dir / 'controller.yaml', 'controller')
    known = {row.name for row in parameter_table(ControllerNodeConfig)}
    assert set(values) <= known, set(values) - known
    trajectory = load_node_parameters(config_dir / 'controller_trajectory.yaml', 'controller')
    assert set(trajectory) <= known, set(trajectory) - known
    helix_flight = FlightConfig.from_parameters({**values, **trajectory})
    assert helix_flight.helix.radius_m == 0.5 and helix_flight.helix.duration_s == 30.0
    assert helix_flight.gains.lambda_phi == 0.11
    config = FlightConfig.from_parameters({**values, 'gains.k_phi': 9.5, 'control_rate': 200.0,
                                           'mission.hover_position': [0.1, 0.2, 1.0]})
    assert config.gains.k_phi == 9.5
    assert config.hover_position == (0.1, 0.2, 1.0)
    assert config.control_rate_hz == 200.0
    assert FlightConfig.from_parameters({}) == FlightConfig()
    with pytest.raises(FlightConfigError, match='position_source'):
        FlightConfig.from_parameters({'position_source': 'radar'})


def test_a_helix_is_flown_and_one_the_thrust_cannot_follow_is_refused_by_name():
    from ufo_control.core.trajectory import HelixPlan
    # the fed vehicle never moves: it would be a crash on the ground, checked elsewhere
    stack = FlightStack(FlightConfig(helix=HelixPlan(start_after_s=6.0, duration_s=10.0,
                                                     turns=1.0),
                                     supervisor=SupervisorConfig(crash_check=False)))
    stack.set_config_matrix(A_CAD, MAX_THRUST)
    run(stack, 0.0, 1.0)
    stack.arm()
    accepted, message = stack.takeoff()
    assert accepted, message
    run(stack, 1.0, 7.5)
    assert stack.mode == 'trajectory'
    greedy = FlightStack(FlightConfig(helix=HelixPlan(start_after_s=6.0, duration_s=2.0,
                                                      radius_m=2.0, turns=3.0)))
    greedy.set_config_matrix(A_CAD, MAX_THRUST)
    run(greedy, 0.0, 1.0)
    greedy.arm()
    accepted, message = greedy.takeoff()
    assert not accepted and 'the helix segment needs' in message, message
    assert greedy.mode == 'armed'


def test_a_platform_too_heavy_for_its_modules_cannot_take_off():
    stack = FlightStack(FlightConfig())
    stack.set_config_matrix(A_CAD, np.full(4, 2.5))    # 10 N for a 1 kg platform
    run(stack, 0.0, 1.0)
    stack.arm()
    accepted, message = stack.takeoff()
    assert not accepted and message.startswith('refused: cannot hover'), message


def test_new_settings_are_taken_between_flights_only():
    from dataclasses import replace
    stack = FlightStack(FlightConfig())
    stack.set_config_matrix(A_CAD, MAX_THRUST)
    run(stack, 0.0, 1.0)
    faster = replace(FlightConfig(), gains=replace(FlightConfig().gains, k_phi=12.0),
                     takeoff_duration_s=3.0)
    assert stack.reconfigure(faster) is None
    assert stack.config is faster and stack.controller._gains.k_phi == 12.0
    assert stack.reconfigure(replace(faster, control_rate_hz=200.0)) == \
        'control_rate_hz: fixed while the stack runs'
    stack.arm()
    assert stack.reconfigure(FlightConfig()) == 'armed: settings change only while disarmed'
    stack.takeoff()
    run(stack, 1.0, 0.2)
    stack.disarm()               # cut short in the take-off: its mission is not over
    assert stack.reconfigure(FlightConfig()) == ("the last flight's mission has not ended (in "
                                                 "its takeoff segment)")
    assert stack.config is faster


def test_the_take_off_governor_waits_for_a_vehicle_that_lags():
    """A vehicle that stays on the ground (too heavy to lift yet): the take-off setpoint rises
    until its error is takeoff_wait_error_m and waits there, at rest; without the governor it
    climbs on. The wait ends takeoff_max_delay_s late at most: then the take-off ends."""
    flights = {}
    for name, config in (('governed', FlightConfig(takeoff_max_delay_s=2.0)),
                         ('free', FlightConfig(takeoff_wait_error_m=0.0))):
        stack = FlightStack(config)
        stack.set_config_matrix(A_CAD, MAX_THRUST)
        run(stack, 0.0, 1.0)
        stack.arm()
        assert stack.takeoff()[0]
        flights[name] = (stack, run(stack, 1.0, 3.0))
    governed, free = flights['governed'][1][-1].setpoint, flights['free'][1][-1].setpoint
    assert free.position[2] > 0.3
    assert 0.03 < governed.position[2] < 0.075
    assert np.linalg.norm(governed.velocity) < 0.01 * np.linalg.norm(free.velocity) + 1e-6
    stack = flights['governed'][0]
    waiting, ending = run(stack, 4.0, 3.9), run(stack, 7.9, 0.2)     # planned end: 6.0 s
    assert stack.mode != 'takeoff' and all(out.events == () for out in waiting)
    assert 'takeoff -> hover' in [event.message for out in ending for event in out.events]
    with pytest.raises(FlightConfigError, match='slow_error'):
        FlightConfig(takeoff_slow_error_m=0.1)
