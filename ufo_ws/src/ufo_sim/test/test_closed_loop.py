"""The ROS-free closed loop: calibrates, flies the demo's mission, repeats exactly for a seed."""

from pathlib import Path

import numpy as np
import pytest
from ufo_control.core.flight import FlightConfig
from ufo_common.core.modules import load_modules
from ufo_common.core.stamps import message_time
from ufo_common.core.yaml_files import load_node_parameters

from ufo_sim.core.closed_loop import fly_mission
from ufo_sim.core.engine import sim_config_from_parameters
from ufo_sim.core.mission import Mission, MissionError
from ufo_sim.core.platform import build_model, load_platform, paper_platform_path

SRC = Path(__file__).resolve().parents[2]
MODULES = load_modules(SRC / 'ufo_bringup' / 'config' / 'modules_paper.yaml')
# The ideal profile: the figures asserted here are its own.
SIM = sim_config_from_parameters({**load_node_parameters(
    SRC / 'ufo_bringup' / 'config' / 'sim.yaml', 'sim'), 'profile': 'ideal'})
FLIGHT = FlightConfig.from_parameters(load_node_parameters(
    SRC / 'ufo_bringup' / 'config' / 'controller.yaml', 'controller'))
MISSION = Mission(calibration_s=12.0, flight_s=22.0)


@pytest.fixture(scope='module')
def model():
    return build_model(load_platform(paper_platform_path('A')), MODULES)


@pytest.fixture(scope='module')
def run(model):
    return fly_mission(model, MODULES, MISSION, np.random.default_rng(5), SIM, FLIGHT)


def test_it_calibrates_takes_off_and_holds_the_hover_point(run, model):
    errors = np.linalg.norm(run.calibration.positions - model.imu_positions_body, axis=1)
    assert np.sqrt(np.mean(errors ** 2)) < 0.01
    assert [c[1:3] for c in run.commands] == [('arm', True), ('takeoff', True), ('land', True)]
    hovering = (run.truth[:, 0] > MISSION.takeoff_s + 5.0) & (run.truth[:, 0] < MISSION.land_s)
    assert hovering.sum() > 100
    assert np.max(np.abs(run.truth[hovering, 3] - 0.8)) < 0.05
    assert np.max(np.linalg.norm(run.truth[hovering, 1:3], axis=1)) < 0.05
    # one command per tick, zero before take-off and after landing
    assert run.thrust.shape == (round(MISSION.end_s * 150) + 1, 1 + model.num_rotors)
    assert not run.thrust[run.thrust[:, 0] < MISSION.takeoff_s, 1:].any()
    assert np.all(run.thrust[hovering.nonzero()[0][0] * 3, 1:] > 0)


def test_the_same_seed_repeats_bit_for_bit_and_another_does_not(run, model):
    again = fly_mission(model, MODULES, MISSION, np.random.default_rng(5), SIM, FLIGHT)
    assert np.array_equal(again.thrust, run.thrust)
    other = fly_mission(model, MODULES, MISSION, np.random.default_rng(6), SIM, FLIGHT)
    assert not np.array_equal(other.thrust, run.thrust)


def test_bad_missions_and_stamps():
    with pytest.raises(MissionError, match='calibration_s'):
        Mission(calibration_s=0.0)
    with pytest.raises(MissionError, match='flight_s'):
        Mission(flight_s=5.0)
    assert message_time(15.8) == 15 + 800_000_000 * 1e-9
