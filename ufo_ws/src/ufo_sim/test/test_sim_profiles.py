"""Sim profiles: each hardware effect's sign and size, the wind's statistics, the battery's sag,
the profile files' validation, and the ideal profile equal to the sim without profiles."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pybullet
import pytest
import yaml
from ufo_control.core.flight import FlightConfig
from ufo_common.core.modules import load_modules
from ufo_common.core.yaml_files import load_node_parameters

from ufo_sim.core.aero import (AIR_DENSITY, hover_induced_velocity, inflow_thrust_factor,
                               parasitic_drag_force, rotor_drag_force)
from ufo_sim.core.closed_loop import Mission, fly_mission
from ufo_sim.core.engine import SimConfig, SimulationEngine, sim_config_from_parameters
from ufo_sim.core.hardware import HardwareRigidBodySim, draw_hardware, perturb_payload
from ufo_sim.core.physics import RigidBodySim
from ufo_sim.core.platform import build_model, hover_thrust, load_platform, paper_platform_path
from ufo_sim.core.profiles import (SimProfileError, load_sim_profile, profile_from_mapping,
                                   profile_path)
from ufo_sim.core.sensors import MocapLinkModel, MocapModel, SensorConfigError
from ufo_sim.core.wind import DrydenWind

SRC = Path(__file__).resolve().parents[2]
MODULES = load_modules(SRC / 'ufo_bringup' / 'config' / 'modules_paper.yaml')
HARDWARE = load_sim_profile('hardware')
DT = 1.0 / 1200.0


@pytest.fixture(scope='module')
def model():
    return build_model(load_platform(paper_platform_path('A')), MODULES)


def only(profile, **sections):
    """``profile`` with every effect off except the given section fields (kept positive ones
    that divide: disc, pack, reference thrusts, wind scales)."""
    off = replace(
        profile,
        rotor=replace(profile.rotor, drag_coefficient=0.0, inflow_sensitivity=0.0,
                      thrust_curve_error=0.0, axis_tilt_sigma=0.0, time_constant_spread=0.0),
        body=replace(profile.body, drag_coefficient=0.0, payload_cm_offset_sigma=0.0,
                     payload_inertia_spread=0.0, payload_mass_sigma=0.0),
        battery=replace(profile.battery, sag_over_pack=0.0, initial_charge_used_max=0.0),
        wind=replace(profile.wind, steady_speed=0.0, sigma_horizontal=0.0, sigma_vertical=0.0))
    return replace(off, **{name: replace(getattr(off, name), **values)
                           for name, values in sections.items()})


# --- aerodynamic terms ------------------------------------------------------------------------
def test_rotor_drag_opposes_the_airspeed_across_the_axis_and_scales_with_it_and_rotor_speed():
    axes = np.tile([0.0, 0.0, 1.0], (2, 1))
    thrust = np.array([2.4, 2.4])
    airspeed = np.array([[1.0, -0.5, 0.0], [2.0, -1.0, 0.0]])
    force = rotor_drag_force(airspeed, thrust, axes, 0.06)
    assert np.all(np.einsum('ij,ij->i', force, airspeed) < 0.0)
    assert np.allclose(np.cross(force, airspeed), 0.0)               # antiparallel
    assert np.allclose(force[1], 2.0 * force[0])                     # linear in the airspeed
    assert np.allclose(force[0], -0.06 * np.sqrt(2.4) * airspeed[0])
    quadrupled = rotor_drag_force(airspeed, 4.0 * thrust, axes, 0.06)
    assert np.allclose(quadrupled, 2.0 * force)                      # omega ~ sqrt(T)
    along_axis = rotor_drag_force(np.array([[0.0, 0.0, 3.0]] * 2), thrust, axes, 0.06)
    assert np.allclose(along_axis, 0.0)


def test_climb_loses_thrust_descent_gains_it_by_momentum_theory():
    thrust = np.full(3, 2.4)
    area = np.pi * 0.1524 ** 2 / 4.0
    v_h = hover_induced_velocity(thrust, area)
    assert np.allclose(v_h, np.sqrt(2.4 / (2.0 * AIR_DENSITY * area)))
    assert 7.0 < v_h[0] < 7.6                     # a 6-inch rotor at 2.4 N: 7.3 m/s
    factor = inflow_thrust_factor(np.array([0.5, 0.0, -0.5]), thrust, area, 0.26)
    assert factor[0] < 1.0 == factor[1] < factor[2]
    assert factor[0] == pytest.approx(1.0 - 0.26 * 0.5 / v_h[0])
    # no thrust, no induced velocity: the factor stays 1 (no division by zero)
    assert inflow_thrust_factor(np.array([1.0]), np.array([0.0]), area, 0.26)[0] == 1.0
    assert inflow_thrust_factor(np.array([50.0]), np.array([2.4]), area, 0.26)[0] == 0.5


def test_parasitic_drag_opposes_the_airspeed_and_is_quadratic():
    areas = np.array([0.02, 0.03, 0.04])
    slow = parasitic_drag_force(np.array([0.5, 0.0, 0.0]), areas)
    fast = parasitic_drag_force(np.array([1.0, 0.0, 0.0]), areas)
    assert slow[0] < 0.0 and np.allclose(slow[1:], 0.0)
    assert fast[0] == pytest.approx(4.0 * slow[0])
    assert fast[0] == pytest.approx(-0.5 * AIR_DENSITY * 0.02)


def test_rotor_drag_in_the_rigid_body_pushes_it_with_the_wind(model):
    """Hover thrust, a wind along +x: the body accelerates along +x by the H-forces' sum over
    m (rotor drag only), and twice as much in twice the wind."""
    profile = only(HARDWARE, rotor={'drag_coefficient': 0.06})
    draw = draw_hardware(profile, model.num_rotors, 0.0, np.random.default_rng(0))
    accelerations = []
    for wind in (1.0, 2.0):
        with HardwareRigidBodySim(model, DT, profile, draw) as sim:
            thrust = hover_thrust(model)
            sim.set_kinematic([0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0])
            sim.reset_motors(thrust)
            sim.set_wind([wind, 0.0, 0.0])
            sim.step(thrust, 2)
            accelerations.append(sim.state().acceleration)
    expected = 0.06 * np.sqrt(thrust).sum() * 1.0 / model.mass
    assert accelerations[0][0] == pytest.approx(expected, rel=0.02)
    assert accelerations[1][0] == pytest.approx(2.0 * accelerations[0][0], rel=0.02)
    assert abs(accelerations[0][1]) < 0.02 * expected


def test_a_tilted_rotor_pushes_sideways_and_a_weak_curve_gives_less_thrust(model):
    profile = only(HARDWARE, rotor={'thrust_curve_error': 0.1, 'axis_tilt_sigma': 0.05})
    draw = draw_hardware(profile, model.num_rotors, 0.03, np.random.default_rng(4))
    assert np.all(np.abs(draw.thrust_gains - 1.0) <= 0.1)
    assert np.allclose(np.linalg.norm(draw.rotor_axes, axis=1), 1.0)
    assert np.all(draw.rotor_axes[:, 2] < 1.0)
    with HardwareRigidBodySim(model, DT, profile, draw) as sim:
        thrust = hover_thrust(model)
        sim.set_kinematic([0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0])
        sim.reset_motors(thrust)
        sim.step(thrust, 2)
        assert np.allclose(sim.applied_thrust, draw.thrust_gains * thrust)
        force = (sim.applied_thrust[:, None] * draw.rotor_axes).sum(axis=0)
        acceleration = sim.state().acceleration
    assert acceleration[:2] == pytest.approx(force[:2] / model.mass, rel=0.02, abs=1e-4)
    assert np.linalg.norm(acceleration[:2]) > 0.05


def _plain_hardware_steps(sim, command, steps):
    """HardwareRigidBodySim.step's formulas written plainly, for ``steps`` physics steps: the
    checked aero functions, np.cross, np.clip, keyword arguments (the loop's speed-ups must
    not change a bit)."""
    client, body = sim._client, sim._body
    rotor, battery = sim._rotor, sim._battery
    body_from_principal = sim._body_from_principal
    for _ in range(steps):
        _, q_world_principal = pybullet.getBasePositionAndOrientation(body, physicsClientId=client)
        linear, angular = pybullet.getBaseVelocity(body, physicsClientId=client)
        world_from_principal = np.array(pybullet.getMatrixFromQuaternion(
            q_world_principal, physicsClientId=client)).reshape(3, 3)
        airspeed = world_from_principal.T @ (np.array(linear) - sim._wind)
        rates = world_from_principal.T @ np.array(angular)
        sim._thrust = sim._thrust + sim._lag_gains * (command - sim._thrust)
        static = sim._gains * sim.battery_factors * sim._thrust
        hub = airspeed + np.cross(rates, sim._rotors_p)
        axial = np.einsum('ij,ij->i', hub, sim._axes_p)
        thrust = static * inflow_thrust_factor(axial, static, sim._disc_area,
                                                rotor.inflow_sensitivity)
        forces = thrust[:, None] * sim._axes_p + rotor_drag_force(hub, thrust, sim._axes_p,
                                                                  rotor.drag_coefficient)
        drag = body_from_principal.T @ parasitic_drag_force(body_from_principal @ airspeed,
                                                            sim._drag_areas_body)
        torque = (np.cross(sim._rotors_p, forces).sum(axis=0)
                  + (sim._drag_ratios * thrust) @ sim._axes_p + np.zeros(3))
        sim._charge_used = np.minimum(1.0, sim._charge_used + (
            thrust / battery.reference_thrust) ** 1.5 * (sim.dt / battery.pack_seconds))
        pybullet.applyExternalForce(body, -1, (forces.sum(axis=0) + drag).tolist(),
                                    [0.0, 0.0, 0.0], pybullet.LINK_FRAME, physicsClientId=client)
        pybullet.applyExternalTorque(body, -1, torque.tolist(), pybullet.LINK_FRAME,
                                     physicsClientId=client)
        pybullet.stepSimulation(physicsClientId=client)


def test_the_hardware_step_is_its_formulas_bit_for_bit(model):
    """A spinning, climbing body in a wind, every hardware effect on: the physics loop (its
    constants hoisted, cross products on columns, no wrappers) moves it exactly as the plain
    formulas do, to the last bit."""
    draw = draw_hardware(HARDWARE, model.num_rotors, 0.03, np.random.default_rng(5))
    command = hover_thrust(model) * np.array([1.1, 0.9, 1.05, 0.95])
    tilt = np.array([0.05, -0.1, 0.2, 1.0]) / np.linalg.norm([0.05, -0.1, 0.2, 1.0])
    states = []
    for fast in (True, False):
        with HardwareRigidBodySim(model, DT, HARDWARE, draw) as sim:
            sim.set_kinematic([0.0, 0.0, 1.0], tilt, [0.3, -0.2, 0.4], [0.5, -0.4, 0.3])
            sim.reset_motors(hover_thrust(model))
            sim.set_wind([2.0, 1.0, -0.5])
            if fast:
                sim.step(command, 24)
            else:
                _plain_hardware_steps(sim, command, 24)
            # PyBullet's own state (RigidBodySim.state reads velocities the step records)
            pose = pybullet.getBasePositionAndOrientation(sim._body, physicsClientId=sim._client)
            velocity = pybullet.getBaseVelocity(sim._body, physicsClientId=sim._client)
            states.append(np.concatenate([*pose, *velocity, sim.battery_factors]))
    assert np.linalg.norm(states[0][7:10] - [0.3, -0.2, 0.4]) > 0.01     # it accelerated
    np.testing.assert_array_equal(states[0], states[1])


def test_a_torque_fault_turns_the_hardware_body_as_the_ideal_one(model):
    """The knock (a body torque about the CM) reaches the hardware rotors' physics too."""
    profile = only(HARDWARE)
    draw = draw_hardware(profile, model.num_rotors, 0.03, np.random.default_rng(4))
    rates = []
    for make in (lambda: RigidBodySim(model, DT, 0.03),
                 lambda: HardwareRigidBodySim(model, DT, profile, draw)):
        with make() as sim:
            thrust = hover_thrust(model)
            sim.set_kinematic([0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0])
            sim.reset_motors(thrust)
            sim.step(thrust, 12, body_torque=np.array([1.5, 0.0, 0.0]))
            rates.append(sim.state().angular_velocity)
    assert rates[0][0] > 0.1
    np.testing.assert_allclose(rates[1], rates[0], rtol=0.05, atol=1e-3)


