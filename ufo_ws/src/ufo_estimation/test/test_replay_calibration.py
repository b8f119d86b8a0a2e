"""scripts/replay_calibration.sh: a recorded calibration through the live imu_aggregator and
calibration nodes (real processes, real DDS) gives calibrate_bag's result on the same bag."""

import subprocess
from pathlib import Path

import numpy as np
import pytest

from ufo_estimation import calibrate_bag
from ufo_estimation.core.calibration_io import read_calibration

from . import imu_bags, synthetic

REPO = Path(__file__).resolve().parents[4]
MODULES_FILE = REPO / 'ufo_ws' / 'src' / 'ufo_bringup' / 'config' / 'modules_paper.yaml'
SCRIPT = REPO / 'scripts' / 'replay_calibration.sh'
SPIN = 'cw,ccw,cw,ccw,cw'
ERRORS = synthetic.ImuErrors(
    gyro_noise_std=synthetic.MPU9250_GYRO_NOISE_STD,
    accel_noise_std=synthetic.MPU9250_ACCEL_NOISE_STD,
    gyro_bias=np.deg2rad(1.0), accel_bias=0.4, scale_factor=0.015, max_delay_s=0.005)


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """12 s of six module IMUs with hardware errors, each sampled at its own phase (+-4 ms)."""
    platform = synthetic.random_platform(np.random.default_rng(31), num_propelling=5)
    recording = synthetic.simulate_recording(platform, np.random.default_rng(32),
                                             duration_s=12.0, errors=ERRORS)
    phases = np.random.default_rng(33).uniform(-0.004, 0.004, 6)
    return imu_bags.write_imu_bag(tmp_path_factory.mktemp('bags') / 'calibration.mcap',
                                  imu_bags.recording_streams(recording, 1000.0 + phases))


def replay(*args):
    return subprocess.run([str(SCRIPT), *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def test_the_replay_through_the_nodes_matches_calibrate_bag_to_a_tenth_of_a_millimetre(
        tmp_path, bag):
    offline, live = tmp_path / 'calibrate_bag.yaml', tmp_path / 'replay.yaml'
    assert calibrate_bag.main([str(bag), '--modules', str(MODULES_FILE), '--spin', SPIN,
                               '--output', str(offline)]) == 0
    result = replay(bag, MODULES_FILE, live, '--spin', SPIN, '--rate', '2')
    assert result.returncode == 0, result.stderr
    assert f'calibration written to {live}' in result.stdout
    expected, got = read_calibration(offline), read_calibration(live)
    assert np.max(np.abs(got.positions - expected.positions)) < 1e-4
    assert np.max(np.abs(got.config_matrix - expected.config_matrix)) < 1e-6 * np.max(
        np.abs(expected.config_matrix))
    assert got.mass == pytest.approx(expected.mass, abs=1e-9)
    # An existing result is kept without --force.
    before = live.read_text()
    refused = replay(bag, MODULES_FILE, live, '--spin', SPIN)
    assert refused.returncode == 2
    assert refused.stderr.strip() == (f'replay_calibration: {live}: exists; pass --force to '
                                      f'replace it')
    assert live.read_text() == before


def test_bad_input_is_one_line_and_leaves_no_file(tmp_path, bag):
    out = tmp_path / 'out.yaml'
    for args, expected in [
            ((tmp_path / 'missing', MODULES_FILE, out), 'no such bag directory'),
            ((bag, tmp_path / 'missing.yaml', out), 'no such modules file'),
            ((bag, MODULES_FILE, tmp_path / 'no' / 'out.yaml'), 'does not exist'),
            ((bag, MODULES_FILE), 'expected BAG MODULES.yaml OUT.yaml, got 2 arguments')]:
        result = replay(*args)
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1, result.stderr
        assert lines[0].startswith('replay_calibration: ') and expected in lines[0]
    # A node that refuses its parameters ends the replay with its own line (no spin list).
    result = replay(bag, MODULES_FILE, out)
    assert result.returncode == 1
    assert 'the calibration node exited: calibration: spin: not given' in result.stderr
    assert not out.exists()
