"""Tests of the adaptive geometric controller (paper Section V): law, h_dot, closed loop."""

import dataclasses
import math

import numpy as np
import pytest

from ufo_control.core.controller import (EXTENSION_OFF, GAIN_NAMES, ITEM_6_OFF, ITEM_8_OFF,
                                         OPTIONAL_GAIN_NAMES, AdaptiveGeometricController,
                                         ControllerGains, ControllerInputError,
                                         SingularConfigurationError, VehicleState)
from ufo_control.core.trajectory import FlatOutput, HoverMission

G = 9.81

# Paper Table "The configuration matrix A" (CAD) and Table "The inertia tensor I" (CAD), platforms
# A (plus, N = 4) and C (octo, N = 8).
A_CAD = {
    'A': np.array([[1.02, 1.02, 1.02, 1.02], [0.25, -26.21, -0.11, 26.29],
                   [-26.37, 0.88, 26.39, 0.27], [1.16, -1.23, 1.21, -1.13]]),
    'C': np.array([[0.61] * 8,
                   [11.10, 7.98, 0.19, -7.69, -10.90, -7.88, -0.08, 7.67],
                   [-0.12, -7.65, -10.83, -7.60, 0.11, 7.81, 10.99, 7.64],
                   [0.40, -0.40, 0.40, -0.40, 0.40, -0.40, 0.40, -0.40]]),
}
INERTIA_CAD = {
    'A': np.array([[7.29e-3, -1.02e-5, -2.52e-5], [-1.02e-5, 7.26e-3, -1.18e-5],
                   [-2.52e-5, -1.18e-5, 1.36e-2]]),
    'C': np.array([[2.09e-2, 1.67e-4, 1.77e-5], [1.67e-4, 2.12e-2, -1.82e-5],
                   [1.77e-5, -1.82e-5, 4.09e-2]]),
}
MAX_THRUST = 6.5  # N, paper Table "modules"
# Paper Table "Controller gains", trajectory-tracking flights: 3-4x the hover adaptation rates
# (the deployed values are ufo_bringup's controller_trajectory.yaml).
TRAJECTORY_GAINS = ControllerGains(
    k_d=4.0, k_p=8.0, k=4.0, k_z=2.0, k_phi=10.0, k_theta=10.0, k_psi=10.0,
    lambda_z=3.5e-2, lambda_phi=1.1e-1, lambda_theta=1.3e-1, lambda_psi=1.0e-2, **ITEM_6_OFF)


def rot_z(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_x(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def exp_so3(w, dt):
    """Rodrigues: the rotation of body rate ``w`` held for ``dt`` (keeps R on SO(3))."""
    angle = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) * dt
    if angle < 1e-12:
        return np.eye(3)
    k = skew(w * (dt / angle))
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def controller(a_hat=None, gains=None, **kwargs):
    a_hat = A_CAD['A'] if a_hat is None else a_hat
    return AdaptiveGeometricController(gains or ControllerGains.hover(), a_hat,
                                       np.full(a_hat.shape[1], MAX_THRUST), **kwargs)


def random_state(rng, tilt=0.3):
    rotation = rot_z(rng.uniform(-3, 3)) @ rot_y(rng.uniform(-tilt, tilt)) \
        @ rot_x(rng.uniform(-tilt, tilt))
    return VehicleState(position=rng.normal(0, 0.2, 3) + [0, 0, 0.8],
                        velocity=rng.normal(0, 0.2, 3), rotation=rotation,
                        angular_velocity=rng.normal(0, 0.3, 3))


def random_setpoint(rng):
    return FlatOutput(rng.normal(0, 0.2, 3) + [0, 0, 0.8], rng.normal(0, 0.2, 3),
                      rng.normal(0, 0.3, 3), rng.normal(0, 0.3, 3), rng.normal(0, 0.3, 3),
                      rng.uniform(-3, 3), rng.normal(0, 0.2))


# --- gains --------------------------------------------------------------------------------------
def test_paper_gains():
    hover = ControllerGains.hover()
    assert (hover.k_d, hover.k_p, hover.k, hover.k_z) == (4.0, 8.0, 4.0, 2.0)
    assert (hover.k_phi, hover.k_theta, hover.k_psi) == (9.0, 9.0, 9.0)
    assert (hover.lambda_z, hover.lambda_phi, hover.lambda_theta, hover.lambda_psi) == \
        (1.2e-2, 3.5e-2, 3.5e-2, 3.5e-3)


def test_gains_from_mapping_round_trip_and_errors():
    values = dataclasses.asdict(TRAJECTORY_GAINS)
    assert ControllerGains.from_mapping(values) == TRAJECTORY_GAINS
    with pytest.raises(ControllerInputError, match='k_phi'):
        ControllerGains.from_mapping({**values, 'k_phi': -1.0})
    with pytest.raises(ControllerInputError, match='k_theta'):
        ControllerGains.from_mapping({**values, 'k_theta': math.inf})
    with pytest.raises(ControllerInputError, match='lambda_z'):
        ControllerGains.from_mapping({**values, 'lambda_z': 'fast'})
    with pytest.raises(ControllerInputError, match="missing \\['k_z'\\]"):
        ControllerGains.from_mapping({n: v for n, v in values.items() if n != 'k_z'})
    with pytest.raises(ControllerInputError, match='kz'):
        ControllerGains.from_mapping({**values, 'kz': 2.0})
    # lambda = 0 is the paper's no-adaptation experiment, a zero k is not
    assert ControllerGains.from_mapping({**values, 'lambda_psi': 0.0}).lambda_psi == 0.0
    with pytest.raises(ControllerInputError, match='k_d'):
        ControllerGains.from_mapping({**values, 'k_d': 0.0})


def test_routh_hurwitz_condition():
    values = dataclasses.asdict(ControllerGains.hover())
    with pytest.raises(ControllerInputError, match='k, gains.k_p, gains.k_d'):
        ControllerGains.from_mapping({**values, 'k': 2.0})    # k = k_p / k_d: marginal
    assert ControllerGains.from_mapping({**values, 'k': 2.01}).k == 2.01
    assert set(GAIN_NAMES + OPTIONAL_GAIN_NAMES) == set(values)


# --- inputs -------------------------------------------------------------------------------------
def test_vehicle_state_rejects_bad_fields():
    good = dict(position=np.zeros(3), velocity=np.zeros(3), rotation=np.eye(3),
                angular_velocity=np.zeros(3))
    for name, bad in (('position', [math.nan, 0, 0]), ('velocity', [0, math.inf, 0]),
                      ('angular_velocity', np.zeros(4)), ('rotation', np.eye(3) * 1.01),
                      ('rotation', np.diag([1.0, 1.0, -1.0]))):
        with pytest.raises(ControllerInputError, match=name):
            VehicleState(**{**good, name: bad})
    state = VehicleState(**good)
    with pytest.raises(ValueError):
        state.position[0] = math.nan      # read-only: a frozen state stays finite


def test_step_rejects_wrong_types():
    ctl = controller()
    state = VehicleState(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3))
    with pytest.raises(ControllerInputError, match='setpoint'):
        ctl.step(state, np.zeros(3))
    with pytest.raises(ControllerInputError, match='state'):
        ctl.step({'position': np.zeros(3)}, FlatOutput.hold(np.zeros(3), 0.0))


