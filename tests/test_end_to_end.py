"""Sim in the loop: the real demo (its node processes over DDS, PyBullet) on a short mission
(tests/test_single_process.py: the demo with every node in one process)."""

import json
import os
import subprocess

import numpy as np
import pytest
from graph_checks import ROOT, assert_within_a_per_cent_per_row, fly_closed_loop, rotor_thrusts


DEMO_ARGS = ['--platform', 'A', '--calibration-seconds', '20', '--flight-seconds', '30',
             '--seed', '3']


def run_demo(out):
    return subprocess.run([str(ROOT / 'scripts' / 'run'), 'ufo_sim', 'demo', *DEMO_ARGS,
                           '--out', str(out)],
                          capture_output=True, text=True, timeout=600, env=dict(os.environ))


@pytest.fixture(scope='module')
def short_demo(tmp_path_factory):
    out = tmp_path_factory.mktemp('demo') / 'run'
    return out, run_demo(out)


def test_demo_exits_cleanly_and_reports(short_demo):
    out, result = short_demo
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['platform'] == 'A'
    assert summary['crashed'] is False
    assert summary['real_time_factor'] > 0.0       # reported (its size is the benchmarks')
    for name in ('position.png', 'error.png', 'lyapunov.png', 'calibration.yaml'):
        assert (out / name).stat().st_size > 0, name


def test_demo_calibrates_and_stays_near_the_setpoint(short_demo):
    out, result = short_demo
    summary = json.loads((out / 'summary.json').read_text())
    # A few times what this run gives (0.038 cm, 0.005 deg): a module subscription matched late
    # costs the window a few samples (docs/determinism.md)
    assert summary['calibration']['position_rmse_cm'] < 0.15
    assert summary['calibration']['rotation_rmse_deg'] < 0.03
    # 8 s after the take-off command until landing: within 3 cm of the setpoint throughout
    # (platform A under the default hardware profile: 1.6 cm here; 0.7 cm under ideal)
    assert summary['max_error_cm'] < 3.0


def test_demo_bag_is_complete(short_demo):
    from rosbags.rosbag2 import Reader
    out, _ = short_demo
    with Reader(out / 'flight.mcap') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    for topic in ('/ufo/sim/ground_truth', '/ufo/mocap/pose', '/ufo/rotor_thrusts',
                  '/ufo/controller/state'):
        assert counts.get(topic, 0) > 100, (topic, counts)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['bag_missing_messages'] == {'/ufo/rotor_thrusts': 0,
                                               '/ufo/sim/ground_truth': 0}


def test_a_second_run_with_the_same_seed_repeats(short_demo, tmp_path):
    out, _ = short_demo
    again = tmp_path / 'again'
    assert run_demo(again).returncode == 0
    first, second = (json.loads((d / 'summary.json').read_text()) for d in (out, again))
    for timing in ('real_time_factor', 'wall_seconds'):
        first.pop(timing), second.pop(timing)
    # The same calibration: byte for byte when every node matched the sim's writers in time
    # (the sim's discovery_settle); a later match costs the window a few samples
    # (docs/determinism.md).
    from ufo_estimation.core.calibration_io import read_calibration
    calibrations = [read_calibration(d / 'calibration.yaml') for d in (out, again)]
    assert np.max(np.abs(calibrations[0].positions - calibrations[1].positions)) < 5e-4
    assert_within_a_per_cent_per_row(calibrations[0].config_matrix, calibrations[1].config_matrix)
    # Every command of the flight, tick by tick. Bit for bit when DDS delivers every mocap sample
    # to the controller; on a loaded machine it can lose one in a few thousand
    # (docs/determinism.md): nine runs at once on two cores differed by 3.3 mN at most, against the
    # 2.4 N of hover thrust and the 0.05 N asserted here.
    (stamps, thrusts), (stamps_again, thrusts_again) = (
        rotor_thrusts(d / 'flight.mcap') for d in (out, again))
    common, first_rows, second_rows = np.intersect1d(stamps, stamps_again, return_indices=True)
    assert common.size > 0.95 * max(stamps.size, stamps_again.size)
    assert np.max(np.abs(thrusts[first_rows] - thrusts_again[second_rows])) < 0.05
    for key in ('platform', 'seed', 'crashed', 'calibration', 'num_rotors', 'mass_kg'):
        assert first[key] == second[key], key
    assert abs(first['max_error_cm'] - second['max_error_cm']) < 0.05


def test_the_ros_free_closed_loop_flies_the_demo_like_the_graph(short_demo):
    """ufo_sim.core.closed_loop drives the nodes' cores without DDS (for sweeps): same config
    files, same seed, the same commands as the graph within 0.05 N."""
    out, _ = short_demo
    run = fly_closed_loop(20.0, 30.0, 3)
    stamps, thrusts = rotor_thrusts(out / 'flight.mcap')
    loop_stamps = np.round(run.thrust[:, 0] * 1e9).astype(np.int64)
    common, loop_rows, bag_rows = np.intersect1d(loop_stamps, stamps, return_indices=True)
    assert common.size > 0.95 * loop_stamps.size      # the recorder may match a moment late
    assert np.max(np.abs(run.thrust[loop_rows, 1:] - thrusts[bag_rows])) < 0.05
    from ufo_common.bag import read_messages
    published = read_messages(out / 'flight.mcap', ['/ufo/config_matrix'])['/ufo/config_matrix']
    # The same calibration to within a per cent: a module subscription that matched the sim
    # late costs the graph's aggregator a few samples the loop has.
    assert_within_a_per_cent_per_row(published[0][1].matrix, run.calibration.config_matrix)


def test_the_demo_calibration_replayed_through_the_live_nodes_matches_calibrate_bag(short_demo,
                                                                                     tmp_path):
    """scripts/replay_calibration.sh on the demo's own calibration.mcap: the aggregator and
    calibration nodes fed by the bag player give calibrate_bag's result within 0.1 mm."""
    from ufo_estimation import calibrate_bag
    from ufo_estimation.core.calibration_io import read_calibration
    from ufo_sim.core.platform import load_platform, paper_platform_path
    out, _ = short_demo
    modules = ROOT / 'ufo_ws' / 'src' / 'ufo_bringup' / 'config' / 'modules_paper.yaml'
    spin = ','.join(load_platform(paper_platform_path('A')).spins)
    offline, live = tmp_path / 'calibrate_bag.yaml', tmp_path / 'replay.yaml'
    assert calibrate_bag.main([str(out / 'calibration.mcap'), '--modules', str(modules),
                               '--spin', spin, '--output', str(offline)]) == 0
    replay = subprocess.run([str(ROOT / 'scripts' / 'replay_calibration.sh'),
                             str(out / 'calibration.mcap'), str(modules), str(live),
                             '--spin', spin, '--rate', '2'],
                            capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert replay.returncode == 0, replay.stderr[-2000:]
    expected, got = read_calibration(offline), read_calibration(live)
    assert np.max(np.abs(got.positions - expected.positions)) < 1e-4
    assert np.max(np.abs(got.config_matrix - expected.config_matrix)) < 1e-6 * np.max(
        np.abs(expected.config_matrix))