def test_battery_sag_is_monotone_and_reaches_the_pack_figure(model):
    """A constant command on the ground: each rotor's thrust falls step after step, by
    sag_over_pack once its pack is spent (here a 1 s pack at the commanded 1 N)."""
    profile = only(HARDWARE, battery={'sag_over_pack': 0.12, 'pack_seconds': 1.0,
                                      'reference_thrust': 1.0})
    draw = draw_hardware(profile, model.num_rotors, 0.0, np.random.default_rng(0))
    command = np.full(model.num_rotors, 1.0)
    thrusts = []
    with HardwareRigidBodySim(model, DT, profile, draw) as sim:
        sim.reset_motors(command)
        for _ in range(150):
            sim.step(command, 12)
            thrusts.append(sim.applied_thrust)
    thrusts = np.array(thrusts)
    assert np.all(np.diff(thrusts, axis=0) <= 0.0)
    assert thrusts[0] == pytest.approx(np.full(model.num_rotors, 1.0), rel=0.02)
    assert thrusts[-1] == pytest.approx(np.full(model.num_rotors, 0.88), rel=1e-9)


def test_the_payload_the_calibration_cannot_know_moves_the_cm_and_the_inertia(model):
    offset = np.array([0.004, -0.003, 0.002])
    truth = perturb_payload(model, offset, 1.2, 1.0)
    share = model.payload.mass / model.mass
    assert truth.mass == model.mass
    assert np.allclose(model.gc_from_cm - truth.gc_from_cm, share * offset)
    assert np.allclose(truth.imu_positions_body, model.imu_positions_body)
    assert not np.allclose(truth.inertia, model.inertia)
    unchanged = perturb_payload(model, np.zeros(3), 1.0, 1.0)
    assert np.allclose(unchanged.inertia, model.inertia)
    assert np.allclose(unchanged.config_matrix, model.config_matrix)
    heavier = perturb_payload(model, np.zeros(3), 1.0, 1.5)
    assert heavier.mass == pytest.approx(model.mass + 0.5 * model.payload.mass)