def test_step_rejects_yaw_singularity():
    state = VehicleState(np.zeros(3), np.zeros(3), rot_y(math.pi / 2), np.zeros(3))
    with pytest.raises(ControllerInputError, match='state.rotation'):
        controller().step(state, FlatOutput.hold(np.zeros(3), 0.0))


def test_constructor_validation():
    with pytest.raises(ControllerInputError, match='a_hat'):
        controller(a_hat=np.ones((3, 4)))
    with pytest.raises(ControllerInputError, match='a_hat'):
        controller(a_hat=np.where(np.eye(4, dtype=bool), math.nan, A_CAD['A']))
    with pytest.raises(ControllerInputError, match='max_thrust'):
        AdaptiveGeometricController(ControllerGains.hover(), A_CAD['A'], np.full(3, 6.5))
    with pytest.raises(ControllerInputError, match='min_thrust'):
        controller(min_thrust=7.0)
    with pytest.raises(ControllerInputError, match='gravity'):
        controller(gravity=-9.81)
    # rotors 1 and 3 on one spot: roll, pitch and yaw are not independently reachable
    collinear = A_CAD['A'].copy()
    collinear[:, 3] = collinear[:, 1]
    collinear[1:3, 0] = collinear[1:3, 2] = collinear[1:3, 1]
    with pytest.raises(SingularConfigurationError, match='cond'):
        controller(a_hat=collinear)


# --- the control law ----------------------------------------------------------------------------
def test_thrust_solves_the_control_law_with_minimum_norm():
    rng = np.random.default_rng(3)
    gains = ControllerGains.hover()
    k_matrix = np.diag([gains.k_z, gains.k_phi, gains.k_theta, gains.k_psi])
    for name in ('A', 'C'):
        a_hat = A_CAD[name]
        # a thrust range wide enough that nothing clips
        ctl = AdaptiveGeometricController(gains, a_hat, np.full(a_hat.shape[1], 100.0),
                                          min_thrust=-100.0)
        for _ in range(20):
            result = ctl.step(random_state(rng), random_setpoint(rng))
            assert not result.saturated
            # eqn.controlinput: A_hat u = g_v - h_dot - K s
            np.testing.assert_allclose(a_hat @ result.thrust,
                                       [G, 0, 0, 0] - result.h_dot - k_matrix @ result.s,
                                       rtol=1e-10, atol=1e-9)
            # minimum norm: u lies in the row space of A_hat
            coefficients = np.linalg.lstsq(a_hat.T, result.thrust, rcond=None)[0]
            np.testing.assert_allclose(a_hat.T @ coefficients, result.thrust, atol=1e-9)
            assert result.v_s == pytest.approx(0.5 * result.s @ result.s)


def test_s_is_the_projected_error_at_level_attitude():
    """eqn.variables vs eqn.s_simplified: identical when i_hat, j_hat are horizontal."""
    rng = np.random.default_rng(4)
    for _ in range(10):
        rotation = rot_z(rng.uniform(-3, 3))
        state = VehicleState(rng.normal(0, 0.3, 3), rng.normal(0, 0.3, 3), rotation,
                             rng.normal(0, 0.3, 3))
        result = controller().step(state, random_setpoint(rng))
        i_hat, j_hat, k_hat = rotation.T
        assert result.s[0] == pytest.approx(result.e @ k_hat, abs=1e-12)
        assert result.s[1] == pytest.approx(-result.e @ j_hat / G, abs=1e-12)
        assert result.s[2] == pytest.approx(result.e @ i_hat / G, abs=1e-12)
        np.testing.assert_allclose(result.s, np.r_[state.velocity[2], state.angular_velocity]
                                   + result.h, atol=1e-12)


def test_h1_follows_the_derivation_not_the_printed_sign():
    """Climbing exactly with the setpoint is no error: s_1 = (z' - z_d') + k_z (z - z_d) = 0."""
    setpoint = FlatOutput([0, 0, 0.5], [0, 0, 0.3], np.zeros(3), np.zeros(3), np.zeros(3),
                          0.0, 0.0)
    state = VehicleState([0, 0, 0.5], [0, 0, 0.3], np.eye(3), np.zeros(3))
    result = controller().step(state, setpoint)
    assert result.s[0] == pytest.approx(0.0, abs=1e-12)
    assert result.h[0] == pytest.approx(-0.3)


def test_yaw_error_is_wrapped():
    state = VehicleState(np.zeros(3), np.zeros(3), rot_z(3.0), np.zeros(3))
    result = controller().step(state, FlatOutput.hold(np.zeros(3), -3.0))
    assert result.yaw_error == pytest.approx(6.0 - 2 * math.pi)
    assert result.s[3] == pytest.approx(9.0 * (6.0 - 2 * math.pi))
    state = VehicleState(np.zeros(3), np.zeros(3), rot_z(-3.0) @ rot_y(0.4), np.zeros(3))
    result = controller().step(state, FlatOutput.hold(np.zeros(3), 3.1))
    assert result.yaw_error == pytest.approx(-6.1 + 2 * math.pi)


def test_yaw_error_beyond_the_limit_slips_the_setpoint():
    # item 8: a vehicle turning steadily past psi_d + 180 deg keeps one sign of yaw demand
    gains = dataclasses.replace(ControllerGains.hover(), yaw_error_limit=0.5)
    ctl = controller(gains=gains)
    ctl.let_yaw_slip()                            # the flight stack's call after the take-off
    setpoint = FlatOutput.hold(np.zeros(3), 0.0)
    flown = []
    for yaw in np.arange(0.0, 2.5 * math.pi, 0.1):      # the vehicle turns 1.25 times
        state = VehicleState(np.zeros(3), np.zeros(3), rot_z(yaw), [0.0, 0.0, 0.3])
        result = ctl.step(state, setpoint)
        flown.append(result.h[3] / gains.k_psi)
        wrapped = (yaw + math.pi) % (2.0 * math.pi) - math.pi
        assert result.yaw_error == pytest.approx(wrapped)     # still psi - psi_d
    flown = np.array(flown)
    assert np.all(np.abs(flown) <= 0.5 + 1e-12)
    assert np.all(flown >= 0.0)                   # never flipped at +-180 deg
    assert flown[-1] == pytest.approx(0.5)
    # the rate of a slipping error is 0 (the setpoint moves with the vehicle)
    assert result.h_dot[3] == 0.0
    # turning back within the limit: the slipped setpoint holds, the error follows the vehicle
    back = ctl.step(VehicleState(np.zeros(3), np.zeros(3), rot_z(yaw - 0.3), np.zeros(3)),
                    setpoint)
    assert back.h[3] / gains.k_psi == pytest.approx(0.5 - 0.3)


