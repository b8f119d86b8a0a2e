#!/usr/bin/env python3
"""Benchmarks of the flight loop, printed as a table:

1. the controller's step compute time (core only; median and p99; target <= 50 us), and apart
   the steps that saturate a rotor and run the allocation (their share and median),
2. the latency from a /ufo/imu sample to the /ufo/rotor_thrusts it causes, with the probe
   playing the sim in real time at 150 Hz: through DDS with the controller node in its own
   process (target <= 2 ms p99), and in the probe's process on the probe's executor, through
   DDS and handed over directly as in sim_graph (ufo_sim.graph.hand_off: the probe publishes
   each sample and calls the controller with it, the controller calls the probe with its
   command; target <= 1 ms p99),
3. the lockstep real-time factor of the whole demo graph for N = 4 (platform A) and N = 8 (C),
   one process per node and all nodes in one process (demo --single-process; target: at least
   2x the multi-process one, and 8x for N = 4). The two layouts run alternately in the same
   invocation (--repeats pairs each), so both see the same load on a shared machine. The demo
   flies the ideal sim profile here (--profile), on which the targets were set: the hardware
   profile's physics add about 0.6 ms of CPU per tick (docs/architecture.md, "One process").
   Beside the factors, the one process's CPU per tick (the sim's log: the whole graph's CPU time
   over its ticks), which a loaded machine changes far less than the wall-clock factors.

Run: . scripts/env.sh && python scripts/bench_loop.py [--skip-rtf] [--repeats K] [--profile P]
"""

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
from ament_index_python.packages import get_package_prefix, get_package_share_directory
from geometry_msgs.msg import PoseStamped
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger
from ufo_msgs.msg import ConfigurationMatrix, FlatSetpoint, RotorThrusts

from ufo_control.controller_node import ControllerNode
from ufo_control.core.controller import AdaptiveGeometricController, ControllerGains, VehicleState
from ufo_control.core.trajectory import HoverMission
from ufo_common.core.modules import load_modules
from ufo_sim.core.platform import build_model, load_platform, paper_platform_path

ROOT = Path(__file__).resolve().parents[1]
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def paper_model(name: str):
    modules = load_modules(Path(get_package_share_directory('ufo_bringup')) / 'config'
                           / 'modules_paper.yaml')
    return build_model(load_platform(paper_platform_path(name)), modules)


def bench_step(name: str, steps: int = 20000) -> dict:
    model = paper_model(name)
    controller = AdaptiveGeometricController(ControllerGains.hover(), model.config_matrix,
                                             model.max_thrust)
    mission = HoverMission(takeoff_duration_s=5.0, landing_duration_s=6.0,
                           hover_position=np.array([0.0, 0.0, 0.8]))
    mission.takeoff(0.0, np.array([0.0, 0.0, 0.05]), yaw=0.0)
    rng = np.random.default_rng(0)
    states = [VehicleState(position=rng.normal(0, 0.05, 3) + [0, 0, 0.7],
                           velocity=rng.normal(0, 0.1, 3), rotation=np.eye(3),
                           angular_velocity=rng.normal(0, 0.2, 3)) for _ in range(64)]
    setpoints = [mission.sample(t) for t in np.linspace(0.0, 8.0, 64)]
    durations, saturated = np.empty(steps), np.zeros(steps, dtype=bool)
    for k in range(steps):
        state, setpoint = states[k % 64], setpoints[k % 64]
        start = time.perf_counter()
        saturated[k] = controller.step(state, setpoint).saturated
        durations[k] = time.perf_counter() - start
        if k % 6 == 5:
            controller.adapt(1.0 / 25.0)
    # The steps whose pseudo-inverse thrusts leave the limits run core.allocation (its linear
    # programme a few hundred us): reported apart, they are the whole p99 of the mix.
    free = durations[~saturated]
    return {'median_us': np.median(durations) * 1e6, 'p99_us': np.percentile(durations, 99) * 1e6,
            'unsaturated_p99_us': np.percentile(free, 99) * 1e6 if free.size else math.nan,
            'saturated_share': saturated.mean(),
            'saturated_median_us': (np.median(durations[saturated]) * 1e6 if saturated.any()
                                    else math.nan)}