# --- wind ---------------------------------------------------------------------------------------
def test_wind_mean_and_std_over_a_long_draw_and_seeded_repeatability():
    def wind(seed):
        return DrydenWind(0.3, 0.2, 0.1, 1.0, 0.5, 1.0, 0.05, np.random.default_rng(seed))
    model = wind(7)
    samples = model.sample(40_000)                         # 2000 s, 2000 correlation times
    along = samples @ model.along
    across = samples @ model.across
    assert along.mean() == pytest.approx(0.3, abs=0.02)
    assert abs(across.mean()) < 0.02 and abs(samples[:, 2].mean()) < 0.01
    assert along.std() == pytest.approx(0.2, rel=0.1)
    assert across.std() == pytest.approx(0.2, rel=0.1)
    assert samples[:, 2].std() == pytest.approx(0.1, rel=0.1)
    # correlated over about L / V = 1 s, not white
    lag = int(0.2 / 0.05)
    correlation = np.corrcoef(along[:-lag], along[lag:])[0, 1]
    assert correlation == pytest.approx(np.exp(-0.2), abs=0.05)
    assert np.array_equal(wind(7).sample(100), samples[:100])
    assert not np.array_equal(wind(8).sample(100), samples[:100])


# --- profile files ------------------------------------------------------------------------------
def _hardware_document():
    return yaml.safe_load(profile_path('hardware').read_text())