def test_yaw_error_limit_off_is_the_paper_law():
    state = VehicleState(np.zeros(3), np.zeros(3), rot_z(2.0), [0.0, 0.0, 0.4])
    setpoint = FlatOutput.hold(np.zeros(3), 0.0)
    paper = controller().step(state, setpoint)
    limiting = controller(gains=dataclasses.replace(ControllerGains.hover(), yaw_error_limit=0.5))
    in_takeoff = limiting.step(state, setpoint)
    limiting.let_yaw_slip()
    limited = limiting.step(state, setpoint)
    assert paper.h[3] == pytest.approx(9.0 * 2.0)
    assert paper.h_dot[3] == pytest.approx(9.0 * 0.4)
    # in the take-off (before let_yaw_slip) the paper's error, bit for bit
    assert (in_takeoff.h[3], in_takeoff.h_dot[3]) == (paper.h[3], paper.h_dot[3])
    assert limited.h[3] == pytest.approx(9.0 * 0.5)
    assert ControllerGains().yaw_error_limit == 0.5 and ITEM_8_OFF['yaw_error_limit'] == 0.0


def test_position_gain_reference_mass_froude_scales_light_vehicles_only():
    # A_CAD A is 1 / 1.02 kg; 8x its thrust row is a vehicle of an eighth of that
    rng = np.random.default_rng(3)
    states = [(random_state(rng), random_setpoint(rng)) for _ in range(3)]
    reference = dataclasses.replace(ControllerGains.hover(), position_gain_reference_mass=1 / 1.02)
    light = A_CAD['A'] * np.array([[8.0], [1.0], [1.0], [1.0]])
    # L = (m / m_ref)^(1/3) = 0.5: k, k_d times sqrt(2), k_p times 2
    froude = dataclasses.replace(ControllerGains.hover(), k=4.0 * math.sqrt(2.0),
                                 k_d=4.0 * math.sqrt(2.0), k_p=16.0)
    for state, setpoint in states:
        scaled = controller(light, reference).step(state, setpoint)
        expected = controller(light, froude).step(state, setpoint)
        plain = controller(light).step(state, setpoint)
        np.testing.assert_allclose(scaled.thrust, expected.thrust, rtol=1e-9, atol=1e-12)
        assert not np.allclose(scaled.thrust, plain.thrust)
        # a vehicle at or above the reference mass flies the gains as given
        heavy = A_CAD['A'] * np.array([[0.5], [1.0], [1.0], [1.0]])
        assert np.array_equal(controller(heavy, reference).step(state, setpoint).thrust,
                              controller(heavy).step(state, setpoint).thrust)
    assert ControllerGains().position_gain_reference_mass == 0.9775
    assert ControllerGains.hover().position_gain_reference_mass == 0.0
    with pytest.raises(ControllerInputError, match='position_gain_reference_mass'):
        dataclasses.replace(ControllerGains.hover(), position_gain_reference_mass=-1.0)


def test_yaw_slip_is_forgotten_on_arming():
    ctl = controller(gains=dataclasses.replace(ControllerGains.hover(), yaw_error_limit=0.5))
    ctl.let_yaw_slip()
    setpoint = FlatOutput.hold(np.zeros(3), 0.0)
    ctl.step(VehicleState(np.zeros(3), np.zeros(3), rot_z(2.0), np.zeros(3)), setpoint)
    ctl.reset_disturbance_estimate()
    result = ctl.step(VehicleState(np.zeros(3), np.zeros(3), rot_z(0.3), np.zeros(3)), setpoint)
    assert result.h[3] == pytest.approx(9.0 * 0.3)
    # and the next take-off flies the wrapped error again until let_yaw_slip
    result = ctl.step(VehicleState(np.zeros(3), np.zeros(3), rot_z(2.0), np.zeros(3)), setpoint)
    assert result.h[3] == pytest.approx(9.0 * 2.0)


@pytest.mark.parametrize('limit', [-0.1, 3.5, float('nan')])
def test_yaw_error_limit_out_of_range_is_refused(limit):
    with pytest.raises(ControllerInputError, match='yaw_error_limit'):
        dataclasses.replace(ControllerGains.hover(), yaw_error_limit=limit)


def test_saturation_is_flagged_and_keeps_the_attitude():
    ctl = AdaptiveGeometricController(ControllerGains.hover(), A_CAD['A'], np.full(4, 2.0))
    state = VehicleState(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3))
    result = ctl.step(state, FlatOutput.hold(np.zeros(3), 0.0))   # hover needs ~2.4 N each
    assert result.saturated
    assert np.all(result.thrust >= 0.0) and np.all(result.thrust <= 2.0)
    # thrust is what gives way: no roll or pitch torque (core.allocation, attitude first)
    np.testing.assert_allclose(A_CAD['A'][1:3] @ result.thrust, 0.0, atol=0.05)
    result = controller().step(state, FlatOutput.hold(np.zeros(3), 0.0))
    assert not result.saturated
    np.testing.assert_allclose(result.thrust, controller().hover_thrust())


def test_hover_thrust_balances_gravity():
    for name in ('A', 'C'):
        ctl = controller(A_CAD[name])
        np.testing.assert_allclose(A_CAD[name] @ ctl.hover_thrust(), [G, 0, 0, 0], atol=1e-12)


# --- h_dot --------------------------------------------------------------------------------------
def euler_trajectory(t):
    """Attitude R(t) = Rz(psi) Ry(theta) Rx(phi) and its exact body rate (R^T R')^vee."""
    phi, dphi = 0.3 * math.sin(1.3 * t), 0.39 * math.cos(1.3 * t)
    theta, dtheta = 0.2 * math.sin(0.7 * t + 0.5), 0.14 * math.cos(0.7 * t + 0.5)
    psi, dpsi = 2.5 + 0.8 * math.sin(0.9 * t), 0.72 * math.cos(0.9 * t)
    rotation = rot_z(psi) @ rot_y(theta) @ rot_x(phi)
    rate = np.array([dphi - dpsi * math.sin(theta),
                     dtheta * math.cos(phi) + dpsi * math.cos(theta) * math.sin(phi),
                     -dtheta * math.sin(phi) + dpsi * math.cos(theta) * math.cos(phi)])
    return rotation, rate


