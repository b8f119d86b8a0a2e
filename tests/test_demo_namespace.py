"""Two demos under different namespaces in one ROS_DOMAIN_ID, at the same time: both fly, and
neither sees the other's topics (every node under --namespace; the demo's bags hold only its
own namespace's topics and its commands are those of a lone run of its seed)."""

import json
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from graph_checks import fly_closed_loop
from rosbags.rosbag2 import Reader

from ufo_common.bag import read_messages
from ufo_common.core.yaml_files import load_node_parameters

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'ufo_ws' / 'src' / 'ufo_bringup' / 'config'
CALIBRATION_S, FLIGHT_S = 10.0, 20.0      # the shortest demo flight
# namespace -> (platform, seed): different rotor counts, so a crossed topic would show
RUNS = {'uav1': ('A', 1), 'uav2': ('B', 2)}
NODES = 6             # 2 recorders, aggregator, calibration, controller, sim
RECORDED = {'sim/ground_truth', 'mocap/pose', 'rotor_thrusts', 'controller/state', 'setpoint',
            'config_matrix', 'flight_events'}


PARAMETER_FILES = {'calibration.yaml': 'calibration', 'controller.yaml': 'controller',
                   'controller_trajectory.yaml': 'controller',
                   'imu_aggregator.yaml': 'imu_aggregator', 'imu_driver.yaml': 'imu_driver',
                   'mavlink_bridge.yaml': 'mavlink_bridge', 'sim.yaml': 'sim'}


@pytest.mark.parametrize('file, node_name', PARAMETER_FILES.items())
@pytest.mark.parametrize('namespace', ['/ufo', '/uav1', '/fleet/uav2'])
def test_every_shipped_parameter_file_reaches_its_node_in_any_namespace(file, node_name,
                                                                        namespace):
    """A plain ``controller:`` key would match /controller only: under __ns the node would run
    on its declared defaults, silently."""
    expected = load_node_parameters(CONFIG / file, node_name)
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = Node(node_name, context=context, cli_args=[
            '--ros-args', '-r', f'__ns:={namespace}', '--params-file', str(CONFIG / file)],
            automatically_declare_parameters_from_overrides=True)
        got = {name: node.get_parameter(name).value for name in expected}
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    for name, value in expected.items():
        assert (list(got[name]) if isinstance(value, list) else got[name]) == value, name


def child_command_lines(pid, settle_s: float = 5.0):
    """The command lines (lists) of the live direct children of ``pid``. A child caught in its
    exec (scripts/run execs the node's console script; the demo prints its calibrating line
    right after starting the sim) reads as an empty command line for a moment: read again until
    none does, for at most ``settle_s`` s."""
    deadline = time.monotonic() + settle_s
    while True:
        lines = []
        for stat in Path('/proc').glob('[0-9]*/stat'):
            try:
                fields = stat.read_text().rsplit(')', 1)[1].split()
                cmdline = (stat.parent / 'cmdline').read_bytes()
            except OSError:             # exited while listed
                continue
            if int(fields[1]) == pid and fields[0] != 'Z':
                lines.append(cmdline.decode().split('\0'))
        if all(any(line) for line in lines) or time.monotonic() > deadline:
            return lines
        time.sleep(0.05)


def bag_commands(bag, topic):
    """Stamps (K,) ns and thrusts (K, N) of ``topic``, one row per tick, the commands of the
    flight (no empty command from before the A-hat)."""
    rows = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: m.thrust
            for _, m in read_messages(bag, [topic])[topic] if len(m.thrust)}
    stamps = sorted(rows)
    return np.array(stamps), np.array([rows[k] for k in stamps])


def test_two_namespaced_demos_in_one_domain_fly_apart(tmp_path):
    demos = {}
    try:
        for namespace, (platform, seed) in RUNS.items():
            demos[namespace] = subprocess.Popen(
                [str(ROOT / 'scripts' / 'run'), 'ufo_sim', 'demo', '--namespace', namespace,
                 '--platform', platform, '--seed', str(seed),
                 '--calibration-seconds', str(CALIBRATION_S), '--flight-seconds', str(FLIGHT_S),
                 '--out', str(tmp_path / namespace)],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                env=dict(os.environ))          # one ROS_DOMAIN_ID for both
        command_lines = {}
        for namespace, demo in demos.items():
            for line in demo.stdout:          # printed once the sim, the last node, is started
                if line.startswith('[demo] calibrating'):
                    break
            command_lines[namespace] = child_command_lines(demo.pid)
        results = {namespace: demo.communicate(timeout=600) for namespace, demo in demos.items()}
    finally:
        for demo in demos.values():
            if demo.poll() is None:
                demo.kill()
                demo.wait()
    for namespace, (platform, seed) in RUNS.items():
        demo, (_, stderr) = demos[namespace], results[namespace]
        assert demo.returncode == 0, stderr[-2000:]
        # every node of the graph was started in the demo's namespace
        assert len(command_lines[namespace]) == NODES, command_lines[namespace]
        for command in command_lines[namespace]:
            assert f'__ns:=/{namespace}' in command, command
        out = tmp_path / namespace
        summary = json.loads((out / 'summary.json').read_text())
        assert summary['crashed'] is False and summary['namespace'] == f'/{namespace}'
        assert summary['calibration']['position_rmse_cm'] < 1.0
        # Two graphs on two cores: a recorder may fall a few hundred ms behind and lose a little
        # of a stream (a lone demo's bag is complete: test_end_to_end); the streams are this
        # graph's own.
        assert set(summary['bag_missing_messages']) == {f'/{namespace}/rotor_thrusts',
                                                        f'/{namespace}/sim/ground_truth'}
        # the bags hold this graph's topics only, every one of them
        with Reader(out / 'flight.mcap') as reader:
            counts = {c.topic: c.msgcount for c in reader.connections}
        assert set(counts) == {f'/{namespace}/{topic}' for topic in RECORDED}, counts
        with Reader(out / 'calibration.mcap') as reader:
            imus = {c.topic for c in reader.connections}
        # the ROS-free closed loop repeats a lone lockstep demo within 0.05 N (test_end_to_end)
        lone = fly_closed_loop(CALIBRATION_S, FLIGHT_S, seed, platform).thrust
        num_rotors = lone.shape[1] - 1
        assert imus == {f'/{namespace}/module_{i}/imu' for i in range(num_rotors + 1)}
        # the commands of a lone run of this seed: nothing of the other graph reached it
        stamps, thrusts = bag_commands(out / 'flight.mcap', f'/{namespace}/rotor_thrusts')
        assert thrusts.shape[1] == num_rotors
        lone_stamps = np.round(lone[:, 0] * 1e9).astype(np.int64)
        common, lone_rows, bag_rows = np.intersect1d(lone_stamps, stamps, return_indices=True)
        assert common.size > 0.95 * stamps.size
        assert np.max(np.abs(lone[lone_rows, 1:] - thrusts[bag_rows])) < 0.05