def test_the_shipped_profiles_load_and_ideal_is_all_off():
    assert load_sim_profile('ideal').is_ideal
    assert not HARDWARE.is_ideal
    assert HARDWARE.rotor.thrust_curve_error == 0.10


@pytest.mark.parametrize('edit, message', [
    (lambda d: d['rotor'].update(drag_coefficent=0.1),
     r"rotor: unknown key\(s\) \['drag_coefficent'\]"),
    (lambda d: d.update(extra={}), r"unknown key\(s\) \['extra'\]"),
    (lambda d: d['wind'].pop('sigma_vertical'), r'wind\.sigma_vertical: missing'),
    (lambda d: d.pop('battery'), r'battery: missing'),
    (lambda d: d['rotor'].update(axis_tilt_sigma=-0.1), r'rotor\.axis_tilt_sigma: must be'),
    (lambda d: d['rotor'].update(thrust_curve_error='big'), r'rotor\.thrust_curve_error'),
    (lambda d: d['battery'].update(sag_over_pack=1.2), r'battery\.sag_over_pack: must be below 1'),
    (lambda d: d['battery'].update(pack_seconds=0.0), r'battery\.pack_seconds: must be > 0'),
    (lambda d: d['wind'].update(advection_speed=0.1), r'wind\.advection_speed: must be at least'),
    (lambda d: d['mocap'].update(link_latency_min=0.4),
     r'mocap\.link_latency_min: must not exceed'),
    (lambda d: d['mocap'].update(burst_start_probability=1.0),
     r'mocap\.burst_start_probability: must be below 1'),
    (lambda d: d['mocap'].update(burst_mean_samples=0.5), r'mocap\.burst_mean_samples: must be'),
    (lambda d: d['mocap'].pop('link_jitter'), r'mocap\.link_jitter: missing'),
])
def test_a_bad_profile_is_refused_naming_the_key(edit, message):
    document = _hardware_document()
    edit(document)
    with pytest.raises(SimProfileError, match=message):
        profile_from_mapping(document, 'hardware.yaml')