def sinusoid_setpoint(t):
    amplitude, freq, phase = np.array([0.4, 0.3, 0.2]), np.array([0.8, 1.1, 0.6]), np.array(
        [0.0, 1.0, 2.0])
    arg = freq * t + phase
    derivs = [amplitude * freq ** n * np.sin(arg + n * math.pi / 2) for n in range(5)]
    return FlatOutput(derivs[0] + [0, 0, 0.8], *derivs[1:], 0.3 * math.sin(0.5 * t),
                      0.15 * math.cos(0.5 * t))


def test_h_dot_matches_finite_difference_of_h():
    """Along a rigid-body motion whose specific thrust is exactly g k_hat (so the projections
    eqn.ddP_proj / eqn.dddP_proj are exact), the analytic h_dot is the derivative of h."""
    dt = 1e-3

    def accel(t):
        return G * euler_trajectory(t)[0][:, 2] - [0, 0, G]

    # RK4 of P'' = g k_hat(t) + g_vec: position error ~1e-13, far below the FD error.
    times = np.arange(0.0, 2.0 + dt / 2, dt)
    position, velocity = np.zeros(3), np.array([0.1, -0.2, 0.05])
    states = []
    for t in times:
        rotation, rate = euler_trajectory(t)
        states.append(VehicleState(position, velocity, rotation, rate))
        k1v, k1p = accel(t), velocity
        k2v, k2p = accel(t + dt / 2), velocity + dt / 2 * k1v
        k3v, k3p = accel(t + dt / 2), velocity + dt / 2 * k2v
        k4v, k4p = accel(t + dt), velocity + dt * k3v
        position = position + dt / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
        velocity = velocity + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    ctl = controller()
    results = [ctl.step(state, sinusoid_setpoint(t)) for state, t in zip(states, times)]
    h = np.array([r.h for r in results])
    h_dot = np.array([r.h_dot for r in results])
    finite_difference = (h[2:] - h[:-2]) / (2 * dt)
    scale = np.abs(h_dot[1:-1]).max(axis=0)
    assert (scale > 0.1).all()           # every component of h moves
    np.testing.assert_allclose(finite_difference, h_dot[1:-1], atol=1e-5 * scale.max())


# --- adaptation ---------------------------------------------------------------------------------
def test_adapt_integrates_the_mean_of_s_u_transpose():
    rng = np.random.default_rng(7)
    # the paper's law (with item 5's integral it consumes s_I, not s)
    gains = dataclasses.replace(TRAJECTORY_GAINS, **EXTENSION_OFF)
    ctl = controller(gains=gains)
    before = ctl.a_hat
    products = []
    for _ in range(6):
        result = ctl.step(random_state(rng, tilt=0.1), random_setpoint(rng))
        products.append(np.outer(result.s, result.thrust))
    after = ctl.adapt(0.04)
    lam = np.diag([gains.lambda_z, gains.lambda_phi, gains.lambda_theta, gains.lambda_psi])
    np.testing.assert_allclose(after - before, 0.04 * lam @ np.mean(products, axis=0),
                               rtol=1e-12, atol=1e-15)
    assert not np.allclose(after, before)
    np.testing.assert_array_equal(ctl.adapt(0.04), after)    # accumulator consumed
    ctl.step(random_state(rng), random_setpoint(rng))
    ctl.reset_accumulator()
    np.testing.assert_array_equal(ctl.adapt(0.04), after)
    with pytest.raises(ControllerInputError, match='dt'):
        ctl.adapt(0.0)


def test_adapt_uses_the_applied_thrust():
    ctl = AdaptiveGeometricController(ControllerGains.hover(), A_CAD['A'], np.full(4, 2.0))
    state = VehicleState(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3))
    result = ctl.step(state, FlatOutput.hold([0, 0, 0.2], 0.0))
    assert result.saturated and np.all(result.thrust <= 2.0)
    step = ctl.adapt(0.04) - A_CAD['A']
    np.testing.assert_allclose(step[0], 0.04 * 1.2e-2 * result.s[0] * result.thrust)


# --- closed loop --------------------------------------------------------------------------------
def perturbed_a_hat(a_true, rng):
    """The IMU estimate stand-in: mass 5 % low, rows 2-4 off by 10-20 % element-wise."""
    factors = 1.0 + rng.choice([-1.0, 1.0], size=(3, a_true.shape[1])) \
        * rng.uniform(0.10, 0.20, size=(3, a_true.shape[1]))
    a_hat = a_true.copy()
    a_hat[0] /= 0.95
    a_hat[1:] *= factors
    return a_hat


def fly(platform, a_hat, gains, duration_s, push=None, ctl=None):
    """Take-off to 0.8 m and hover of a rigid body with the true A and inertia of ``platform``,
    flown by ``ctl`` (default: our controller with ``a_hat`` and ``gains``).

    Physics: Euler at 1200 Hz (rotation by the exponential map), ground at z = 0 that holds the
    vehicle until thrust exceeds weight; control at 150 Hz with perfect state feedback, adaptation
    at 25 Hz; push: (start s, acceleration (3,) m/s^2 world) added from then on, or None.
    Returns times (K,), position errors (K, 3), V_s (K,) and the final A_hat.
    """
    a_true, inertia = A_CAD[platform], INERTIA_CAD[platform]
    inertia_inv = np.linalg.inv(inertia)
    if ctl is None:
        ctl = AdaptiveGeometricController(gains, a_hat, np.full(a_true.shape[1], MAX_THRUST))
    mission = HoverMission(takeoff_duration_s=5.0, landing_duration_s=6.0,
                           hover_position=[0.0, 0.0, 0.8])
    position, velocity, rotation, rate = np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3)
    mission.takeoff(0.0, position, yaw=0.0)
    physics_dt = 1.0 / 1200.0
    steps = int(duration_s * 150)
    times, errors, v_s = np.arange(steps) / 150.0, np.empty((steps, 3)), np.empty(steps)
    for tick, t in enumerate(times):
        setpoint = mission.sample(t)
        result = ctl.step(VehicleState(position, velocity, rotation, rate), setpoint)
        errors[tick], v_s[tick] = position - setpoint.position, result.v_s
        if tick % 6 == 5:
            ctl.adapt(1.0 / 25.0)
        specific_thrust = a_true[0] @ result.thrust
        angular_accel_control = a_true[1:] @ result.thrust
        for _ in range(8):
            accel = specific_thrust * rotation[:, 2] - [0.0, 0.0, G]
            if push is not None and t >= push[0]:
                accel = accel + push[1]
            if position[2] <= 0.0 and accel[2] <= 0.0:
                continue                   # resting on the ground
            momentum = inertia @ rate
            gyroscopic = inertia_inv @ np.array([
                rate[1] * momentum[2] - rate[2] * momentum[1],
                rate[2] * momentum[0] - rate[0] * momentum[2],
                rate[0] * momentum[1] - rate[1] * momentum[0]])
            velocity = velocity + accel * physics_dt
            position = position + velocity * physics_dt
            rate = rate + (angular_accel_control - gyroscopic) * physics_dt
            rotation = rotation @ exp_so3(rate, physics_dt)
    return times, errors, v_s, ctl.a_hat


