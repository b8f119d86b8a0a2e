"""The SE(3) baseline (core.se3_controller): its force and moment laws against hand-computed
values, a hover of a rigid-body model, and its selection in the flight stack."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from ufo_control.core.controller import ControllerInputError, VehicleState
from ufo_control.core.flight import FlightConfig, FlightConfigError, FlightStack
from ufo_control.core.se3_controller import Se3Controller, Se3Gains
from ufo_control.core.trajectory import FlatOutput

sys.path.insert(0, str(Path(__file__).parent))
from test_controller import A_CAD, G, MAX_THRUST, fly, perturbed_a_hat, rot_x, rot_z  # noqa: E402

HOVER = FlatOutput.hold([0.0, 0.0, 0.8], yaw=0.0)


def se3(a_hat=None, gains=None):
    a_hat = A_CAD['A'] if a_hat is None else a_hat
    return Se3Controller(gains or Se3Gains(), a_hat, np.full(a_hat.shape[1], MAX_THRUST))


def state(position=(0.0, 0.0, 0.8), velocity=(0.0, 0.0, 0.0), rotation=None,
          rate=(0.0, 0.0, 0.0)):
    return VehicleState(np.array(position), np.array(velocity),
                        np.eye(3) if rotation is None else rotation, np.array(rate))


def test_force_law_and_attitude_error_by_hand():
    """Level, 10 cm east of and 5 cm below the setpoint, at rest: a = -k_x e_x + g e_z =
    (-0.8, 0, 9.81 + 0.4); f = a_z (level); R_d pitches b_3 toward -x by asin(0.8 / |a|), so
    e_R = (0, 0.8 / |a|, 0) and omega'_cmd = -k_R e_R."""
    ctl = se3()
    rhs, e_x, e_v, e_r, e_omega, psi = ctl.wrench(state(position=(0.1, 0.0, 0.75)), HOVER)
    magnitude = math.hypot(0.8, G + 0.4)
    assert rhs[0] == pytest.approx(G + 0.4, abs=1e-12)
    assert e_r == pytest.approx([0.0, 0.8 / magnitude, 0.0], abs=1e-12)
    assert rhs[1:] == pytest.approx([0.0, -81.0 * 0.8 / magnitude, 0.0], abs=1e-10)
    assert e_x == pytest.approx([0.1, 0.0, -0.05]) and not e_v.any() and not e_omega.any()
    assert psi == pytest.approx(1.0 - math.sqrt(1.0 - (0.8 / magnitude) ** 2), abs=1e-12)
    step = ctl.step(state(position=(0.1, 0.0, 0.75)), HOVER)
    assert A_CAD['A'] @ step.thrust == pytest.approx(rhs, abs=1e-9)   # exact allocation
    assert not step.saturated


def test_collective_is_the_desired_force_on_the_tilted_body_axis():
    """Tilted 0.2 rad about x at the setpoint: f = g cos(0.2) (the SE(3) projection)."""
    rhs = se3().wrench(state(rotation=rot_x(0.2)), HOVER)[0]
    assert rhs[0] == pytest.approx(G * math.cos(0.2), abs=1e-12)
    assert rhs[1] == pytest.approx(-81.0 * math.sin(0.2), abs=1e-10)   # e_R = (sin 0.2, 0, 0)


def test_moment_law_rate_and_yaw_terms_by_hand():
    gains = Se3Gains(k_x=4.0, k_v=3.0, k_r=50.0, k_omega=12.0)
    rhs = se3(gains=gains).wrench(state(rate=(0.5, 0.0, -0.2)), HOVER)[0]
    assert rhs[1:] == pytest.approx([-6.0, 0.0, 2.4], abs=1e-12)        # -k_omega omega
    rhs = se3(gains=gains).wrench(state(rotation=rot_z(0.1)), HOVER)[0]
    assert rhs[1:] == pytest.approx([0.0, 0.0, -50.0 * math.sin(0.1)], abs=1e-12)
    # a climbing jerk along z gives no attitude rate; a sideways one does: Omega_d_y = j_x / g
    moving = FlatOutput([0.0, 0.0, 0.8], np.zeros(3), np.zeros(3), [0.5, 0.0, 0.0], np.zeros(3),
                        0.0, 0.0)
    rhs = se3(gains=gains).wrench(state(), moving)[0]
    assert rhs[2] == pytest.approx(12.0 * 0.5 / G, abs=1e-12)


def test_gains_and_inputs_are_checked():
    with pytest.raises(ControllerInputError, match='se3_gains.k_r'):
        Se3Gains(k_r=0.0)
    with pytest.raises(ControllerInputError, match='se3_gains.k_x'):
        Se3Gains(k_x=math.nan)
    with pytest.raises(ControllerInputError, match='a_hat'):
        Se3Controller(Se3Gains(), np.ones((3, 4)), np.full(4, MAX_THRUST))
    with pytest.raises(ControllerInputError, match='setpoint'):
        se3().step(state(), 'hover')


def test_it_hovers_the_model_and_flies_a_wrong_a_hat_with_an_offset():
    """The rigid body of test_controller (true A and inertia of A): exact A-hat, within 5 mm
    after the take-off; the perturbed A-hat of the adaptive tests (mass 5 % low, the moment rows
    10-20 % off): no adaptation, no integral, so a steady offset (a moment error d held by
    k_R e_R, the tilt it leaves held by k_x e_x: about 33 cm), steady and bounded."""
    times, errors, v_s, _ = fly('A', None, None, 15.0, ctl=se3())
    late = times >= 10.0
    assert np.linalg.norm(errors[late], axis=1).max() < 0.005
    assert v_s[late].max() < 1e-3
    wrong = perturbed_a_hat(A_CAD['A'], np.random.default_rng(1))
    times, errors, _, _ = fly('A', None, None, 15.0, ctl=se3(wrong))
    offset = np.linalg.norm(errors[times >= 10.0], axis=1)
    assert 0.05 < offset.mean() < 0.5
    assert offset.max() - offset.min() < 0.01


def test_the_flight_stack_flies_the_algorithm_it_is_configured_with():
    stack = FlightStack(FlightConfig(algorithm='se3'))
    stack.set_config_matrix(A_CAD['A'], np.full(4, MAX_THRUST))
    assert isinstance(stack.controller, Se3Controller)
    assert stack.controller.hover_thrust() == pytest.approx(
        np.linalg.pinv(A_CAD['A']) @ [G, 0.0, 0.0, 0.0])
    with pytest.raises(FlightConfigError, match='algorithm'):
        FlightConfig(algorithm='pid')


def test_the_flight_stack_passes_the_allocation_to_either_algorithm():
    tilted = state(rotation=rot_x(0.3), rate=(0.8, -0.5, 0.3))
    setpoint = FlatOutput.hold(np.array([0.4, 0.0, 0.8]), 0.0)
    thrusts = {}
    for algorithm in ('ufo', 'se3'):
        for allocation in ('ours', 'clip'):
            stack = FlightStack(FlightConfig(algorithm=algorithm, allocation=allocation))
            stack.set_config_matrix(A_CAD['A'], np.full(4, 2.6))
            thrusts[algorithm, allocation] = stack.controller.step(tilted, setpoint).thrust
        assert not np.allclose(thrusts[algorithm, 'clip'], thrusts[algorithm, 'ours'])
    with pytest.raises(FlightConfigError, match='allocation'):
        FlightConfig(allocation='clamp')
