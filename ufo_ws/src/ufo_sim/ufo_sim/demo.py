"""demo: calibrate a platform in the sim and fly it, every node a separate process.

    ./scripts/demo.sh [--platform A..F|FILE.yaml] [--calibration-seconds 60] [--flight-seconds 120]
                      [--trajectory hover|helix] [--seed S] [--out DIR] [--real-time]
                      [--faults FILE.yaml] [--profile ideal|hardware|FILE.yaml] [--single-process]

Starts recorder, imu_aggregator, calibration, controller and sim as processes talking over DDS
(--single-process: all of them in one process on one executor, ufo_sim.graph, still over DDS),
then drives the run in sim time. The sim pauses at the mission's event times, so the service calls
below land on exact ticks; it starts only once every consumer is subscribed, and the sensor
subscriptions are reliable, so a run repeats for a seed (README, "Determinism"):

    0 s                 calibration window opens; the sim turns the platform as a hand would
    T_cal               calibration finished -> A-hat; the platform is put on the ground
    T_cal + settle      arm, take off to the hover point (--trajectory helix: the paper's
                        S1-S4, with its trajectory gains: config/controller_trajectory.yaml)
    ... + flight - 10   land
    ... + flight        end

Writes summary.json, flight.mcap/ (rosbag2, MCAP), calibration.yaml, the PNG plots and logs/ to
the output directory; the figures are computed from the bag. --faults injects a fault file's
faults in the sim (ufo_sim.core.faults; times from the take-off command); summary.json lists
them beside the flight events and when the motors stopped. --profile picks the sim profile (the
sim node's ``profile`` parameter; default ideal; docs/sim_profiles.md).
"""

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from ament_index_python.packages import get_package_prefix, get_package_share_directory
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import Trigger
from ufo_msgs.msg import CalibrationProgress, ConfigurationMatrix

from ufo_control.core.flight import FlightConfig
from ufo_common.bag import BagReadError, read_messages
from ufo_common.core.modules import ModuleSpecError, load_modules
from ufo_common.core.yaml_files import load_node_parameters
from ufo_sim.core.faults import FaultFileError, load_faults
from ufo_sim.core.profiles import (DEFAULT_PROFILE, PROFILE_NAMES, SimProfileError,
                                   load_sim_profile)
from ufo_sim.core.metrics import (AIRBORNE_AFTER_TAKEOFF_S, LANDING_RESERVE_SECONDS,
                                  SETTLE_SECONDS, airborne_until_s, calibration_errors,
                                  crash_verdict, fault_fields, helix_stages_s, hover_errors_cm,
                                  max_error_cm, missing_samples, stage_errors_cm, tilt_angles)
from ufo_sim.core.platform import PlatformError, build_model, load_platform, paper_platform_path
from ufo_sim.graph import graph_arguments
from ufo_sim.plots import plot_flight


RECORDED_TOPICS = {
    '/ufo/sim/ground_truth': 'nav_msgs/msg/Odometry',
    '/ufo/mocap/pose': 'geometry_msgs/msg/PoseStamped',
    '/ufo/rotor_thrusts': 'ufo_msgs/msg/RotorThrusts',
    '/ufo/controller/state': 'ufo_msgs/msg/ControllerState',
    '/ufo/setpoint': 'ufo_msgs/msg/FlatSetpoint',
    '/ufo/config_matrix': 'ufo_msgs/msg/ConfigurationMatrix',
    '/ufo/flight_events': 'ufo_msgs/msg/FlightEvent',
}
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
PROGRESS_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
IMU_SET_PERIOD_S = 0.01
# Fixed-rate streams of the flight bag: a gap in their stamps is a message the recorder lost.
STREAM_RATE_HZ = 150.0           # the lockstep's control rate: one command per /ufo/imu
STREAM_PERIODS_S = {'/ufo/rotor_thrusts': 1.0 / STREAM_RATE_HZ,
                    '/ufo/sim/ground_truth': 1.0 / 50.0}


