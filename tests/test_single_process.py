"""Sim in the loop with --single-process: every node of the demo in one process (sim_graph), still
over DDS, flies the closed loop's commands, as the multi-process demo does
(tests/test_end_to_end.py)."""

import json
import os
import subprocess

import numpy as np
from graph_checks import ROOT, assert_within_a_per_cent_per_row, fly_closed_loop, rotor_thrusts


def test_the_single_process_graph_flies_like_the_multi_process_one(tmp_path):
    """demo --single-process (sim_graph): one short run meets the multi-process demo's
    tolerances above and flies the closed loop's commands within the same 0.05 N."""
    from ufo_common.bag import read_messages
    calibration_s, flight_s, seed = 10.0, 20.0, 3
    out = tmp_path / 'run'
    result = subprocess.run(
        [str(ROOT / 'scripts' / 'run'), 'ufo_sim', 'demo', '--platform', 'A',
         '--calibration-seconds', str(calibration_s), '--flight-seconds', str(flight_s),
         '--seed', str(seed), '--single-process', '--out', str(out)],
        capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['single_process'] is True
    assert [log.name for log in (out / 'logs').glob('*.log')] == ['sim_graph.log']
    assert summary['crashed'] is False
    assert summary['calibration']['position_rmse_cm'] < 0.15
    assert summary['calibration']['rotation_rmse_deg'] < 0.03
    assert summary['max_error_cm'] < 3.0
    assert summary['bag_missing_messages'] == {'/ufo/rotor_thrusts': 0,
                                               '/ufo/sim/ground_truth': 0}
    assert (out / 'calibration.mcap' / 'metadata.yaml').is_file()
    run = fly_closed_loop(calibration_s, flight_s, seed)
    stamps, thrusts = rotor_thrusts(out / 'flight.mcap')
    loop_stamps = np.round(run.thrust[:, 0] * 1e9).astype(np.int64)
    common, loop_rows, bag_rows = np.intersect1d(loop_stamps, stamps, return_indices=True)
    assert common.size > 0.95 * loop_stamps.size
    assert np.max(np.abs(run.thrust[loop_rows, 1:] - thrusts[bag_rows])) < 0.05
    published = read_messages(out / 'flight.mcap', ['/ufo/config_matrix'])['/ufo/config_matrix']
    assert_within_a_per_cent_per_row(published[0][1].matrix, run.calibration.config_matrix)


def test_the_demo_flies_the_algorithm_and_model_error_flags_as_the_closed_loop(tmp_path):
    """demo --algorithm se3 --a-hat-error 0.2 (single process): the calibration node publishes
    the A-hat the closed loop perturbs for the seed, and the controller flies the SE(3)
    baseline's commands of the closed loop with the same flags within 0.05 N."""
    from ufo_common.bag import read_messages
    from ufo_estimation.core.model_error import ModelError
    calibration_s, flight_s, seed = 10.0, 20.0, 3
    out = tmp_path / 'run'
    result = subprocess.run(
        [str(ROOT / 'scripts' / 'run'), 'ufo_sim', 'demo', '--platform', 'A',
         '--calibration-seconds', str(calibration_s), '--flight-seconds', str(flight_s),
         '--seed', str(seed), '--single-process', '--algorithm', 'se3', '--a-hat-error', '0.2',
         '--out', str(out)],
        capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert (summary['algorithm'], summary['a_hat_error']) == ('se3', 0.2)
    assert summary['crashed'] is False
    run = fly_closed_loop(calibration_s, flight_s, seed, algorithm='se3',
                          model_error=ModelError(a_hat=0.2, seed=seed))
    published = read_messages(out / 'flight.mcap', ['/ufo/config_matrix'])['/ufo/config_matrix']
    assert_within_a_per_cent_per_row(published[0][1].matrix, run.calibration.config_matrix)
    stamps, thrusts = rotor_thrusts(out / 'flight.mcap')
    loop_stamps = np.round(run.thrust[:, 0] * 1e9).astype(np.int64)
    common, loop_rows, bag_rows = np.intersect1d(loop_stamps, stamps, return_indices=True)
    assert common.size > 0.95 * loop_stamps.size
    assert np.max(np.abs(run.thrust[loop_rows, 1:] - thrusts[bag_rows])) < 0.05