@pytest.fixture(scope='module')
def platform_a_flights():
    rng = np.random.default_rng(1)
    a_hat = perturbed_a_hat(A_CAD['A'], rng)
    gains = ControllerGains.hover()
    frozen = dataclasses.replace(gains, lambda_z=0.0, lambda_phi=0.0, lambda_theta=0.0,
                                 lambda_psi=0.0)
    return {'adaptive': fly('A', a_hat, gains, 60.0), 'fixed': fly('A', a_hat, frozen, 30.0)}


def test_adaptive_hover_converges(platform_a_flights):
    times, errors, _, a_hat = platform_a_flights['adaptive']
    distance = np.linalg.norm(errors, axis=1)
    late = times >= 50.0
    assert distance[late].max() < 0.02
    assert np.isfinite(a_hat).all()
    assert np.linalg.cond(a_hat @ a_hat.T) < 1e4


def test_without_adaptation_the_same_estimate_hovers_off_target(platform_a_flights):
    """Lambda = 0 (the paper's no-adaptation flights): no integral action, a steady offset."""
    times, errors, _, _ = platform_a_flights['fixed']
    fixed_error = np.linalg.norm(errors[times >= 20.0], axis=1).mean()
    adaptive_times, adaptive_errors, _, _ = platform_a_flights['adaptive']
    adaptive_error = np.linalg.norm(adaptive_errors[adaptive_times >= 50.0], axis=1).mean()
    assert fixed_error > 0.10
    assert fixed_error > 10 * adaptive_error


def test_lyapunov_partial_v_s_decreases_on_average(platform_a_flights):
    times, _, v_s, _ = platform_a_flights['adaptive']
    means = [v_s[(times >= start) & (times < start + 10.0)].mean()
             for start in (10, 20, 30, 40, 50)]
    assert all(later < earlier for earlier, later in zip(means, means[1:]))
    assert means[-1] < 0.05 * means[0]


def test_octocopter_adaptive_hover_converges():
    rng = np.random.default_rng(12)
    times, errors, _, a_hat = fly('C', perturbed_a_hat(A_CAD['C'], rng),
                                  TRAJECTORY_GAINS, 30.0)
    assert np.linalg.norm(errors[times >= 25.0], axis=1).max() < 0.02
    assert np.isfinite(a_hat).all()


def test_the_adaptation_is_projected_onto_a_box_around_the_calibration():
    gains = ControllerGains.from_mapping({**ControllerGains.hover().__dict__,
                                          'lambda_phi': 50.0, 'lambda_z': 5.0})
    ctl = AdaptiveGeometricController(gains, A_CAD['A'], np.full(4, 6.5), adaptation_bound=0.2)
    state = VehicleState(np.zeros(3), np.zeros(3), np.eye(3), np.array([0.4, 0.0, 0.0]))
    for _ in range(200):             # a persistent roll-rate error drives the roll row
        ctl.step(state, FlatOutput.hold([0.0, 0.0, 0.3], 0.0))
        ctl.adapt(0.04)
    reach = 0.2 * np.abs(A_CAD['A']).max(axis=1, keepdims=True)
    drift = np.abs(ctl.a_hat - A_CAD['A'])
    assert np.all(drift <= reach + 1e-12)
    assert np.isclose(drift[1].max(), reach[1, 0])        # it did reach the bound
    assert np.all(ctl.a_hat[0] > 0.0)
    with pytest.raises(ControllerInputError, match='adaptation_bound'):
        AdaptiveGeometricController(gains, A_CAD['A'], np.full(4, 6.5), adaptation_bound=0.0)


# --- disturbance terms (module docstring, item 5) -----------------------------------------------
LIMITS = dict(disturbance_limit_z=4.0, disturbance_limit_attitude=40.0, disturbance_limit_xy=4.0)
NO_ADAPTATION = dict(lambda_z=0.0, lambda_phi=0.0, lambda_theta=0.0, lambda_psi=0.0)
INTEGRAL = dict(integral_z=10.0, integral_attitude=25.0)
OBSERVER = dict(observer_z=10.0, observer_attitude=25.0)


def with_gains(**values):
    return dataclasses.replace(ControllerGains.hover(), **values)


def test_disturbance_gains_are_validated():
    values = dataclasses.asdict(ControllerGains.hover())
    for name in ('integral_z', 'integral_attitude', 'observer_z', 'observer_attitude',
                 'integral_xy', 'observer_xy', 'disturbance_limit_z',
                 'disturbance_limit_attitude', 'disturbance_limit_xy'):
        assert values[name] == 0.0                     # the paper's law by default
        for bad in (-1.0, math.nan, math.inf):
            with pytest.raises(ControllerInputError, match=f'gains.{name}'):
                ControllerGains.from_mapping({**values, name: bad})
    # a rate without its anti-windup bound is refused, naming the bound
    for name, limit in (('integral_z', 'z'), ('observer_attitude', 'attitude'),
                        ('observer_xy', 'xy')):
        with pytest.raises(ControllerInputError, match=f'disturbance_limit_{limit}.*{name}'):
            ControllerGains.from_mapping({**values, name: 1.0})
    # Routh-Hurwitz of the position loop with the integral: c_xy < k_d - k_p / k = 2
    with pytest.raises(ControllerInputError, match='integral_xy: Routh-Hurwitz'):
        ControllerGains.from_mapping({**values, **LIMITS, 'integral_xy': 2.0})
    assert ControllerGains.from_mapping({**values, **LIMITS, 'integral_xy': 1.9}).integral_xy == 1.9
    with pytest.raises(ControllerInputError, match='control_period_s'):
        controller(control_period_s=0.0)


def near_hover_state(rng):
    return VehicleState(position=rng.normal(0, 0.02, 3) + [0, 0, 0.8],
                        velocity=rng.normal(0, 0.02, 3),
                        rotation=rot_z(rng.normal(0, 0.02)) @ rot_x(rng.normal(0, 0.02)),
                        angular_velocity=rng.normal(0, 0.05, 3))