# Bounds of the numeric options, checked before anything starts. The sim node's parameters
# (calibration_seconds <= 3600 s, seed 0..2^31-1) would refuse more only once the graph is up.
MIN_CALIBRATION_SECONDS = 10.0     # 3 s still + hand motion
MAX_CALIBRATION_SECONDS = 3600.0
MAX_FLIGHT_SECONDS = 3600.0        # a module's battery lasts minutes; an hour is a typo
MAX_SEED = 2 ** 31 - 1
# A CI cancel or `timeout` sends SIGTERM, a closed terminal SIGHUP: both end the run as Ctrl-C.
STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


class DemoError(Exception):
    """A failure the user should read as one line (no traceback)."""


class DemoInterrupted(Exception):
    """SIGTERM or SIGHUP arrived; the run stops as on Ctrl-C (KeyboardInterrupt)."""


def _raise_interrupted(signum, _frame) -> None:
    # Once: a second signal must not cut the shutdown of the nodes short.
    for stop_signal in STOP_SIGNALS:
        signal.signal(stop_signal, signal.SIG_IGN)
    raise DemoInterrupted(signal.Signals(signum).name)


def _stamp_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def resolve_platform(spec: str) -> Path:
    """A platform name A..F or a path to a platform file."""
    if len(spec) == 1 and spec.upper() in 'ABCDEF':
        return paper_platform_path(spec.upper())
    path = Path(spec)
    if not path.is_file():
        raise DemoError(f'--platform {spec}: no such platform (A..F) or file')
    return path


class NodeProcesses:
    """The graph's nodes as child processes, logs in OUT/logs/."""

    def __init__(self, log_dir: Path):
        self._log_dir = log_dir
        self._procs = {}

    def start(self, package: str, executable: str, ros_args: list, name: str = '') -> None:
        """Start ``executable``; ``name`` (default: the executable) keys its log and errors."""
        name = name or executable
        exe = Path(get_package_prefix(package)) / 'lib' / package / executable
        if not exe.exists():
            raise DemoError(f'{package} {executable}: not installed (run ./scripts/setup.sh)')
        log = open(self._log_dir / f'{name}.log', 'w')
        self._procs[name] = (subprocess.Popen(
            [str(exe), '--ros-args', *ros_args], stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True), log)

    def check_alive(self) -> None:
        for name, (proc, _) in self._procs.items():
            code = proc.poll()
            if code is not None:
                tail = (self._log_dir / f'{name}.log').read_text().strip().splitlines()[-3:]
                raise DemoError(f'node {name} exited with code {code}: '
                                f'{" | ".join(tail)} (log: {self._log_dir / (name + ".log")})')

    def stop(self) -> None:
        """SIGINT to every node's process group, SIGKILL to what is left after 10 s. Ctrl-C and
        the stop signals are held until it is done (at most 10 s): an interrupted stop would
        leave nodes running in their own sessions, where no terminal signal reaches them."""
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, *STOP_SIGNALS})
        try:
            for proc, _ in self._procs.values():
                if proc.poll() is None:
                    os.killpg(proc.pid, signal.SIGINT)
            deadline = time.monotonic() + 10.0
            for proc, log in self._procs.values():
                try:
                    proc.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
                log.close()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)


class DemoNode(Node):
    """Tracks sim time, keeps the latched A-hat, calls the graph's services."""

    def __init__(self):
        super().__init__('demo', parameter_overrides=[Parameter('use_sim_time', value=True)])
        self.config_matrix = None
        self.newest_calibration_set_s = -1.0
        self.create_subscription(ConfigurationMatrix, '/ufo/config_matrix',
                                 self._on_config_matrix, LATCHED)
        # The aggregator and the calibration node can lag the paused sim under load: the window
        # is finished only once the calibration node has taken its last set, so every run of a
        # seed solves the same sets.
        self.create_subscription(CalibrationProgress, '/ufo/calibration/progress',
                                 self._on_calibration_progress, PROGRESS_QOS)
        self.clients_ = {name: self.create_client(Trigger, name) for name in (
            '/ufo/calibration/start', '/ufo/calibration/finish', '/ufo/arm', '/ufo/takeoff',
            '/ufo/land', '/ufo/sim/resume')}

    @property
    def sim_time(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_config_matrix(self, msg: ConfigurationMatrix) -> None:
        self.config_matrix = msg

    def _on_calibration_progress(self, msg: CalibrationProgress) -> None:
        self.newest_calibration_set_s = _stamp_s(msg.header.stamp)

    def call(self, name: str, timeout_s: float = 30.0) -> str:
        """Call a Trigger service; DemoError with its message when it fails."""
        client = self.clients_[name]
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise DemoError(f'service {name} not available after {timeout_s:.0f} s')
        done = threading.Event()
        future = client.call_async(Trigger.Request())
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout_s):
            raise DemoError(f'service {name} did not answer within {timeout_s:.0f} s')
        response = future.result()
        if not response.success:
            raise DemoError(f'{name}: {response.message}')
        return response.message