def test_a_bad_profile_name_or_file_is_refused(tmp_path):
    with pytest.raises(SimProfileError, match="unknown sim profile 'windy'"):
        load_sim_profile('windy')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: bad\nrotor: [1, 2]\n')
    with pytest.raises(SimProfileError, match='bad.yaml'):
        load_sim_profile(bad)
    with pytest.raises(SimProfileError, match='cannot read'):
        load_sim_profile(tmp_path / 'absent.yaml')
    with pytest.raises(SimProfileError, match='bad.yaml'):
        sim_config_from_parameters({'profile': str(bad)})


# --- engine ---------------------------------------------------------------------------------------
def test_the_hardware_engine_repeats_for_a_seed_and_its_draws_come_from_it(model):
    def hover_run(seed):
        with SimulationEngine(model, SimConfig(profile=HARDWARE),
                              np.random.default_rng(seed)) as engine:
            engine.start()
            thrust = hover_thrust(engine.model)
            outputs = [engine.advance(thrust) for _ in range(30)]
            return engine, np.array([o.truth.position for o in outputs]), outputs[-1]
    engine, track, last = hover_run(3)
    again, track_again, _ = hover_run(3)
    other, track_other, _ = hover_run(4)
    assert np.array_equal(track, track_again)
    assert not np.array_equal(track, track_other)
    assert not np.allclose(engine.hardware_draw.thrust_gains, other.hardware_draw.thrust_gains)
    assert engine.model is not model and engine.model.mass == model.mass
    assert not np.allclose(last.applied_thrust, hover_thrust(engine.model))


