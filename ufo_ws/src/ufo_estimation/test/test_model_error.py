"""Known model errors (issue 9): the A-hat error's signs and sizes from its own seeded stream,
the payload guess scaled, nothing changed at 0, out-of-range fractions refused naming them."""

from pathlib import Path

import numpy as np
import pytest
from ufo_common.core.modules import load_modules

from ufo_estimation.core.calibration import CalibrationResult, configuration_matrix
from ufo_estimation.core.calibration.geometry import platform_dynamics
from ufo_estimation.core.model_error import (ModelError, ModelErrorError, a_hat_error_rng,
                                             perturb_a_hat, with_a_hat_error,
                                             with_payload_guess_error)

from . import synthetic

MODULES = load_modules(Path(__file__).resolve().parents[2] / 'ufo_bringup' / 'config'
                       / 'modules_paper.yaml')
A_HAT = np.array([[0.74, 0.74, 0.74, 0.74],
                  [9.17, -9.17, -9.17, 9.17],
                  [9.17, 9.17, -9.17, -9.17],
                  [0.47, -0.47, 0.47, -0.47]])


def test_every_entry_is_off_by_the_fraction_with_signs_from_the_seed():
    perturbed = perturb_a_hat(A_HAT, 0.2, a_hat_error_rng(1))
    ratio = perturbed / A_HAT
    np.testing.assert_allclose(np.abs(ratio - 1.0), 0.2)
    signs = np.sign(ratio - 1.0)
    assert (signs > 0).any() and (signs < 0).any()
    again = perturb_a_hat(A_HAT, 0.2, a_hat_error_rng(1))
    assert np.array_equal(again, perturbed)
    other = perturb_a_hat(A_HAT, 0.2, a_hat_error_rng(2))
    assert not np.array_equal(other, perturbed)
    # the same signs at another size
    np.testing.assert_array_equal(
        np.sign(perturb_a_hat(A_HAT, 0.5, a_hat_error_rng(1)) / A_HAT - 1.0), signs)


def test_the_error_has_its_own_stream_and_zero_is_no_change():
    # the run's Generator (default_rng(seed)) is not the error's: its draws stay the same
    run = np.random.default_rng(1)
    first = run.integers(0, 2, size=A_HAT.shape)
    assert not np.array_equal(first, a_hat_error_rng(1).integers(0, 2, size=A_HAT.shape))
    rng = a_hat_error_rng(3)
    assert np.array_equal(perturb_a_hat(A_HAT, 0.0, rng), A_HAT)
    assert rng.integers(0, 2 ** 31) == a_hat_error_rng(3).integers(0, 2 ** 31)  # drew nothing
    assert ModelError().modules(MODULES) is MODULES


def test_a_calibration_keeps_its_geometry_and_flies_the_perturbed_a_hat():
    rng = np.random.default_rng(5)
    platform = synthetic.random_platform(rng, 4)
    drag = np.array([0.016, -0.016, 0.016, -0.016])
    inertia = np.diag([1.1e-2, 1.0e-2, 1.9e-2])
    result = CalibrationResult(
        positions=platform.positions, rotations=platform.rotations, mass=1.15, inertia=inertia,
        config_matrix=configuration_matrix(platform.positions[1:], drag, 1.15, inertia),
        drag_torque_ratios=drag, max_thrust=np.full(4, 6.5),
        excitation_rad_s=np.array([0.9, 1.1, 1.0]), position_sigma=np.full(5, 1e-4),
        accel_biases=np.zeros((5, 3)), gyro_biases=np.zeros((5, 3)),
        accel_residual_rms=0.04, gyro_residual_rms=0.002)
    error = ModelError(a_hat=0.2, seed=7)
    flown = error.calibration(result)
    np.testing.assert_array_equal(flown.config_matrix, perturb_a_hat(
        result.config_matrix, 0.2, a_hat_error_rng(7)))
    assert np.array_equal(flown.positions, result.positions) and flown.mass == result.mass
    assert with_a_hat_error(result, 0.0, 7) is result


def test_the_payload_guess_is_scaled_in_either_form():
    low = with_payload_guess_error(MODULES, -0.4)
    assert low.estimated_payload_mass(4) == pytest.approx(0.6 * MODULES.estimated_payload_mass(4))
    assert low.control == MODULES.control and low.propelling == MODULES.propelling
    given = with_payload_guess_error(
        type(MODULES)(MODULES.control, MODULES.propelling, 0.5, None, MODULES.spin), 1.0)
    assert given.payload_mass_guess == pytest.approx(1.0)
    # the calibration's mass is built on the guess
    positions = np.array([[0.0, 0.0, 0.0], [0.2, 0.2, 0.0], [-0.2, 0.2, 0.0],
                          [-0.2, -0.2, 0.0], [0.2, -0.2, 0.0]])
    rotations = np.repeat(np.eye(3)[None], 5, axis=0)
    drag = np.array([0.016, -0.016, 0.016, -0.016])
    mass = platform_dynamics(positions, rotations, MODULES, drag)[0]
    low_mass = platform_dynamics(positions, rotations, low, drag)[0]
    assert mass - low_mass == pytest.approx(0.4 * MODULES.estimated_payload_mass(4))


@pytest.mark.parametrize('kwargs, match', [
    ({'a_hat': -0.1}, r'a_hat_error: must be in \[0, 0.9\], got -0.1'),
    ({'a_hat': 0.95}, 'a_hat_error'),
    ({'a_hat': float('nan')}, 'a_hat_error: expected a finite number'),
    ({'payload_guess': -1.0}, r'payload_guess_error: must be in \(-1, 10\), got -1'),
    ({'payload_guess': 10.0}, 'payload_guess_error'),
    ({'payload_guess': '0.1'}, 'payload_guess_error: expected a finite number'),
    ({'seed': -1}, 'seed'),
])
def test_out_of_range_errors_are_refused_naming_them(kwargs, match):
    with pytest.raises(ModelErrorError, match=match):
        ModelError(**kwargs)