def _controller_config(name: str) -> Path:
    return Path(get_package_share_directory('ufo_bringup')) / 'config' / name


def _helix_plan():
    """The HelixPlan the controller flies with controller.yaml + controller_trajectory.yaml."""
    values = {**load_node_parameters(_controller_config('controller.yaml'), 'controller'),
              **load_node_parameters(_controller_config('controller_trajectory.yaml'),
                                     'controller')}
    return FlightConfig.from_parameters(values).helix


class _OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line ('demo: ...', exit 2) instead of usage + error."""

    def error(self, message):
        self.exit(2, f'demo: {message}\n')


def _finite_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected seconds, got {text!r}') from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'expected a finite number of seconds, got {text!r}')
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected an integer, got {text!r}') from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f'expected an integer in [0, {MAX_SEED}], got {value}')
    return value


def _parse_args(argv):
    parser = _OneLineParser(prog='demo.sh', description=__doc__.split('\n\n')[0])
    parser.add_argument('--platform', default='A', help='A..F or a platform file (default A)')
    parser.add_argument('--calibration-seconds', type=_finite_seconds, default=60.0,
                        help=f'{MIN_CALIBRATION_SECONDS:g}..{MAX_CALIBRATION_SECONDS:g} '
                             f'(default 60)')
    parser.add_argument('--flight-seconds', type=_finite_seconds, default=None,
                        help='from take-off to the end, landing included (default 120; helix: '
                             'the helix plan and 10 s of hover, plus the landing)')
    parser.add_argument('--trajectory', choices=('hover', 'helix'), default='hover',
                        help="hover, or the paper's helix flight (S1-S4)")
    parser.add_argument('--seed', type=_seed, default=0, help=f'0..{MAX_SEED} (default 0)')
    parser.add_argument('--out', type=Path, default=None,
                        help='output directory (default runs/<platform>-seed<S>-<time>)')
    parser.add_argument('--real-time', action='store_true',
                        help='pace the sim at wall-clock speed instead of lockstep')
    parser.add_argument('--faults', type=Path, default=None, metavar='FILE.yaml',
                        help='inject the faults of this fault file in the sim')
    parser.add_argument('--single-process', action='store_true',
                        help='run every node of the sim graph in one process on one executor '
                             '(sim_graph; faster lockstep) instead of one process per node')
    parser.add_argument('--profile', default=DEFAULT_PROFILE, metavar='ideal|hardware|FILE',
                        help=f'the sim profile (default {DEFAULT_PROFILE}; docs/sim_profiles.md)')
    args = parser.parse_args(argv)
    if args.flight_seconds is None:
        helix = _helix_plan() if args.trajectory == 'helix' else None
        args.flight_seconds = (helix.start_after_s + helix.duration_s + 10.0
                               + LANDING_RESERVE_SECONDS) if helix else 120.0
    if not MIN_CALIBRATION_SECONDS <= args.calibration_seconds <= MAX_CALIBRATION_SECONDS:
        parser.error(f'--calibration-seconds: must be in [{MIN_CALIBRATION_SECONDS:g}, '
                     f'{MAX_CALIBRATION_SECONDS:g}] (3 s still + motion), got '
                     f'{args.calibration_seconds:g}')
    if not LANDING_RESERVE_SECONDS + 5.0 < args.flight_seconds <= MAX_FLIGHT_SECONDS:
        parser.error(f'--flight-seconds: must be in ({LANDING_RESERVE_SECONDS + 5.0:g}, '
                     f'{MAX_FLIGHT_SECONDS:g}] (take-off plus the landing reserve), got '
                     f'{args.flight_seconds:g}')
    return args


def _make_output_dir(out: Path) -> None:
    """Create OUT/logs; DemoError naming --out when OUT is not an empty, writable directory."""
    if out.exists() and not out.is_dir():
        raise DemoError(f'--out {out}: exists and is not a directory')
    if out.exists() and any(out.iterdir()):
        raise DemoError(f'--out {out}: not empty; choose another directory (a run never '
                        f'overwrites another)')
    try:
        (out / 'logs').mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise DemoError(f'--out {out}: cannot create it: {err.strerror}') from None
    if not os.access(out, os.W_OK) or not os.access(out / 'logs', os.W_OK):
        raise DemoError(f'--out {out}: not writable')


def _wait_for_subscriber(node: DemoNode, procs: NodeProcesses, topic: str,
                         timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while node.count_subscribers(topic) == 0:
        procs.check_alive()
        if time.monotonic() > deadline:
            raise DemoError(f'nothing subscribed to {topic} after {timeout_s:.0f} s')
        time.sleep(0.05)


def _wait_for_last_calibration_set(node: DemoNode, procs: NodeProcesses, t_cal: float,
                                   timeout_s: float = 30.0, none_timeout_s: float = 5.0) -> None:
    """Until the calibration node has taken the set of the window's last tick. When the sets
    stop short (a dead module IMU makes none), it says so and returns: /finish then tells why,
    naming the module. ``none_timeout_s``: the wait when no set came at all."""
    last_tick_s = np.floor(t_cal / IMU_SET_PERIOD_S + 1e-6) * IMU_SET_PERIOD_S
    start = time.monotonic()
    while node.newest_calibration_set_s < last_tick_s - 1e-6:
        procs.check_alive()
        waited = time.monotonic() - start
        if waited > timeout_s or (node.newest_calibration_set_s < 0.0
                                  and waited > none_timeout_s):
            print(f'[demo] /ufo/calibration/progress stopped at '
                  f'{max(node.newest_calibration_set_s, 0.0):.2f} s, before the end of the '
                  f'calibration window at {t_cal:.2f} s: finishing anyway', flush=True)
            return
        time.sleep(0.02)


def _wait_for_sim_time(node: DemoNode, procs: NodeProcesses, target: float, total: float,
                       wall_start: float, label: str) -> None:
    """Block until the sim reaches ``target`` s, printing progress with the ETA."""
    last_print = 0.0
    while node.sim_time < target - 1e-6:
        procs.check_alive()
        now = time.monotonic()
        if now - last_print >= 5.0:
            elapsed = now - wall_start
            rate = node.sim_time / elapsed if elapsed > 0 and node.sim_time > 0 else 0.0
            eta = (total - node.sim_time) / rate if rate > 0 else float('nan')
            print(f'[demo] sim {node.sim_time:6.1f} / {total:.1f} s  {label:<12} '
                  f'{rate:4.1f}x real time  ETA {eta:4.0f} s', flush=True)
            last_print = now
        time.sleep(0.02)


def run(args) -> int:
    platform_path = resolve_platform(args.platform)
    modules_path = Path(get_package_share_directory('ufo_bringup')) / 'config' / \
        'modules_paper.yaml'
    try:
        platform = load_platform(platform_path)
        model = build_model(platform, load_modules(modules_path))
    except (PlatformError, ModuleSpecError) as err:
        raise DemoError(f'platform {platform_path}: {err}') from None
    try:
        faults = load_faults(args.faults, model.num_rotors) if args.faults else None
    except FaultFileError as err:
        raise DemoError(f'--faults {err}') from None
    fault_params = (['-p', f'faults_file:={args.faults.resolve()}'] if faults else [])
    try:
        load_sim_profile(args.profile)     # a bad file is refused before any node starts
    except SimProfileError as err:
        raise DemoError(f'--profile {err}') from None
    profile = (args.profile if args.profile in PROFILE_NAMES
               else str(Path(args.profile).resolve()))
    stamp = time.strftime('%Y%m%d-%H%M%S')
    out = args.out or Path('runs') / f'{platform.name}-seed{args.seed}-{stamp}'
    _make_output_dir(out)

    t_cal = args.calibration_seconds
    t_takeoff = t_cal + SETTLE_SECONDS
    t_land = t_takeoff + args.flight_seconds - LANDING_RESERVE_SECONDS
    t_end = t_takeoff + args.flight_seconds
    configs = Path(get_package_share_directory('ufo_bringup')) / 'config'
    sim_time = ['-p', 'use_sim_time:=true']
    spin = '[' + ','.join(f"'{s}'" for s in platform.spins) + ']'
    n = len(platform.spins)

    print(f'[demo] platform {platform.name} ({n} propelling modules, {model.mass:.3f} kg), '
          f'seed {args.seed}, ROS_DOMAIN_ID {os.environ.get("ROS_DOMAIN_ID", "0")}, '
          f'output {out}', flush=True)
    procs = NodeProcesses(out / 'logs')
    # rclpy's own SIGTERM handler only shuts its context down: the main thread would keep
    # waiting for sim time that no longer comes, with every node still running.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    for stop_signal in STOP_SIGNALS:
        signal.signal(stop_signal, _raise_interrupted)
    node = DemoNode()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    summary = {'platform': platform.name, 'seed': args.seed, 'profile': args.profile,
               'crashed': False,
               'mode': 'real time' if args.real_time else 'lockstep',
               'single_process': args.single_process,
               'num_rotors': n, 'mass_kg': round(model.mass, 4), 'trajectory': args.trajectory,
               'faults': list(faults.given) if faults else []}
    helix = _helix_plan() if args.trajectory == 'helix' else None
    try:
        topics = '[' + ','.join(f"'{t} {m}'" for t, m in RECORDED_TOPICS.items()) + ']'
        # The module IMUs of the calibration window, for `calibrate_bag RUN/calibration.mcap`.
        imu_topics = [f'/ufo/module_{i}/imu' for i in range(n + 1)]
        trajectory_params = (['--params-file',
                              str(_controller_config('controller_trajectory.yaml'))]
                             if args.trajectory == 'helix' else [])
        graph = {   # name: (package, executable, ROS arguments), in start order
            'recorder': ('ufo_sim', 'recorder', [
                *sim_time, '-p', f'output:={(out / "flight.mcap").resolve()}', '-p',
                f'topics:={topics}']),
            'calibration_recorder': ('ufo_sim', 'recorder', [
                *sim_time, '-r', '__node:=calibration_recorder', '-p',
                f'output:={(out / "calibration.mcap").resolve()}', '-p', 'topics:=[' + ','.join(
                    f"'{topic} sensor_msgs/msg/Imu'" for topic in imu_topics) + ']']),
            'imu_aggregator': ('ufo_estimation', 'imu_aggregator', [
                '--params-file', str(configs / 'imu_aggregator.yaml'),
                *sim_time, '-p', f'num_propelling_modules:={n}', '-p', 'reliability:=reliable']),
            'calibration': ('ufo_estimation', 'calibration', [
                '--params-file', str(configs / 'calibration.yaml'),
                *sim_time, '-p', f'spin:={spin}', '-p', f'modules_file:={modules_path}',
                '-p', f'output_file:={(out / "calibration.yaml").resolve()}']),
            'controller': ('ufo_control', 'controller', [
                '--params-file', str(configs / 'controller.yaml'),
                *trajectory_params, *sim_time, '-p', 'sensor_reliability:=reliable']),
            'sim': ('ufo_sim', 'sim', [
                '--params-file', str(configs / 'sim.yaml'),
                '-p', f'platform:={platform_path.resolve()}', '-p', f'seed:={args.seed}',
                '-p', f'calibration_seconds:={t_cal}', '-p', f'lockstep:={not args.real_time}',
                '-p', f'pause_times:=[{t_cal}, {t_takeoff}, {t_land}, {t_end}]',
                '-p', f'takeoff_time:={t_takeoff}', '-p', f'profile:={profile}', *fault_params,
                '-p', "wait_for_subscribers:=['/ufo/imu', '/ufo/mocap/pose 2', "
                      "'/ufo/sim/ground_truth']"]),
        }
        if args.single_process:
            # Every node in one process (ufo_sim.graph); the sim waits for the start call.
            graph['sim'][2].extend(['-p', 'start_paused:=true'])
            procs.start('ufo_sim', 'sim_graph', graph_arguments(
                (executable, ros_args) for _, executable, ros_args in graph.values()))
            _wait_for_subscriber(node, procs, '/ufo/imu_set')   # the calibration node is up
            node.call('/ufo/calibration/start')
            node.call('/ufo/sim/resume')
        else:
            procs.start(*graph['recorder'])
            _wait_for_subscriber(node, procs, '/ufo/sim/ground_truth')
            procs.start(*graph['calibration_recorder'], name='calibration_recorder')
            for topic in imu_topics:
                _wait_for_subscriber(node, procs, topic)
            for name in ('imu_aggregator', 'calibration', 'controller'):
                procs.start(*graph[name])
            node.call('/ufo/calibration/start')
            procs.start(*graph['sim'])
        print(f'[demo] calibrating: {t_cal:.0f} s of hand motion in the sim', flush=True)
        while node.sim_time <= 0.0:        # the real-time factor counts from the first tick
            procs.check_alive()
            time.sleep(0.01)
        wall_start = time.monotonic()
        _wait_for_sim_time(node, procs, t_cal, t_end, wall_start, 'calibration')
        _wait_for_last_calibration_set(node, procs, t_cal)
        try:
            node.call('/ufo/calibration/finish')
        except DemoError as err:
            summary.update(crashed=False, calibration=None, error=str(err))
            raise
        node.call('/ufo/sim/resume')
        deadline = time.monotonic() + 10.0
        while node.config_matrix is None and time.monotonic() < deadline:
            time.sleep(0.05)
        if node.config_matrix is None:
            raise DemoError('no A-hat on /ufo/config_matrix after the calibration finished')
        m = node.config_matrix
        summary['calibration'] = calibration_errors(
            np.reshape(m.module_positions, (-1, 3)), model.imu_positions_body,
            np.reshape(m.module_rotations, (-1, 3, 3)), model.imu_rotations)
        summary['calibration']['mass_estimate_kg'] = round(m.mass, 4)
        print(f'[demo] calibrated: position RMSE {summary["calibration"]["position_rmse_cm"]:.2f}'
              f' cm, rotation RMSE {summary["calibration"]["rotation_rmse_deg"]:.2f} deg, '
              f'mass {m.mass:.3f} kg (true {model.mass:.3f})', flush=True)

        _wait_for_sim_time(node, procs, t_takeoff, t_end, wall_start, 'settling')
        node.call('/ufo/arm')
        node.call('/ufo/takeoff')
        node.call('/ufo/sim/resume')
        print(f'[demo] take-off at sim {t_takeoff:.1f} s', flush=True)
        _wait_for_sim_time(node, procs, t_land, t_end, wall_start, 'flying')
        try:
            node.call('/ufo/land')
        except DemoError as err:
            print(f'[demo] {err}', flush=True)
        node.call('/ufo/sim/resume')
        _wait_for_sim_time(node, procs, t_end, t_end, wall_start, 'landing')
        wall = time.monotonic() - wall_start
        summary['real_time_factor'] = round(t_end / wall, 2)
        summary['sim_seconds'] = t_end
        summary['wall_seconds'] = round(wall, 1)
    except (KeyboardInterrupt, DemoInterrupted) as err:
        if 'calibration' in summary:       # the summary of a flight cut short says so
            summary['error'] = (f'interrupted ({err or "SIGINT"}) at sim '
                                f'{node.sim_time:.1f} s of {t_end:.1f} s')
        raise
    finally:
        procs.stop()
        executor.shutdown()
        # The node must outlive the spin thread's last wait: destroying it under a running
        # wait aborted the process (std::terminate) when a run was interrupted.
        spinner.join(timeout=5.0)
        node.destroy_node()
        rclpy.try_shutdown()
        if 'calibration' in summary or 'error' in summary:
            _finish_summary(summary, out / 'flight.mcap', t_takeoff, t_land, out, helix,
                            _withheld_commands(faults, t_takeoff, t_end))
    return 0 if not summary['crashed'] else 1


def _flight_tracks(bag: Path):
    """Ground truth (K, 8: t x y z qx qy qz qw), setpoints (L, 4: t x y z), V_s (J, 2: t v_s)
    and the messages missing per fixed-rate stream from the flight bag, times in sim seconds from
    the message stamps."""
    messages = read_messages(bag, list(STREAM_PERIODS_S) + ['/ufo/setpoint',
                                                            '/ufo/controller/state'])
    truth = np.array([(_stamp_s(m.header.stamp), m.pose.pose.position.x, m.pose.pose.position.y,
                       m.pose.pose.position.z, m.pose.pose.orientation.x,
                       m.pose.pose.orientation.y, m.pose.pose.orientation.z,
                       m.pose.pose.orientation.w)
                      for _, m in messages['/ufo/sim/ground_truth']]).reshape(-1, 8)
    setpoints = np.array([(_stamp_s(m.header.stamp), m.position.x, m.position.y, m.position.z)
                          for _, m in messages['/ufo/setpoint']]).reshape(-1, 4)
    lyapunov = np.array([(_stamp_s(m.header.stamp), m.v_s)
                         for _, m in messages['/ufo/controller/state']]).reshape(-1, 2)
    missing = {topic: missing_samples(np.array([_stamp_s(m.header.stamp)
                                                for _, m in messages[topic]]), period)
               for topic, period in STREAM_PERIODS_S.items()}
    return truth, setpoints, lyapunov, missing


def _fault_fields(bag: Path, faults: list, t_takeoff: float) -> dict:
    """summary.json's faults, events and motors_stopped_s from the flight bag (the closed
    loop's definition: metrics.fault_fields)."""
    messages = read_messages(bag, ['/ufo/rotor_thrusts', '/ufo/flight_events'])
    commands = [(_stamp_s(m.header.stamp), np.asarray(m.thrust, dtype=float))
                for _, m in messages['/ufo/rotor_thrusts']]
    # before an A-hat the controller commands no rotor: those commands are empty (all zero)
    width = max((len(thrust) for _, thrust in commands), default=0)
    thrusts = np.zeros((len(commands), width))
    for row, (_, thrust) in zip(thrusts, commands):
        row[:len(thrust)] = thrust
    events = [(_stamp_s(m.header.stamp), m.kind, m.message)
              for _, m in messages['/ufo/flight_events']]
    return fault_fields(faults, events, np.array([t for t, _ in commands]), thrusts, t_takeoff)


