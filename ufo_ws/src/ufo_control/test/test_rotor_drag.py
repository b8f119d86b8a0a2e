"""The controller's rotor-drag term (core.controller, module docstring item 7): its gains, the
feed-forward against hand-computed values, and a circle of a rigid body with rotor drag, flown
with the coefficient known, estimated online and left to the observer."""

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from ufo_control.core.controller import (MAX_ROTOR_DRAG, AdaptiveGeometricController,
                                         ControllerGains, ControllerInputError, VehicleState)
from ufo_control.core.trajectory import FlatOutput, HelixPlan, HoverMission

sys.path.insert(0, str(Path(__file__).parent))
from test_controller import A_CAD, G, INERTIA_CAD, MAX_THRUST, exp_so3  # noqa: E402

DRAG = 0.38      # 1/s, mass-normalised: the hardware sim profile's on platform A
# after the take-off, 1.5 turns of 1 m radius in 10 s (0.94 m/s on average, 2.3 m/s peak)
CIRCLE = HelixPlan(start_after_s=6.0, duration_s=10.0, radius_m=1.0, turns=1.5, climb_m=0.0)


def gains(**values):
    return dataclasses.replace(ControllerGains(), **values)


def test_the_drag_gains_are_validated():
    assert gains(rotor_drag=0.4, rotor_drag_estimation_s=3).rotor_drag_estimation_s == 3.0
    for values, match in (({'rotor_drag': -0.1}, 'gains.rotor_drag: must be finite'),
                          ({'rotor_drag': math.nan}, 'gains.rotor_drag: must be finite'),
                          ({'rotor_drag': MAX_ROTOR_DRAG + 0.1}, 'gains.rotor_drag: must be <='),
                          ({'rotor_drag_estimation_s': True}, 'rotor_drag_estimation_s'),
                          ({'rotor_drag_estimation_s': 2.0, 'observer_xy': 0.0},
                           'needs gains.observer_xy')):
        with pytest.raises(ControllerInputError, match=match):
            gains(**values)
    values = {**dataclasses.asdict(ControllerGains()), 'rotor_drag': 0.2}
    assert ControllerGains.from_mapping(values).rotor_drag == 0.2


def airborne(ctl):
    """Lift ``ctl`` off (the horizontal terms start at lift-off) at a level hover."""
    for height in (0.0, 0.8):
        ctl.step(VehicleState([0.0, 0.0, height], np.zeros(3), np.eye(3), np.zeros(3)),
                 FlatOutput.hold([0.0, 0.0, 0.8], 0.0))
    return ctl


def test_the_feed_forward_is_the_drag_of_the_reference_velocity():
    """Level, at the setpoint, moving with it: the law asks for the tilt that cancels -c_D v_d
    (h_2, h_3 are P_r . j_hat / g and -P_r . i_hat / g, with P_r containing -k a_D), and the
    rate -c_D a_d enters h_dot through P_r's derivative."""
    velocity, acceleration = np.array([1.0, -0.5, 0.2]), np.array([0.3, 0.2, 0.0])
    state = VehicleState([0.0, 0.0, 0.8], velocity, np.eye(3), np.zeros(3))
    setpoint = FlatOutput([0.0, 0.0, 0.8], velocity, np.zeros(3), np.zeros(3), np.zeros(3),
                          0.0, 0.0)
    plain = airborne(AdaptiveGeometricController(gains(observer_xy=0.0), A_CAD['A'],
                                                 np.full(4, MAX_THRUST)))
    drag = airborne(AdaptiveGeometricController(gains(observer_xy=0.0, rotor_drag=DRAG),
                                                A_CAD['A'], np.full(4, MAX_THRUST)))
    base, with_drag = plain.step(state, setpoint), drag.step(state, setpoint)
    k = ControllerGains().k
    # P_r gains -k a_D = k c_D v_d,perp (level: v_perp is v's x and y)
    assert with_drag.h[1] - base.h[1] == pytest.approx(k * DRAG * velocity[1] / G)
    assert with_drag.h[2] - base.h[2] == pytest.approx(-k * DRAG * velocity[0] / G)
    moving = FlatOutput([0.0, 0.0, 0.8], velocity, acceleration, np.zeros(3), np.zeros(3),
                        0.0, 0.0)
    base, with_drag = plain.step(state, moving), drag.step(state, moving)
    k_kd = k * ControllerGains().k_d
    # P_r' gains -k_d k a_D - k (a_D)' with (a_D)' = -c_D a_d,perp (and a_D in P'' - P_d'')
    expected_x = k_kd * DRAG * velocity[0] + k * DRAG * acceleration[0]
    assert with_drag.h_dot[2] - base.h_dot[2] == pytest.approx(-expected_x / G, rel=1e-6)
    assert drag.rotor_drag_estimate == DRAG