def test_zero_disturbance_gains_give_the_papers_law_bit_for_bit():
    """The new rates at 0 (their bounds set or not): eqn.controlinput exactly, the adaptation
    on s, no state kept."""
    rng = np.random.default_rng(3)
    paper, bounded = controller(), controller(gains=with_gains(**LIMITS))
    compared = 0
    for tick in range(300):
        # near hover (most steps within the thrust limits) and anywhere (allocation)
        state, setpoint = ((near_hover_state(rng), FlatOutput.hold([0.0, 0.0, 0.8], 0.0))
                           if tick % 3 else (random_state(rng, tilt=0.2), random_setpoint(rng)))
        first, second = paper.step(state, setpoint), bounded.step(state, setpoint)
        assert first.thrust.tobytes() == second.thrust.tobytes()
        assert not first.disturbance.any()
        if not first.saturated:
            a_hat = paper.a_hat
            gains = ControllerGains.hover()
            k = np.array([gains.k_z, gains.k_phi, gains.k_theta, gains.k_psi])
            rhs = np.array([G, 0.0, 0.0, 0.0]) - first.h_dot - k * first.s
            law = np.linalg.solve(a_hat @ a_hat.T, a_hat).T.copy() @ rhs
            assert law.tobytes() == first.thrust.tobytes()
            compared += 1
        if tick % 6 == 5:
            assert paper.adapt(0.04).tobytes() == bounded.adapt(0.04).tobytes()
    assert compared > 100
    assert not bounded.integral.any() and not bounded.disturbance_estimate.any()


def fly_hover(gains, a_hat, duration_s=20.0):
    times, errors, _, _ = fly('A', a_hat, gains, duration_s)
    return np.linalg.norm(errors[times >= duration_s - 3.0], axis=1).max()


@pytest.fixture(scope='module')
def wrong_a_hat():
    return perturbed_a_hat(A_CAD['A'], np.random.default_rng(1))


@pytest.mark.parametrize('terms', [INTEGRAL, OBSERVER], ids=['integral', 'observer'])
def test_a_constant_disturbance_is_rejected(wrong_a_hat, terms):
    """A wrong, frozen A-hat (no adaptation) is a constant d = (A - A_hat) u: the paper's law
    hovers > 10 cm off (test_without_adaptation...), each term takes it out."""
    baseline = fly_hover(with_gains(**NO_ADAPTATION), wrong_a_hat)
    corrected = fly_hover(with_gains(**NO_ADAPTATION, **LIMITS, **terms), wrong_a_hat)
    assert baseline > 0.05
    assert corrected < 1e-3


def test_the_horizontal_observer_rejects_a_push():
    """A constant horizontal push that the attitude projection (eqn.ddP_proj) misses: the paper's
    law settles off by about (f / m) / k_p, the observer at the setpoint."""
    push = (8.0, np.array([1.0, 0.0, 0.0]))           # from 8 s, m/s^2 world
    offsets = {}
    for name, gains in (('paper', with_gains()),
                        ('observer', with_gains(**LIMITS, observer_xy=40.0))):
        times, errors, _, _ = fly('A', A_CAD['A'], gains, 20.0, push=push)
        offsets[name] = np.abs(errors[times >= 17.0, 0]).max()
    assert offsets['paper'] > 0.1                      # 1 / 8 m
    assert offsets['observer'] < 2e-3


def hold_on_the_ground(ctl, steps, height=0.0):
    state = VehicleState([0.0, 0.0, height], np.zeros(3), np.eye(3), np.zeros(3))
    for _ in range(steps):
        result = ctl.step(state, FlatOutput.hold([0.05, 0.0, 0.1], 0.0))
    return result


def test_frozen_on_the_ground_and_reset_on_arm():
    ctl = controller(gains=with_gains(**LIMITS, **INTEGRAL, **OBSERVER, observer_xy=5.0,
                                      integral_xy=1.0))
    result = hold_on_the_ground(ctl, 300)          # 2 s on the ground, far from the setpoint
    assert not ctl.airborne
    assert not ctl.integral.any() and not ctl.disturbance_estimate.any()
    assert not result.disturbance.any()
    hold_on_the_ground(ctl, 30, height=0.04)       # below LIFTOFF_HEIGHT: still frozen
    assert not ctl.integral.any()
    hold_on_the_ground(ctl, 30, height=0.06)       # lifted off: the terms run
    assert ctl.airborne and ctl.integral.any()
    ctl.reset_disturbance_estimate()
    assert not ctl.airborne and not ctl.integral.any() and not ctl.disturbance_estimate.any()
    # the first step after a reset sets the ground height again
    hold_on_the_ground(ctl, 30, height=0.06)
    assert not ctl.airborne and not ctl.integral.any()


def test_anti_windup_bounds_the_correction():
    gains = with_gains(**LIMITS, **INTEGRAL, observer_xy=20.0, integral_xy=1.0)
    ctl = AdaptiveGeometricController(gains, A_CAD['A'], np.full(4, 100.0))
    hold_on_the_ground(ctl, 1)
    limit = np.array([4.0, 40.0, 40.0, 40.0])
    k = np.array([gains.k_z, gains.k_phi, gains.k_theta, gains.k_psi])
    rate = np.array([10.0, 25.0, 25.0, 25.0])
    # held tilted and 0.5 m too low for 20 s: sigma grows until its bound, no further
    tilted = VehicleState([0.2, 0.0, 0.3], np.zeros(3), rot_x(0.2), np.zeros(3))
    for _ in range(3000):
        result = ctl.step(tilted, FlatOutput.hold([0.0, 0.0, 0.8], 0.0))
    assert not result.saturated
    bound = np.abs(k * rate * ctl.integral)
    np.testing.assert_allclose(bound[:2], limit[:2])       # rows driven to their bound
    assert np.all(bound <= limit * (1 + 1e-12))
    # a saturated step integrates only the rows its thrusts meet: the collective gives way (1 N
    # per rotor cannot hover A), the roll it still makes integrates
    weak = AdaptiveGeometricController(gains, A_CAD['A'], np.full(4, 1.0))
    hold_on_the_ground(weak, 1)
    for _ in range(10):
        saturated = weak.step(tilted, FlatOutput.hold([0.0, 0.0, 0.8], 0.0))
    assert saturated.saturated and weak.integral[0] == 0.0
    assert weak.integral[1] != 0.0
    # the observer's estimate is bounded the same way: a body rate that jumps each step
    observer = controller(gains=with_gains(**LIMITS, **OBSERVER))
    hold_on_the_ground(observer, 1)
    for tick in range(50):
        spin = VehicleState([0.0, 0.0, 0.3], np.zeros(3), np.eye(3),
                            [30.0 * (-1) ** tick, 0.0, 0.0])
        observer.step(spin, FlatOutput.hold([0.0, 0.0, 0.8], 0.0))
    assert np.all(np.abs(observer.disturbance_estimate) <= limit)
    assert np.abs(observer.disturbance_estimate[1]) == pytest.approx(40.0)