def _withheld_commands(faults, t_takeoff: float, t_end: float) -> int:
    """Ticks of the run whose /ufo/imu an imu_stale fault withheld: no /ufo/rotor_thrusts
    answers them, and the bag's gap count must not call them lost."""
    if faults is None:
        return 0
    ticks = np.arange(round(t_end * STREAM_RATE_HZ) + 1) / STREAM_RATE_HZ
    return sum(faults.attitude_missing(t - t_takeoff) for t in ticks)


def _finish_summary(summary: dict, bag: Path, t_takeoff: float, t_land: float,
                    out: Path, helix, withheld_commands: int = 0) -> None:
    try:
        truth, setpoints, lyapunov, missing = _flight_tracks(bag)
    except BagReadError as err:
        summary['error'] = f'flight bag: {err}'
        truth, setpoints, lyapunov = np.zeros((0, 8)), np.zeros((0, 4)), np.zeros((0, 2))
    else:
        missing['/ufo/rotor_thrusts'] = max(0, missing['/ufo/rotor_thrusts'] - withheld_commands)
        summary['bag_missing_messages'] = missing
        summary.update(_fault_fields(bag, summary['faults'], t_takeoff))
        for topic, count in missing.items():
            if count:
                print(f'[demo] WARNING: flight.mcap is missing {count} {topic} messages '
                      f'(the recorder fell behind)', flush=True)
    t = truth[:, 0] - t_takeoff
    flight = t >= 0.0
    if np.any(flight):
        tilt = tilt_angles(truth[:, 4:8])
        verdict = crash_verdict(t[flight], truth[flight, 1:4], tilt[flight],
                                airborne_from_s=AIRBORNE_AFTER_TAKEOFF_S,
                                airborne_until_s=airborne_until_s(summary.get('events', []),
                                                                  t_land - t_takeoff))
        summary['crashed'] = verdict.crashed
        summary['crash_reason'] = verdict.reason
        summary['hover_error_cm'] = hover_errors_cm(
            t, truth[:, 1:4], setpoints[:, 0] - t_takeoff, setpoints[:, 1:4],
            hover_until_s=t_land - t_takeoff)
        summary['max_error_cm'] = max_error_cm(
            t, truth[:, 1:4], setpoints[:, 0] - t_takeoff, setpoints[:, 1:4],
            start_s=AIRBORNE_AFTER_TAKEOFF_S, end_s=t_land - t_takeoff)
        if helix is not None:
            summary['stage_error_cm'] = stage_errors_cm(
                t, truth[:, 1:4], setpoints[:, 0] - t_takeoff, setpoints[:, 1:4],
                helix_stages_s(helix.start_after_s, helix.duration_s))
        plot_flight(out, t, truth[:, 1:4], setpoints[:, 0] - t_takeoff, setpoints[:, 1:4],
                    lyapunov[:, 0] - t_takeoff, lyapunov[:, 1])
    _write_json(out / 'summary.json', summary)
    print_result_table(summary, out)