def test_the_ideal_profile_flies_bit_for_bit_as_the_sim_without_profiles(model):
    from ufo_common.core.parameters import parameter_values
    from ufo_sim.sim_node import SimNodeConfig
    # what the sim node runs with: sim.yaml over its defaults, with profile:=ideal
    sim = sim_config_from_parameters({**parameter_values(SimNodeConfig, load_node_parameters(
        SRC / 'ufo_bringup' / 'config' / 'sim.yaml', 'sim')), 'profile': 'ideal'})
    assert sim.profile is not None and sim.profile.name == 'ideal' and not sim.hardware
    flight = FlightConfig.from_parameters(load_node_parameters(
        SRC / 'ufo_bringup' / 'config' / 'controller.yaml', 'controller'))
    mission = Mission(calibration_s=12.0, flight_s=12.0)
    runs = [fly_mission(model, MODULES, mission, np.random.default_rng(2), config, flight)
            for config in (sim, replace(sim, profile=None))]
    assert np.array_equal(runs[0].thrust, runs[1].thrust)
    assert np.array_equal(runs[0].truth, runs[1].truth)
    assert np.array_equal(runs[0].calibration.config_matrix, runs[1].calibration.config_matrix)


# --- the mocap's radio link -----------------------------------------------------------------------
def _captured_link(seed, captures=30000, rate_hz=75.0, **link):
    """A MocapLinkModel (the hardware profile's sizes unless given) after ``captures`` captures of
    a still pose; returns it and its deliveries."""
    sizes = dict(latency_s=(HARDWARE.mocap.link_latency_min, HARDWARE.mocap.link_latency_max),
                 jitter_s=HARDWARE.mocap.link_jitter,
                 burst_start_probability=HARDWARE.mocap.burst_start_probability,
                 burst_mean_samples=HARDWARE.mocap.burst_mean_samples)
    sizes.update(link)
    mocap = MocapLinkModel(rate_hz, position_noise_m=0.0, rng=np.random.default_rng(seed), **sizes)
    for k in range(captures):
        mocap.capture(k / rate_hz, np.zeros(3), [0.0, 0.0, 0.0, 1.0])
    return mocap, mocap.deliveries(np.inf)


def test_the_link_draws_one_latency_per_run_in_range_and_delivers_in_order():
    latencies = []
    for seed in range(40):
        mocap, _ = _captured_link(seed, captures=1)
        latencies.append(mocap.flight_latency_s)
    low, high = HARDWARE.mocap.link_latency_min, HARDWARE.mocap.link_latency_max
    assert low <= min(latencies) and max(latencies) <= high
    assert max(latencies) - min(latencies) > 0.5 * (high - low)      # drawn, not a constant
    _, delivered = _captured_link(7, captures=3000)
    assert np.all(np.diff([sample.stamp_s for sample in delivered]) > 0.0)