def test_after_freeze_integral_on_saturation_a_saturated_step_holds_every_row():
    # 1.5 N per rotor cannot hover A: the collective gives way (and yaw), roll and pitch are met
    gains = with_gains(**LIMITS, **INTEGRAL)
    tilted = VehicleState([0.0, 0.0, 0.3], np.zeros(3), rot_x(0.05), np.zeros(3))
    weak = AdaptiveGeometricController(gains, A_CAD['A'], np.full(4, 1.5))
    hold_on_the_ground(weak, 1)
    for _ in range(10):
        step = weak.step(tilted, FlatOutput.hold([0.0, 0.0, 0.8], 0.0))
    assert step.saturated and step.unmet[0] and not step.unmet[1]
    weak.freeze_integral_on_saturation()
    held = weak.integral
    for _ in range(10):
        step = weak.step(tilted, FlatOutput.hold([0.0, 0.0, 0.8], 0.0))
        assert step.saturated
    assert step.unmet[0] and not step.unmet[1]         # ControlStep.unmet: still the truth
    np.testing.assert_array_equal(weak.integral, held)
    # an unsaturated step still integrates, and arming (the reset) ends the hold
    strong = AdaptiveGeometricController(gains, A_CAD['A'], np.full(4, 100.0))
    hold_on_the_ground(strong, 1)
    strong.freeze_integral_on_saturation()
    assert not strong.step(tilted, FlatOutput.hold([0.0, 0.0, 0.8], 0.0)).saturated
    assert strong.integral[1] != 0.0
    weak.reset_disturbance_estimate()
    hold_on_the_ground(weak, 1)
    for _ in range(10):
        weak.step(tilted, FlatOutput.hold([0.0, 0.0, 0.8], 0.0))
    assert weak.integral[0] == 0.0 and weak.integral[1] != 0.0


def test_the_flight_stack_resets_the_terms_on_arming():
    from ufo_control.core.flight import FlightConfig, FlightStack
    gains = with_gains(**LIMITS, **INTEGRAL)
    stack = FlightStack(FlightConfig(gains=gains, control_rate_hz=100.0))
    stack.set_config_matrix(A_CAD['A'], np.full(4, MAX_THRUST))
    t = 0.0

    def feed(duration_s, height):
        nonlocal t
        for _ in range(int(round(duration_s * 100))):
            stack.add_mocap(t, [0.0, 0.0, height], [0.0, 0.0, 0.0, 1.0])
            stack.step(t, np.eye(3), np.zeros(3), np.array([0.0, 0.0, G]))
            t += 0.01

    feed(0.5, 0.0)
    assert stack.arm()[0] and stack.takeoff()[0]
    feed(0.5, 0.0)                      # on the ground: frozen
    assert not stack.controller.integral.any()
    assert stack.controller.control_period_s == 0.01
    feed(1.0, 0.3)                      # lifted off: integrating
    assert stack.controller.airborne and stack.controller.integral.any()
    assert stack.disarm()[0] and stack.arm()[0]
    assert not stack.controller.airborne and not stack.controller.integral.any()


# --- item 6: tilt compensation, adaptation from lift-off, normalised rates ----------------------
def test_tilt_compensation_divides_the_collective_by_cos_tilt():
    tilted = VehicleState(np.array([0.0, 0.0, 0.8]), np.zeros(3), rot_x(0.3), np.zeros(3))
    hold = FlatOutput.hold([0.0, 0.0, 0.8], 0.0)
    plain = controller().step(tilted, hold)
    compensated = controller(gains=with_gains(tilt_compensation=True)).step(tilted, hold)
    assert not plain.saturated and not compensated.saturated
    collective = A_CAD['A'][0] @ compensated.thrust
    assert collective == pytest.approx(A_CAD['A'][0] @ plain.thrust / math.cos(0.3), rel=1e-12)
    # the attitude rows are untouched
    assert A_CAD['A'][1:] @ compensated.thrust == pytest.approx(A_CAD['A'][1:] @ plain.thrust,
                                                               abs=1e-9)


def test_adaptation_waits_for_lift_off_and_ramps_in():
    """On the ground (z at the first step's height) nothing is learnt; from lift-off Lambda
    grows linearly over adaptation_ramp_s: 6 airborne steps of 150 in a 1 s ramp give 6 / 150
    of the ungated update."""
    rng = np.random.default_rng(3)
    gated = controller(gains=with_gains(adaptation_from_liftoff=True, adaptation_ramp_s=1.0),
                       control_period_s=1.0 / 150.0)
    ungated, airborne_only = controller(), controller()
    hold = FlatOutput.hold([0.0, 0.0, 0.8], 0.0)

    def steps(z, controllers):
        states = [VehicleState(np.array([0.0, 0.0, z]), rng.normal(0.0, 0.1, 3), np.eye(3),
                               rng.normal(0.0, 0.1, 3)) for _ in range(6)]
        for ctl in controllers:
            for state in states:
                ctl.step(state, hold)
    steps(0.0, (gated, ungated))
    assert (gated.adapt(0.04) == A_CAD['A']).all()
    assert not np.allclose(ungated.adapt(0.04), A_CAD['A'])
    steps(0.1, (gated, airborne_only))            # 10 cm up: lifted off
    np.testing.assert_allclose(gated.adapt(0.04) - A_CAD['A'],
                               (airborne_only.adapt(0.04) - A_CAD['A']) * 6.0 / 150.0,
                               rtol=1e-9, atol=1e-15)
    gated.reset_disturbance_estimate()            # arming again: on the ground again
    before = gated.a_hat
    steps(0.1, (gated,))
    assert (gated.adapt(0.04) == before).all()


def test_normalised_rates_scale_lambda_by_the_reference_over_hover_thrust_squared():
    rng = np.random.default_rng(5)
    hover = np.linalg.pinv(A_CAD['A']) @ [G, 0.0, 0.0, 0.0]
    reference = 2.5 * float(hover @ hover)
    plain = controller()
    normalised = controller(gains=with_gains(adaptation_reference_thrust_sq=reference))
    for _ in range(6):
        state, setpoint = random_state(rng, tilt=0.1), random_setpoint(rng)
        plain.step(state, setpoint)
        normalised.step(state, setpoint)
    np.testing.assert_allclose(normalised.adapt(0.04) - A_CAD['A'],
                               2.5 * (plain.adapt(0.04) - A_CAD['A']), rtol=1e-9, atol=1e-15)
    with pytest.raises(ControllerInputError, match='adaptation_ramp_s'):
        with_gains(adaptation_ramp_s=-1.0)
    with pytest.raises(ControllerInputError, match='tilt_compensation'):
        with_gains(tilt_compensation=1)