def _strict(value):
    """``value`` with every non-finite float (NaN, inf) as None: JSON has no NaN."""
    if isinstance(value, dict):
        return {key: _strict(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(item) for item in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _write_json(path: Path, data: dict) -> None:
    """Strict JSON (non-finite numbers as null), written whole or not at all (tmp + rename)."""
    text = json.dumps(_strict(data), indent=2, allow_nan=False) + '\n'
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(text)
    tmp.replace(path)


def print_result_table(summary: dict, out: Path) -> None:
    cal = summary.get('calibration') or {}
    print('\n  result                      value')
    print('  --------------------------  ----------------')
    print(f'  platform                    {summary["platform"]}')
    if cal:
        print(f'  calibration position RMSE   {cal["position_rmse_cm"]:.2f} cm')
        print(f'  calibration rotation RMSE   {cal["rotation_rmse_deg"]:.2f} deg')
    for window, errors in (summary.get('hover_error_cm') or {}).items():
        if errors:
            print(f'  hover error {window:<14}  x {errors["x"]:.2f}  y {errors["y"]:.2f}  '
                  f'z {errors["z"]:.2f} cm')
    for stage, errors in (summary.get('stage_error_cm') or {}).items():
        if errors:
            mean = errors['mean']
            print(f'  {stage} mean error            x {mean["x"]:+.2f}  y {mean["y"]:+.2f}  '
                  f'z {mean["z"]:+.2f} cm')
    crashed = summary['crashed']
    print(f'  crashed                     {crashed}'
          + (f' ({summary.get("crash_reason")})' if crashed else ''))
    if 'real_time_factor' in summary:
        label = f'real-time factor ({summary["mode"]})'
        print(f'  {label:<26}  {summary["real_time_factor"]:.1f}x')
    if 'error' in summary:
        print(f'  error                       {summary["error"]}')
    print(f'\n  {out}/summary.json, flight.mcap/, *.png\n', flush=True)


def main(argv=None):
    args = _parse_args(sys.argv[1:] if argv is None else argv)
    try:
        sys.exit(run(args))
    except DemoError as err:
        print(f'demo: {err}', file=sys.stderr, flush=True)
        sys.exit(1)
    except KeyboardInterrupt:
        print('demo: interrupted', file=sys.stderr)
        sys.exit(130)
    except DemoInterrupted as err:
        print(f'demo: stopped by {err}', file=sys.stderr, flush=True)
        sys.exit(128 + signal.Signals[str(err)].value)


if __name__ == '__main__':
    main()