def test_the_link_delays_each_sample_by_the_run_latency_plus_jitter_fifo():
    mocap = MocapLinkModel(75.0, (0.1, 0.3), 0.01, 0.0, 1.0, 0.0, rng=np.random.default_rng(3))
    latency = mocap.flight_latency_s
    for k in range(2000):
        t = k / 75.0
        mocap.capture(t, [t, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    # each sample's delivery time within [L, L + jitter] of its capture, polled
    delivered_at = {}
    for step in range(30000):                                          # a 1 ms clock
        for sample in mocap.deliveries(step / 1000.0):
            delivered_at[sample.stamp_s] = step / 1000.0
    stamps = np.array(sorted(delivered_at))
    delays = np.array([delivered_at[stamp] for stamp in stamps]) - stamps
    assert len(stamps) == 2000 and mocap.dropped == 0
    assert delays.min() >= latency - 1e-9 and delays.max() <= latency + 0.01 + 1e-3 + 1e-9
    assert delays.std() > 0.002                                       # jitter is drawn
    arrivals = np.array([delivered_at[stamp] for stamp in stamps])
    assert np.all(np.diff(arrivals) >= 0.0)                           # FIFO


def test_the_link_loses_captures_in_bursts_of_the_configured_mean_and_fraction():
    start, mean_length = 0.02, 4.0
    mocap, delivered = _captured_link(11, burst_start_probability=start,
                                      burst_mean_samples=mean_length)
    kept = np.zeros(mocap.captured, dtype=bool)
    kept[np.rint(np.array([s.stamp_s for s in delivered]) * 75.0).astype(int)] = True
    lost_runs = np.diff(np.flatnonzero(np.diff(np.r_[False, ~kept, False].astype(int))))[::2]
    expected_fraction = start * mean_length / (1.0 + start * mean_length)
    assert mocap.dropped == (~kept).sum()
    assert mocap.dropped / mocap.captured == pytest.approx(expected_fraction, rel=0.15)
    assert lost_runs.mean() == pytest.approx(mean_length, rel=0.15)
    # the shipped sizes: 2 % of the captures, in 3-capture bursts
    mocap, _ = _captured_link(12)
    assert mocap.dropped / mocap.captured == pytest.approx(0.02, rel=0.2)


def test_the_link_repeats_for_a_seed_and_is_refused_with_bad_sizes():
    def run(seed):
        return [s.stamp_s for s in _captured_link(seed, captures=2000)[1]]
    assert run(5) == run(5) and run(5) != run(6)
    for bad, message in (({'jitter_s': -0.01}, 'jitter_s'),
                         ({'burst_start_probability': 1.0}, 'burst_start_probability'),
                         ({'burst_mean_samples': 0.5}, 'burst_mean_samples')):
        with pytest.raises(SensorConfigError, match=message):
            _captured_link(1, captures=1, **bad)


def test_the_hardware_engine_flies_the_link_and_the_ideal_one_the_per_sample_model(model):
    with SimulationEngine(model, SimConfig(profile=HARDWARE), np.random.default_rng(2)) as engine:
        ticks = [engine.start()] + [engine.advance(np.zeros(4)) for _ in range(300)]
        latency = engine.mocap_link_latency_s
    delays = np.array([tick.time_s - s.stamp_s for tick in ticks for s in tick.mocap])
    assert HARDWARE.mocap.link_latency_min <= latency <= HARDWARE.mocap.link_latency_max
    assert delays.min() >= latency - 1e-9
    assert delays.max() <= latency + HARDWARE.mocap.link_jitter + engine.tick_s + 1e-9
    with SimulationEngine(model, SimConfig(), np.random.default_rng(2)) as engine:
        assert engine.mocap_link_latency_s is None


def test_the_per_sample_mocap_model_draws_as_it_always_did():
    """SimConfig's mocap (the ideal profile's): per capture one uniform draw for the drop, then
    one for the latency, delivery held behind the previous one, then the noise: the draw order
    the figures of the ideal profile were made with, rebuilt here from the generator alone."""
    rate_hz, latency, drop, noise = 75.0, (0.1, 0.3), 0.02, 0.0005
    mocap = MocapModel(rate_hz, latency, drop, noise, rng=np.random.default_rng(9))
    reference, expected, last = np.random.default_rng(9), [], -np.inf
    for k in range(3000):
        t = k / rate_hz
        mocap.capture(t, np.zeros(3), [0.0, 0.0, 0.0, 1.0])
        if reference.random() < drop:
            continue
        last = max(t + reference.uniform(*latency), last)
        expected.append((last, t, reference.normal(0.0, noise, 3)))
    delivered = mocap.deliveries(np.inf)
    assert [s.stamp_s for s in delivered] == [t for _, t, _ in expected]
    for sample, (_, _, position) in zip(delivered, expected):
        assert np.array_equal(sample.position, position)
    # and each one arrives exactly at its held-back delivery time
    again = MocapModel(rate_hz, latency, drop, noise, rng=np.random.default_rng(9))
    for k in range(3000):
        again.capture(k / rate_hz, np.zeros(3), [0.0, 0.0, 0.0, 1.0])
    for arrival in sorted({arrival for arrival, _, _ in expected[:200]}):
        assert again.deliveries(arrival - 1e-12) == []
        assert [s.stamp_s for s in again.deliveries(arrival)] == \
            [t for held, t, _ in expected if held == arrival]
