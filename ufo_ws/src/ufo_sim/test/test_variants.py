"""The algorithms and model errors of issue 9's flags (ufo_sim.core.variants,
ufo_estimation.core.model_error) in the ROS-free closed loop: each algorithm flies what it says,
the model errors change the A-hat flown and nothing else of the run."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from ufo_control.core.config_matrix import mass_from_a_hat
from ufo_control.core.controller import ControllerGains
from ufo_control.core.flight import FlightConfig
from ufo_common.core.modules import load_modules
from ufo_common.core.yaml_files import load_node_parameters
from ufo_estimation.core.calibration import CalibrationOptions
from ufo_estimation.core.model_error import ModelError

from ufo_sim.core.closed_loop import fly_mission
from ufo_sim.core.engine import sim_config_from_parameters
from ufo_sim.core.mission import Mission
from ufo_sim.core.platform import build_model, load_platform, paper_platform_path
from ufo_sim.core.variants import AlgorithmError, algorithm_settings, changed_parameters

CONFIG = Path(__file__).resolve().parents[2] / 'ufo_bringup' / 'config'
MODULES = load_modules(CONFIG / 'modules_paper.yaml')
# The ideal profile: the figures asserted here are its own.
SIM = sim_config_from_parameters({**load_node_parameters(CONFIG / 'sim.yaml', 'sim'),
                                  'profile': 'ideal'})
FLIGHT = FlightConfig.from_parameters(load_node_parameters(CONFIG / 'controller.yaml',
                                                           'controller'))
MISSION = Mission(calibration_s=10.0, flight_s=20.0)
SEED = 3


def test_each_algorithm_changes_only_what_makes_it_that_algorithm():
    ours = algorithm_settings('ufo', FLIGHT, CalibrationOptions())
    assert ours.flight_config is FLIGHT and ours.calibration_options == CalibrationOptions()
    paper = algorithm_settings('paper', FLIGHT, CalibrationOptions(gyro_lowpass_hz=5.0))
    assert paper.calibration_options == CalibrationOptions.paper(gyro_lowpass_hz=5.0)
    assert paper.accept_poor_fit and not ours.accept_poor_fit
    assert paper.flight_config == replace(FLIGHT, gains=ControllerGains.hover(),
                                          allocation='clip', position_source='mocap',
                                          takeoff_wait_error_m=0.0)
    no_adaptation = replace(FLIGHT, gains=replace(FLIGHT.gains, lambda_z=0.0, lambda_phi=0.0,
                                                  lambda_theta=0.0, lambda_psi=0.0))
    ablation = algorithm_settings('paper', no_adaptation, CalibrationOptions())
    assert ablation.flight_config.gains == replace(ControllerGains.hover(), lambda_z=0.0,
                                                   lambda_phi=0.0, lambda_theta=0.0,
                                                   lambda_psi=0.0)   # the paper's Lambda = 0
    se3 = algorithm_settings('se3', FLIGHT, CalibrationOptions())
    assert changed_parameters(se3.flight_config, FLIGHT) == {'algorithm': 'se3'}
    assert se3.calibration_options == CalibrationOptions()
    with pytest.raises(AlgorithmError, match="algorithm: one of ufo, paper, se3, got 'pid'"):
        algorithm_settings('pid', FLIGHT, CalibrationOptions())


@pytest.fixture(scope='module')
def model():
    return build_model(load_platform(paper_platform_path('A')), MODULES)


def fly(model, **kwargs):
    return fly_mission(model, MODULES, MISSION, np.random.default_rng(SEED), SIM, FLIGHT,
                       **kwargs)


@pytest.fixture(scope='module')
def ours(model):
    return fly(model)


def hover_error_cm(run) -> float:
    """Largest distance from the hover point over the last 5 s before the landing, cm."""
    t = run.truth[:, 0]
    window = (t > MISSION.land_s - 5.0) & (t < MISSION.land_s)
    return 100.0 * np.max(np.linalg.norm(run.truth[window, 1:4] - [0.0, 0.0, 0.8], axis=1))


@pytest.mark.parametrize('algorithm', ['paper', 'se3'])
def test_every_algorithm_takes_off_with_its_own_calibration_and_commands(model, ours, algorithm):
    run = fly(model, algorithm=algorithm)
    assert [c[1:3] for c in run.commands[:2]] == [('arm', True), ('takeoff', True)]
    if algorithm == 'se3':
        assert run.commands[2][1:3] == ('land', True) and hover_error_cm(run) < 5.0
    # The paper's algorithm is not asked to hover: its line fit through the sim's 100-300 ms
    # delayed mocap loses the vehicle within seconds (docs/sim_profiles.md, "Algorithms and
    # model errors").
    assert not np.array_equal(run.thrust, ours.thrust)
    estimated_biases = bool(np.any(run.calibration.accel_biases))
    assert estimated_biases == (algorithm != 'paper')     # the paper's plain equations


def test_the_model_errors_change_the_a_hat_flown_and_not_the_sim(model, ours):
    run = fly(model, model_error=ModelError(a_hat=0.2, seed=SEED))
    ratio = run.calibration.config_matrix / ours.calibration.config_matrix
    np.testing.assert_allclose(np.abs(ratio - 1.0), 0.2, rtol=1e-9)
    # the same sim: the calibration window's thrusts (zeros) and truth are the same samples
    before = run.truth[:, 0] < MISSION.takeoff_s
    assert np.array_equal(run.truth[before], ours.truth[before])
    assert hover_error_cm(run) < 10.0
    low = fly(model, model_error=ModelError(payload_guess=-0.4))
    drop = 0.4 * MODULES.estimated_payload_mass(model.num_rotors)
    assert low.calibration.mass == pytest.approx(ours.calibration.mass - drop, abs=1e-9)
    assert mass_from_a_hat(low.calibration.config_matrix) < mass_from_a_hat(
        ours.calibration.config_matrix)


def test_the_paper_s_helix_flies_its_position_loop_without_our_extensions():
    """The trajectory file's gains are ours (a stiffer position loop, the rotor drag estimated);
    the paper's algorithm on the helix keeps only the paper's trajectory gains."""
    trajectory = FlightConfig.from_parameters({
        **load_node_parameters(CONFIG / 'controller.yaml', 'controller'),
        **load_node_parameters(CONFIG / 'controller_trajectory.yaml', 'controller')})
    assert trajectory.gains.rotor_drag_estimation_s > 0.0
    paper = algorithm_settings('paper', trajectory, CalibrationOptions()).flight_config.gains
    hover = ControllerGains.hover()
    assert (paper.k, paper.k_d, paper.k_p) == (hover.k, hover.k_d, hover.k_p)
    assert paper.rotor_drag == paper.rotor_drag_estimation_s == paper.observer_xy == 0.0
    assert (paper.k_phi, paper.lambda_theta) == (trajectory.gains.k_phi,
                                                 trajectory.gains.lambda_theta)