def test_normalised_rates_adapt_a_heavier_vehicle_at_the_same_speed():
    """A vehicle k times heavier with the same accelerations (A-hat / k, thrust limits k times):
    with the normalised rates its model of the accelerations (A-hat u) changes as fast as the
    light one's; with the plain Lambda k^2 times faster (the scaled vehicles, docs/platforms.md)."""
    heavy = 7.0
    for reference, speed_up in ((23.0, 1.0), (0.0, heavy ** 2)):
        gains = with_gains(adaptation_reference_thrust_sq=reference)
        light = AdaptiveGeometricController(gains, A_CAD['A'], np.full(4, MAX_THRUST))
        scaled = AdaptiveGeometricController(gains, A_CAD['A'] / heavy,
                                             np.full(4, heavy * MAX_THRUST))
        rng = np.random.default_rng(8)
        for _ in range(6):
            state, setpoint = random_state(rng, tilt=0.1), random_setpoint(rng)
            thrust = light.step(state, setpoint).thrust
            np.testing.assert_allclose(scaled.step(state, setpoint).thrust, heavy * thrust,
                                       rtol=1e-9)
        light_change = (light.adapt(0.04) - A_CAD['A']) @ thrust
        heavy_change = (scaled.adapt(0.04) - A_CAD['A'] / heavy) @ (heavy * thrust)
        assert np.abs(light_change).max() > 1e-6
        np.testing.assert_allclose(heavy_change, speed_up * light_change, rtol=1e-8, atol=1e-14)


def test_the_weight_found_at_lift_off_corrects_a_mass_guess_too_low():
    """A-hat's mass 20 % low, no adaptation, no integral: the vehicle sits on the ground while
    the take-off setpoint rises; the weight search lifts it earlier and takes the weight into
    A_hat row 0 (closer to the truth than the calibration), so the take-off lags less."""
    light = A_CAD['A'].copy()
    light[0] *= 1.25
    plain = with_gains(**NO_ADAPTATION)
    searching = with_gains(**NO_ADAPTATION, liftoff_thrust_ramp=0.3)
    times, errors, _, a_plain = fly('A', light, plain, 6.0)
    times, errors_searching, _, a_found = fly('A', light, searching, 6.0)
    assert (a_plain == light).all()
    assert np.abs(a_found[0] - A_CAD['A'][0]).max() < 0.5 * np.abs(light[0] - A_CAD['A'][0]).max()
    assert (a_found[1:] == light[1:]).all()
    take_off = times <= 5.0
    assert np.abs(errors_searching[take_off, 2]).max() < 0.8 * np.abs(errors[take_off, 2]).max()


def test_the_weight_search_starts_below_the_guessed_weight():
    """With the search on, the collective (A_hat row 0 . u) starts at liftoff_thrust_start of
    the guessed weight and ramps to it at liftoff_thrust_ramp per s, although the setpoint
    holds at the ground (no search past it there); with 1 it starts at the weight."""
    on_ground = VehicleState(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3))
    hold = FlatOutput.hold(np.zeros(3), 0.0)
    collective = {}
    for start in (0.6, 1.0):
        ctl = controller(gains=with_gains(liftoff_thrust_ramp=1.0, liftoff_thrust_start=start))
        collective[start] = [float(A_CAD['A'][0] @ ctl.step(on_ground, hold).thrust)
                             for _ in range(150)]           # 1 s at 150 Hz
    step = 1.0 / 150.0                                      # kappa per step at 1.0 /s
    assert collective[0.6][0] == pytest.approx((0.6 + step) * G, rel=1e-6)
    assert collective[0.6][30] == pytest.approx((0.6 + 31 * step) * G, rel=1e-6)
    assert collective[0.6][-1] == pytest.approx(G, rel=1e-6)
    assert collective[1.0][0] == pytest.approx(G, rel=1e-6)
    with pytest.raises(ControllerInputError, match='liftoff_thrust_start'):
        with_gains(liftoff_thrust_start=0.0)


def test_the_weight_search_lifts_a_payload_over_twice_the_guess():
    """A-hat's mass 2.5 times low (a heavy payload, the 50 g per module guess): the search
    goes past MAX_WEIGHT_FACTOR towards full throttle, the vehicle lifts, and A_hat row 0
    takes the weight found although it is outside the adaptation's box (0.5 of the row)."""
    light = A_CAD['A'].copy()
    light[0] *= 2.5
    times, errors, _, a_found = fly('A', light, with_gains(**NO_ADAPTATION,
                                                           liftoff_thrust_ramp=0.3), 14.0)
    assert (times[errors[:, 2] > -0.6] >= 6.0).any()           # lifted, above 0.2 m
    # the weight found (1.19 of the true 1/m: the P term's share of the collective that
    # lifted) is taken although outside the adaptation's box, which stops at half of light
    assert (a_found[0] < 0.5 * light[0]).all()
    assert (a_found[0] > A_CAD['A'][0]).all()


def test_the_attitude_integral_can_run_from_the_take_off_command():
    """On the ground (before lift-off) item 5's integral is frozen; with
    attitude_integral_from_takeoff its roll, pitch and yaw rows integrate there, the altitude
    row still does not, and their correction enters the command."""
    tipping = VehicleState(np.zeros(3), np.zeros(3), rot_x(0.05), np.array([0.2, 0.0, 0.0]))
    hold = FlatOutput.hold([0.0, 0.0, 0.3], 0.0)
    frozen = controller(gains=with_gains(**INTEGRAL, **LIMITS))
    running = controller(gains=with_gains(**INTEGRAL, **LIMITS,
                                          attitude_integral_from_takeoff=True))
    for _ in range(10):
        frozen_step, running_step = frozen.step(tipping, hold), running.step(tipping, hold)
    assert not frozen.airborne and not running.airborne
    assert not frozen.integral.any() and not frozen_step.disturbance.any()
    assert running.integral[0] == 0.0 and running.integral[1] != 0.0
    assert running_step.disturbance[0] == 0.0 and running_step.disturbance[1] != 0.0
    running.reset_disturbance_estimate()
    assert not running.integral.any()


def test_allocation_clip_flies_the_papers_clipping_and_is_checked():
    state = VehicleState(np.zeros(3), np.zeros(3), rot_x(0.2), np.array([0.5, -0.3, 0.2]))
    setpoint = FlatOutput.hold(np.array([0.3, 0.0, 0.0]), 0.0)

    def step(max_thrust, **kwargs):
        return AdaptiveGeometricController(ControllerGains.hover(), A_CAD['A'],
                                           np.full(4, max_thrust), **kwargs).step(state,
                                                                                  setpoint)
    unbounded = step(100.0, min_thrust=-100.0).thrust       # A^+ v of the same law
    ours, paper = step(2.6), step(2.6, allocation='clip')
    assert ours.saturated and paper.saturated
    np.testing.assert_array_equal(paper.thrust, np.clip(unbounded, 0.0, 2.6))
    assert not np.allclose(paper.thrust, ours.thrust)
    # in range, both are A^+ v bit for bit
    level = VehicleState(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3))
    hold = FlatOutput.hold(np.zeros(3), 0.0)
    assert np.array_equal(controller(allocation='clip').step(level, hold).thrust,
                          controller().step(level, hold).thrust)
    with pytest.raises(ControllerInputError, match='allocation'):
        controller(allocation='clamp')
