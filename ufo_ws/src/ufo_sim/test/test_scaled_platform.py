"""Scaled platforms: Froude scaling's invariants, seeded draws, bad input, a 0.03 kg flight."""

from pathlib import Path

import numpy as np
import pytest
from ufo_common.core.constants import GRAVITY
from ufo_common.core.modules import load_modules
from ufo_common.core.yaml_files import load_node_parameters
from ufo_control.core.flight import FlightConfig

from ufo_sim.core.closed_loop import fly_mission
from ufo_sim.core.engine import sim_config_from_parameters
from ufo_sim.core.mission import Mission
from ufo_sim.core.platform import MODULE_BOX_HALF_EXTENTS, build_model, load_platform
from ufo_sim.core.profiles import load_sim_profile
from ufo_sim.core.random_platform import random_platform
from ufo_sim.core.scaled_platform import (ScaledPlatformError, scaled_modules, scaled_profile,
                                          scaled_setup, scaled_vehicle)

SRC = Path(__file__).resolve().parents[2]
MODULES = load_modules(SRC / 'ufo_bringup' / 'config' / 'modules_paper.yaml')
TAU_S = 0.03


@pytest.mark.parametrize('mass_kg, rotors', [(0.03, 4), (0.5, 4), (3.0, 6)])
def test_a_draw_has_the_mass_asked_and_its_modules_scaled(mass_kg, rotors):
    vehicle = scaled_vehicle(np.random.default_rng(2), mass_kg, MODULES, TAU_S)
    scale = vehicle.length_scale
    assert vehicle.model.num_rotors == rotors
    assert vehicle.mass_kg == pytest.approx(mass_kg, rel=1e-4)
    assert vehicle.model.config_matrix.shape == (4, rotors)
    np.testing.assert_allclose(vehicle.model.module_box_half_extents,
                               np.array(MODULE_BOX_HALF_EXTENTS) * scale)
    arm = abs(vehicle.modules.propelling.mount_offset[0])
    assert arm == pytest.approx(abs(MODULES.propelling.mount_offset[0]) * scale)
    assert vehicle.motor_time_constant_s == pytest.approx(TAU_S * np.sqrt(scale))


def test_a_micro_vehicle_is_crazyflie_sized():
    vehicle = scaled_vehicle(np.random.default_rng(1), 0.03, MODULES, TAU_S)
    profile = scaled_profile(load_sim_profile('hardware'), vehicle.length_scale)
    assert 0.03 < profile.rotor.disc_diameter < 0.07            # Crazyflie: 45 mm propellers
    assert 0.02 < abs(vehicle.modules.propelling.mount_offset[0]) < 0.06   # its arms: 46 mm


def test_froude_scaling_keeps_thrust_to_weight_accelerations_and_time_ratios():
    seed, mass_kg = 4, 0.2
    vehicle = scaled_vehicle(np.random.default_rng(seed), mass_kg, MODULES, TAU_S)
    reference = build_model(load_platform(random_platform(np.random.default_rng(seed), 4,
                                                          MODULES)), MODULES)
    scale, model = vehicle.length_scale, vehicle.model
    assert scale == pytest.approx((mass_kg / reference.mass) ** (1 / 3), rel=1e-4)
    module = vehicle.modules.propelling
    assert module.max_thrust / (module.mass * GRAVITY) == pytest.approx(
        MODULES.propelling.max_thrust / (MODULES.propelling.mass * GRAVITY))
    assert model.max_thrust.sum() / model.mass == pytest.approx(
        reference.max_thrust.sum() / reference.mass, rel=1e-4)
    np.testing.assert_allclose(model.inertia, reference.inertia * scale ** 5, rtol=1e-3,
                               atol=1e-9)
    # A's thrust row (1/m) times the scaled thrusts: the same accelerations; its torque rows
    # (I^-1 r, ~ L^-4) times thrusts (L^3): angular accelerations ~ 1/L = 1/time^2
    np.testing.assert_allclose(model.config_matrix[0] * module.max_thrust,
                               reference.config_matrix[0] * MODULES.propelling.max_thrust,
                               rtol=1e-3)
    np.testing.assert_allclose(model.config_matrix[1:] * module.max_thrust * scale,
                               reference.config_matrix[1:] * MODULES.propelling.max_thrust,
                               rtol=2e-3, atol=1e-6)
    # the rotor drag's mass-normalised rate k_H sqrt(T) / m goes as 1 / time = L^-0.5
    hardware = load_sim_profile('hardware')
    small = scaled_profile(hardware, scale)
    rate = small.rotor.drag_coefficient * np.sqrt(module.max_thrust) / module.mass
    reference_rate = (hardware.rotor.drag_coefficient * np.sqrt(MODULES.propelling.max_thrust)
                      / MODULES.propelling.mass)
    assert rate == pytest.approx(reference_rate / np.sqrt(scale))
    assert small.imu_vibration.reference_thrust / module.max_thrust == pytest.approx(
        hardware.imu_vibration.reference_thrust / MODULES.propelling.max_thrust)
    assert small.wind == hardware.wind and small.mocap == hardware.mocap


def test_same_seed_same_vehicle_another_seed_another():
    first = scaled_vehicle(np.random.default_rng(3), 0.1, MODULES, TAU_S)
    again = scaled_vehicle(np.random.default_rng(3), 0.1, MODULES, TAU_S)
    other = scaled_vehicle(np.random.default_rng(4), 0.1, MODULES, TAU_S)
    assert first.platform == again.platform
    np.testing.assert_array_equal(first.model.config_matrix, again.model.config_matrix)
    assert other.platform != first.platform


@pytest.mark.parametrize('mass_kg', [0.0, -1.0, 50.0, float('nan'), True, '1'])
def test_bad_masses_are_named(mass_kg):
    with pytest.raises(ScaledPlatformError, match='mass_kg'):
        scaled_vehicle(np.random.default_rng(0), mass_kg, MODULES, TAU_S)


@pytest.mark.parametrize('scale', [0.0, -0.5, float('inf'), False])
def test_bad_length_scales_are_named(scale):
    with pytest.raises(ValueError, match='length_scale'):
        scaled_modules(MODULES, scale)
    with pytest.raises(ScaledPlatformError, match='length_scale'):
        scaled_profile(load_sim_profile('hardware'), scale)


def test_a_30_gram_vehicle_flies_the_shipped_config_under_the_hardware_profile():
    sim = sim_config_from_parameters(
        {**load_node_parameters(SRC / 'ufo_bringup' / 'config' / 'sim.yaml', 'sim'),
         'profile': 'hardware'})
    modules, model, sim = scaled_setup(1, 0.03, MODULES, sim)
    assert model.mass == pytest.approx(0.03, rel=1e-4) and sim.profile.rotor.disc_diameter < 0.07
    flight = FlightConfig.from_parameters(load_node_parameters(
        SRC / 'ufo_bringup' / 'config' / 'controller.yaml', 'controller'))
    mission = Mission(calibration_s=12.0, flight_s=22.0)
    run = fly_mission(model, modules, mission, np.random.default_rng(1), sim, flight)
    summary = run.summary()
    assert not summary['crashed']
    assert summary['max_error_cm'] < 10.0