def fly_circle(flight_gains, drag=DRAG, duration_s=18.0):
    """Take-off, then CIRCLE, of a rigid body with platform A's true A and inertia and rotor
    drag -drag v_perp (1/s, mass-normalised, v_perp across the body z), Euler at 1200 Hz,
    control at 150 Hz from the true state, adaptation at 25 Hz. Returns times (K,) s, errors
    (K, 3) m and the controller."""
    a_true, inertia = A_CAD['A'], INERTIA_CAD['A']
    inertia_inv = np.linalg.inv(inertia)
    ctl = AdaptiveGeometricController(flight_gains, a_true, np.full(4, MAX_THRUST))
    mission = HoverMission(takeoff_duration_s=5.0, landing_duration_s=6.0,
                           hover_position=[0.0, 0.0, 0.8], helix=CIRCLE)
    position, velocity, rotation, rate = np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3)
    mission.takeoff(0.0, position, yaw=0.0)
    physics_dt = 1.0 / 1200.0
    steps = int(duration_s * 150)
    times, errors = np.arange(steps) / 150.0, np.empty((steps, 3))
    for tick, t in enumerate(times):
        setpoint = mission.sample(t)
        result = ctl.step(VehicleState(position, velocity, rotation, rate), setpoint)
        errors[tick] = position - setpoint.position
        if tick % 6 == 5:
            ctl.adapt(1.0 / 25.0)
        specific_thrust = a_true[0] @ result.thrust
        angular_accel = a_true[1:] @ result.thrust
        for _ in range(8):
            axis = rotation[:, 2]
            accel = (specific_thrust * axis - [0.0, 0.0, G]
                     - drag * (velocity - (velocity @ axis) * axis))
            if position[2] <= 0.0 and accel[2] <= 0.0:
                continue                   # resting on the ground
            momentum = inertia @ rate
            velocity = velocity + accel * physics_dt
            position = position + velocity * physics_dt
            rate = rate + (angular_accel - inertia_inv @ np.cross(rate, momentum)) * physics_dt
            rotation = rotation @ exp_so3(rate, physics_dt)
    return times, errors, ctl


def circle_error(times, errors):
    """Mean horizontal distance from the setpoint over the circle, m."""
    start = CIRCLE.start_after_s
    selected = (times >= start) & (times <= start + CIRCLE.duration_s)
    return float(np.linalg.norm(errors[selected, :2], axis=1).mean())


@pytest.fixture(scope='module')
def circles():
    return {name: fly_circle(flight_gains) for name, flight_gains in (
        ('paper', gains(observer_xy=0.0)),
        ('known', gains(observer_xy=0.0, rotor_drag=DRAG)),
        ('observer', gains()),
        ('estimated', gains(rotor_drag_estimation_s=2.0)))}


def test_the_known_drag_s_feed_forward_takes_most_of_the_drag_s_error(circles):
    """Without the observer (item 5) the drag is what eqn.ddP_proj misses on a circle."""
    paper, known = circle_error(*circles['paper'][:2]), circle_error(*circles['known'][:2])
    assert paper > 0.04
    assert known < 0.5 * paper


def test_the_estimate_finds_the_drag_and_tracks_no_worse_than_the_observer(circles):
    times, errors, ctl = circles['estimated']
    assert ctl.rotor_drag_estimate == pytest.approx(DRAG, rel=0.15)
    assert circle_error(times, errors) <= circle_error(*circles['observer'][:2])


def test_without_motion_the_estimate_keeps_its_initial_value():
    ctl = AdaptiveGeometricController(gains(rotor_drag=0.2, rotor_drag_estimation_s=1.0),
                                      A_CAD['A'], np.full(4, MAX_THRUST))
    airborne(ctl)
    rng = np.random.default_rng(1)
    hover = FlatOutput.hold([0.0, 0.0, 0.8], 0.0)
    for _ in range(600):     # 4 s of hover with 2 cm/s of velocity noise
        ctl.step(VehicleState([0.0, 0.0, 0.8], rng.normal(0.0, 0.02, 3), np.eye(3),
                              np.zeros(3)), hover)
    assert ctl.rotor_drag_estimate == 0.2
