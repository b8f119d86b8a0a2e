"""What the graph-level tests share: the demo's mission in the ROS-free closed loop, the commands
of a flight bag, and the per-row comparison of configuration matrices."""

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def assert_within_a_per_cent_per_row(config_matrix, reference):
    """Every entry of a configuration matrix (4, N) within 1 % of its row's largest magnitude in
    ``reference``: A's rows differ 25-fold in scale (A: the mass row about 1, the torque rows
    about 26), so one absolute tolerance would be loose on one and tight on another."""
    config_matrix = np.asarray(config_matrix, dtype=float).reshape(4, -1)
    reference = np.asarray(reference, dtype=float).reshape(4, -1)
    scale = np.abs(reference).max(axis=1, keepdims=True)
    relative = np.abs(config_matrix - reference) / scale
    assert np.all(relative <= 0.01), relative


def rotor_thrusts(bag):
    """Stamps (K,) in ns and thrusts (K, N) of /ufo/rotor_thrusts, one row per tick (a repeated
    answer to a resent tick is equal to the first)."""
    from ufo_common.bag import read_messages
    rows = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: m.thrust
            for _, m in read_messages(bag, ['/ufo/rotor_thrusts'])['/ufo/rotor_thrusts']}
    stamps = sorted(rows)
    width = max(len(t) for t in rows.values())
    return np.array(stamps), np.array([np.pad(rows[k], (0, width - len(rows[k])))
                                       for k in stamps])


def fly_closed_loop(calibration_s: float, flight_s: float, seed: int, platform: str = 'A',
                    **kwargs):
    """The demo's mission for a paper platform in ufo_sim.core.closed_loop (the nodes' cores
    without DDS), from the demo's config files; kwargs: fly_mission's (algorithm, model_error)."""
    from ufo_control.core.flight import FlightConfig
    from ufo_common.core.modules import load_modules
    from ufo_common.core.parameters import parameter_values
    from ufo_common.core.yaml_files import load_node_parameters
    from ufo_estimation.core.aggregator import AlignerConfig
    from ufo_sim.core.closed_loop import Mission, fly_mission
    from ufo_sim.core.engine import sim_config_from_parameters
    from ufo_sim.core.platform import build_model, load_platform, paper_platform_path
    src = ROOT / 'ufo_ws' / 'src'
    modules = load_modules(src / 'ufo_bringup' / 'config' / 'modules_paper.yaml')
    aggregator = parameter_values(AlignerConfig, load_node_parameters(
        src / 'ufo_bringup' / 'config' / 'imu_aggregator.yaml', 'imu_aggregator'))
    return fly_mission(
        build_model(load_platform(paper_platform_path(platform)), modules), modules,
        Mission(calibration_s=calibration_s, flight_s=flight_s), np.random.default_rng(seed),
        sim_config_from_parameters(load_node_parameters(src / 'ufo_bringup' / 'config' / 'sim.yaml',
                                                        'sim')),
        FlightConfig.from_parameters(load_node_parameters(
            src / 'ufo_bringup' / 'config' / 'controller.yaml', 'controller')),
        aligner_period_s=aggregator['period'], aligner_tolerance_s=aggregator['tolerance'],
        aligner_max_age_s=aggregator['max_age'], **kwargs)