class LatencyProbe(Node):
    def __init__(self):
        super().__init__('bench_latency_probe')
        self.imu_pub = self.create_publisher(Imu, '/ufo/imu', QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.mocap_pub = self.create_publisher(PoseStamped, '/ufo/mocap/pose', 10)
        self.config_pub = self.create_publisher(ConfigurationMatrix, '/ufo/config_matrix', LATCHED)
        self.sent = {}
        self.latencies = []
        self.create_subscription(RotorThrusts, '/ufo/rotor_thrusts', self.on_thrust, 10)
        # The vehicle the probe plays tracks the setpoint exactly: its mocap reports the newest
        # setpoint position (a vehicle left on the ground would saturate the rotors, run the
        # allocation's linear programme on every step and be disarmed by the crash check).
        self.position = [0.0, 0.0, 0.05]    # m, world ENU
        self.create_subscription(FlatSetpoint, '/ufo/setpoint', self.on_setpoint, 10)

    def on_setpoint(self, msg):
        self.position = [msg.position.x, msg.position.y, msg.position.z]

    def on_thrust(self, msg):
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        sent = self.sent.pop(key, None)
        if sent is not None:
            self.latencies.append(time.perf_counter() - sent)


def _call(executor, node, name, refusal_ok: bool = False) -> bool:
    """Call the Trigger service ``name``: whether it succeeded; a refusal raises unless
    ``refusal_ok``."""
    client = node.create_client(Trigger, name)
    if not client.wait_for_service(timeout_sec=10.0):
        raise RuntimeError(f'{name} not available')
    future = client.call_async(Trigger.Request())
    while not future.done():
        executor.spin_once(timeout_sec=0.01)
    node.destroy_client(client)
    if not future.result().success and not refusal_ok:
        raise RuntimeError(f'{name}: {future.result().message}')
    return future.result().success


def bench_latency(in_process: bool, samples: int = 1500, hand_off: bool = False) -> dict:
    """The probe plays the sim in real time at 150 Hz; the controller node runs as its own
    process or (``in_process``) in the probe's process on the probe's executor, there with
    ``hand_off`` taking the samples and giving its commands as sim_graph's controller does."""
    config = Path(get_package_share_directory('ufo_bringup')) / 'config' / 'controller.yaml'
    controller_args = ['--ros-args', '--params-file', str(config)]
    proc = None
    if not in_process:
        exe = Path(get_package_prefix('ufo_control')) / 'lib' / 'ufo_control' / 'controller'
        proc = subprocess.Popen([str(exe), *controller_args], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
    rclpy.init()
    probe = LatencyProbe()
    executor = EventsExecutor()
    executor.add_node(probe)
    controller = (ControllerNode(cli_args=controller_args, use_global_arguments=False)
                  if in_process else None)
    if controller is not None:
        executor.add_node(controller)
    on_mocap = on_imu = None
    if hand_off:
        on_mocap, on_imu = controller.hand_off_sensors()
        controller.add_command_listener(probe.on_thrust)
    try:
        model = paper_model('A')
        msg = ConfigurationMatrix(num_rotors=4, matrix=model.config_matrix.ravel().tolist(),
                                  mass=model.mass, max_thrust=model.max_thrust.tolist())
        probe.config_pub.publish(msg)
        deadline = time.monotonic() + 20.0
        while (probe.count_subscribers('/ufo/imu') == 0 and not hand_off
               and time.monotonic() < deadline):
            executor.spin_once(timeout_sec=0.05)
        period = 1.0 / 150.0
        armed_at = None     # the tick of the accepted arm call
        start = time.monotonic()
        k = 0
        while armed_at is None or k < armed_at + 270 + samples:
            now_ns = time.time_ns()
            stamp = (now_ns // 1_000_000_000, now_ns % 1_000_000_000)
            if k % 2 == 0:
                pose = PoseStamped()
                pose.header.stamp.sec, pose.header.stamp.nanosec = stamp
                position = pose.pose.position
                position.x, position.y, position.z = probe.position
                pose.pose.orientation.w = 1.0
                probe.mocap_pub.publish(pose)
                if on_mocap is not None:
                    on_mocap(pose)
            imu = Imu()
            imu.header.stamp.sec, imu.header.stamp.nanosec = stamp
            imu.orientation.w, imu.linear_acceleration.z = 1.0, 9.81
            if armed_at is not None and k == armed_at + 270:
                probe.latencies.clear()  # measure while flying: the full control step runs
            probe.sent[stamp] = time.perf_counter()
            probe.imu_pub.publish(imu)
            if on_imu is not None:
                on_imu(imu)
            # the latched A-hat can reach a controller process after its first samples: arm
            # once it has it (a refusal names what is missing), at most 10 s on
            if k >= 30 and armed_at is None and k % 15 == 0:
                if _call(executor, probe, '/ufo/arm', refusal_ok=k < 30 + 1500):
                    _call(executor, probe, '/ufo/takeoff')
                    armed_at = k
            next_tick = start + (k + 1) * period
            while time.monotonic() < next_tick:
                executor.spin_once(timeout_sec=max(0.0, next_tick - time.monotonic()))
            k += 1
        lat = np.array(probe.latencies)
        return {'p50_ms': np.median(lat) * 1e3, 'p99_ms': np.percentile(lat, 99) * 1e3,
                'samples': lat.size}
    finally:
        executor.shutdown()
        probe.destroy_node()
        if controller is not None:
            controller.destroy_node()
        rclpy.try_shutdown()
        if proc is not None:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(timeout=10)


def bench_rtf(platform: str, single_process: bool, profile: str) -> tuple:
    """(lockstep real-time factor, the sim process's CPU per tick in ms) of one demo run: in one
    process the whole graph's CPU per tick, the figure a loaded machine changes least."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / 'run'
        subprocess.run([str(ROOT / 'scripts' / 'run'), 'ufo_sim', 'demo', '--platform', platform,
                        '--calibration-seconds', '20', '--flight-seconds', '40', '--out', str(out),
                        '--profile', profile, *(['--single-process'] if single_process else [])],
                       check=True, stdout=subprocess.DEVNULL)
        log = (out / 'logs' / ('sim_graph.log' if single_process else 'sim.log')).read_text()
        cpu = re.search(r'([0-9.]+) ms of CPU per tick', log)
        return (json.loads((out / 'summary.json').read_text())['real_time_factor'],
                float(cpu.group(1)) if cpu else float('nan'))


def _factor(median: float, runs) -> str:
    """'4.3x', or with several runs their median and each run: '4.3x (4.1 4.5)'."""
    each = f' ({" ".join(f"{factor:.1f}" for factor in runs)})' if len(runs) > 1 else ''
    return f'{median:.1f}x{each}'


def _milliseconds(runs) -> str:
    """'1.02 ms', or with several runs their median and each run: '1.02 ms (1.00 1.05)'."""
    each = f' ({" ".join(f"{value:.2f}" for value in runs)})' if len(runs) > 1 else ''
    return f'{float(np.median(runs)):.2f} ms{each}'


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--skip-rtf', action='store_true', help='skip the demo runs (slow)')
    parser.add_argument('--repeats', type=int, default=1,
                        help='demo runs per layout and platform, alternating (default 1)')
    parser.add_argument('--profile', default='ideal',
                        help="the demo's sim profile (default ideal, the targets' reference)")
    args = parser.parse_args()
    rows = []
    for name, n in (('A', 4), ('C', 8)):
        step = bench_step(name)
        rows.append((f'controller step, N={n}', f'median {step["median_us"]:.1f} us',
                     f'p99 {step["p99_us"]:.1f} us', '<= 50 us'))
        rows.append((f'... unsaturated steps / saturated ({step["saturated_share"]:.1%}: '
                     f'allocation)', f'p99 {step["unsaturated_p99_us"]:.1f} us',
                     f'med. {step["saturated_median_us"]:.0f} us', ''))
    for in_process, hand_off, label, target in (
            (False, False, 'between processes', '<= 2 ms p99'),
            (True, False, 'in one process, over DDS', ''),
            (True, True, 'in one process, handed off (sim_graph)', '<= 1 ms p99')):
        latency = bench_latency(in_process, hand_off=hand_off)
        rows.append((f'/ufo/imu -> /ufo/rotor_thrusts, {label}',
                     f'p50 {latency["p50_ms"]:.2f} ms', f'p99 {latency["p99_ms"]:.2f} ms',
                     target))
    if not args.skip_rtf:
        for name, n in (('A', 4), ('C', 8)):
            factors = {False: [], True: []}
            cpu_ms = []                 # the one process's CPU per tick
            for _ in range(args.repeats):
                for single_process in (False, True):
                    factor, cpu = bench_rtf(name, single_process, args.profile)
                    factors[single_process].append(factor)
                    if single_process:
                        cpu_ms.append(cpu)
            multi, single = (float(np.median(factors[layout])) for layout in (False, True))
            rows.append((f'lockstep real-time factor, N={n}, per-node processes',
                         _factor(multi, factors[False]), '', '>= 5x (aim 10x)'))
            rows.append((f'lockstep real-time factor, N={n}, one process',
                         _factor(single, factors[True]), f'{single / multi:.2f}x multi',
                         '>= 2x multi' + (', >= 8x' if n == 4 else '')))
            rows.append((f'CPU per tick, N={n}, one process', _milliseconds(cpu_ms),
                         f'load {os.getloadavg()[0]:.1f}', '8x: <= 0.83 ms wall per tick'))
    width = max(len(r[0]) for r in rows)
    print(f'\n{"benchmark":<{width}}  {"value":<20}  {"":<14}  target')
    print(f'{"-" * width}  {"-" * 20}  {"-" * 14}  {"-" * 24}')
    for row in rows:
        print(f'{row[0]:<{width}}  {row[1]:<20}  {row[2]:<14}  {row[3]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
