"""demo: calibrate a platform in the sim and fly it, every node a separate process.

    ./scripts/demo.sh [--platform A..F|FILE.yaml] [--calibration-seconds 60] [--flight-seconds 120]
                      [--trajectory hover|helix] [--seed S] [--out DIR] [--real-time]
                      [--faults FILE.yaml] [--profile ideal|hardware|FILE.yaml]
                      [--namespace NAME] [--single-process] [--algorithm ufo|paper|se3]
                      [--a-hat-error F] [--payload-guess-error F]

Starts recorder, imu_aggregator, calibration, controller and sim as processes talking over DDS
(ufo_sim.processes; --single-process: all of them in one process on one executor, ufo_sim.graph,
still over DDS), then drives the run in sim time. The sim pauses at the mission's event times
(ufo_sim.core.mission), so the service calls below land on exact ticks; it starts only once every
consumer is subscribed, and the sensor subscriptions are reliable, so a run repeats for a seed
(docs/determinism.md):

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
sim node's ``profile`` parameter; default hardware; docs/sim_profiles.md). --namespace puts the
whole graph under /NAME (default /ufo, today's names; every node gets ``-r __ns:=/NAME``), so
several demos can fly in one ROS_DOMAIN_ID; the summary and the bags name its topics.
--algorithm (ufo_sim.core.variants: ours, the paper's whole algorithm, our calibration with the
SE(3) baseline) becomes the controller's and the calibration node's parameters; --a-hat-error
and --payload-guess-error (ufo_estimation.core.model_error) the calibration node's, seeded by
--seed: the closed loop and the experiments take the same flags.
"""

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from ament_index_python.packages import get_package_share_directory
from rclpy.exceptions import InvalidNamespaceException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.validate_namespace import validate_namespace
from std_srvs.srv import Trigger
from ufo_msgs.msg import CalibrationProgress, ConfigurationMatrix

from ufo_control.core.flight import FlightConfig
from ufo_estimation.core.calibration import CalibrationOptions
from ufo_estimation.core.model_error import (ModelErrorError, check_a_hat_error,
                                             check_payload_guess_error)
from ufo_common.bag import BagReadError, read_messages
from ufo_common.core.modules import ModuleSpecError, load_modules
from ufo_common.core.stamps import stamp_seconds
from ufo_common.core.yaml_files import load_node_parameters
from ufo_common.node_support import call_trigger
from ufo_common import topics
from ufo_common.qos import topic_qos
from ufo_common.topics import DEFAULT_NAMESPACE, absolute, module_imu_topic
from ufo_sim.core.faults import FaultFileError, load_faults
from ufo_sim.core.profiles import (DEFAULT_PROFILE, PROFILE_NAMES, SimProfileError,
                                   load_sim_profile)
from ufo_sim.core.metrics import calibration_errors, missing_samples
from ufo_sim.core.mission import LANDING_RESERVE_SECONDS, Mission
from ufo_sim.core.platform import PlatformError, build_model, load_platform, paper_platform_path
from ufo_sim.core.summary import flight_summary
from ufo_sim.core.variants import (ALGORITHM_NAMES, DEFAULT_ALGORITHM, algorithm_settings,
                                   changed_parameters)
from ufo_sim.graph import graph_arguments
from ufo_sim.plots import plot_flight
from ufo_sim.processes import NodeProcessError, NodeProcesses, StopSignal, raise_on_stop_signals


# The names the demo uses, relative to the graph's namespace (the contract), resolved under
# --namespace with ufo_common.topics.absolute.
GROUND_TRUTH, MOCAP_POSE, IMU = topics.GROUND_TRUTH.name, topics.MOCAP_POSE.name, topics.IMU.name
ROTOR_THRUSTS, CONTROLLER_STATE = topics.ROTOR_THRUSTS.name, topics.CONTROLLER_STATE.name
SETPOINT, FLIGHT_EVENTS = topics.SETPOINT.name, topics.FLIGHT_EVENTS.name
CONFIG_MATRIX, CALIBRATION_PROGRESS = topics.CONFIG_MATRIX.name, topics.CALIBRATION_PROGRESS.name
IMU_SET = topics.IMU_SET.name
RECORDED_TOPICS = {topic.name: topic.type for topic in topics.FLIGHT_RECORDING}
CALIBRATION_START, CALIBRATION_FINISH = (topics.CALIBRATION_START.name,
                                         topics.CALIBRATION_FINISH.name)
ARM, TAKEOFF, LAND = topics.ARM.name, topics.TAKEOFF.name, topics.LAND.name
SIM_RESUME = topics.SIM_RESUME.name
SERVICES = (CALIBRATION_START, CALIBRATION_FINISH, ARM, TAKEOFF, LAND, SIM_RESUME)
# ROS-wide by convention; a graph away from the default namespace takes them along under its
# own (two sims on one /clock would drive each other's nodes' time, and the calibration node
# reads its aggregator's sample counts on /diagnostics).
GRAPH_WIDE_TOPICS = (topics.CLOCK.name.lstrip('/'), topics.DIAGNOSTICS.name.lstrip('/'))
IMU_SET_PERIOD_S = 0.01
# Fixed-rate streams of the flight bag: a gap in their stamps is a message the recorder lost.
STREAM_RATE_HZ = 150.0           # the lockstep's control rate: one command per /ufo/imu
STREAM_PERIODS_S = {ROTOR_THRUSTS: 1.0 / STREAM_RATE_HZ,
                    GROUND_TRUTH: 1.0 / 50.0}


# Bounds of the numeric options, checked before anything starts. The sim node's parameters
# (calibration_seconds <= 3600 s, seed 0..2^31-1) would refuse more only once the graph is up.
MIN_CALIBRATION_SECONDS = 10.0     # 3 s still + hand motion
MAX_CALIBRATION_SECONDS = 3600.0
MAX_FLIGHT_SECONDS = 3600.0        # a module's battery lasts minutes; an hour is a typo
MAX_SEED = 2 ** 31 - 1


class DemoError(Exception):
    """A failure the user should read as one line (no traceback)."""




def resolve_platform(spec: str) -> Path:
    """A platform name A..F or a path to a platform file."""
    if len(spec) == 1 and spec.upper() in 'ABCDEF':
        return paper_platform_path(spec.upper())
    path = Path(spec)
    if not path.is_file():
        raise DemoError(f'--platform {spec}: no such platform (A..F) or file')
    return path


def graph_ros_args(namespace: str) -> list:
    """The ros args every node of the demo's graph gets, the demo's own node too: its namespace
    and, away from the default one, the graph-wide topics (GRAPH_WIDE_TOPICS) moved under it."""
    args = ['-r', f'__ns:={namespace}']
    if namespace != DEFAULT_NAMESPACE:
        for topic in GRAPH_WIDE_TOPICS:
            args += ['-r', f'/{topic}:={absolute(topic, namespace)}']
    return args


class DemoNode(Node):
    """Tracks sim time, keeps the latched A-hat, calls the graph's services; every name
    resolved under ``namespace``. ``follow_calibration``: read the calibration node's progress
    (_wait_for_last_calibration_set)."""

    def __init__(self, namespace: str, follow_calibration: bool = True):
        super().__init__('demo', cli_args=['--ros-args', *graph_ros_args(namespace)],
                         parameter_overrides=[Parameter('use_sim_time', value=True)])
        self._graph_namespace = namespace
        self.config_matrix = None
        self.newest_calibration_set_s = -1.0
        self.create_subscription(ConfigurationMatrix, self.graph_name(CONFIG_MATRIX),
                                 self._on_config_matrix,
                                 topic_qos(topics.CONFIG_MATRIX))
        # The aggregator and the calibration node can lag the paused sim under load: the window
        # is finished only once the calibration node has taken its last set, so every run of a
        # seed solves the same sets.
        if follow_calibration:
            self.create_subscription(CalibrationProgress, self.graph_name(CALIBRATION_PROGRESS),
                                     self._on_calibration_progress,
                                     topic_qos(topics.CALIBRATION_PROGRESS))
        self.clients_ = {name: self.create_client(Trigger, self.graph_name(name))
                         for name in SERVICES}

    def graph_name(self, relative: str) -> str:
        """``relative`` (a topic or service of the graph) under the demo's namespace."""
        return absolute(relative, self._graph_namespace)

    @property
    def sim_time(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_config_matrix(self, msg: ConfigurationMatrix) -> None:
        self.config_matrix = msg

    def _on_calibration_progress(self, msg: CalibrationProgress) -> None:
        self.newest_calibration_set_s = stamp_seconds(msg.header.stamp)

    def call(self, name: str, timeout_s: float = 30.0) -> str:
        """Call the Trigger service ``name`` (one of SERVICES); DemoError with its message when
        it fails."""
        return call_trigger(self.clients_[name], self.graph_name(name), timeout_s, DemoError)


def _bringup_config(name: str) -> Path:
    """A shipped config file (ufo_bringup/config/NAME)."""
    return Path(get_package_share_directory('ufo_bringup')) / 'config' / name


def _shipped_flight_config(helix: bool) -> FlightConfig:
    """What the controller flies with controller.yaml (+ controller_trajectory.yaml)."""
    values = load_node_parameters(_bringup_config('controller.yaml'), 'controller')
    if helix:
        values.update(load_node_parameters(_bringup_config('controller_trajectory.yaml'),
                                           'controller'))
    return FlightConfig.from_parameters(values)


def _helix_plan():
    """The HelixPlan the controller flies with controller.yaml + controller_trajectory.yaml."""
    return _shipped_flight_config(helix=True).helix


def _ros_value(value) -> str:
    """``value`` (a config field's: bool, number, str, tuple) as a ``-p name:=value`` text."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, tuple):
        return '[' + ', '.join(_ros_value(item) for item in value) + ']'
    return repr(value) if isinstance(value, float) else str(value)


def variant_parameters(algorithm: str, a_hat_error: float, payload_guess_error: float,
                       seed: int, helix: bool) -> tuple:
    """The ``-p name:=value`` arguments (controller's, calibration node's) that make the graph
    fly ``algorithm`` (ufo_sim.core.variants) with these model errors; empty lists for ours
    without errors (the shipped parameters files as they are)."""
    base = _shipped_flight_config(helix)
    base_options = CalibrationOptions()
    settings = algorithm_settings(algorithm, base, base_options)
    controller = [arg for name, value in changed_parameters(settings.flight_config,
                                                            base).items()
                  for arg in ('-p', f'{name}:={_ros_value(value)}')]
    calibration = []
    # The node's estimate_biases switches between our options and CalibrationOptions.paper().
    if settings.calibration_options.estimate_biases != base_options.estimate_biases:
        calibration += ['-p', f'estimate_biases:='
                              f'{_ros_value(settings.calibration_options.estimate_biases)}']
    if settings.accept_poor_fit:
        calibration += ['-p', 'accept_poor_fit:=true']
    if a_hat_error:
        calibration += ['-p', f'a_hat_error:={a_hat_error!r}', '-p', f'a_hat_error_seed:={seed}']
    if payload_guess_error:
        calibration += ['-p', f'payload_guess_error:={payload_guess_error!r}']
    return controller, calibration


class _OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line ('demo: ...', exit 2) instead of usage + error."""

    def error(self, message):
        self.exit(2, f'demo: {message}\n')


def _finite_number(what: str, finite: str):
    """An argparse type: a finite float; the errors say 'expected WHAT' and 'expected FINITE'."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'expected {what}, got {text!r}') from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f'expected {finite}, got {text!r}')
        return value
    return parse


_finite_seconds = _finite_number('seconds', 'a finite number of seconds')
_fraction = _finite_number('a number', 'a finite number')


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected an integer, got {text!r}') from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f'expected an integer in [0, {MAX_SEED}], got {value}')
    return value


def _namespace(text: str) -> str:
    """A ROS namespace, '/' prepended when missing ('uav1' -> '/uav1')."""
    if not text:        # an unset shell variable, most likely: the root namespace is '/'
        raise argparse.ArgumentTypeError("'' is empty: expected a ROS namespace such as 'uav1'")
    namespace = text if text.startswith('/') else '/' + text
    try:
        validate_namespace(namespace)
    except InvalidNamespaceException as err:
        # rclpy's message is three lines (the reason, the name, a caret under the fault)
        reason = str(err).splitlines()[0].removeprefix('Invalid namespace: ').rstrip(':')
        raise argparse.ArgumentTypeError(f'{text!r} is not a ROS namespace: {reason}') from None
    return namespace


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
    parser.add_argument('--no-hand-off', action='store_true',
                        help='with --single-process: /ufo/imu, mocap and the commands between '
                             'the sim and the controller, and the module IMUs to the aggregator, '
                             'over DDS too (sim_graph --no-hand-off)')
    parser.add_argument('--profile', default=DEFAULT_PROFILE, metavar='ideal|hardware|FILE',
                        help=f'the sim profile (default {DEFAULT_PROFILE}; docs/sim_profiles.md)')
    parser.add_argument('--namespace', type=_namespace, default=DEFAULT_NAMESPACE,
                        metavar='NAME', help=f'the ROS namespace of the whole graph (default '
                                             f'{DEFAULT_NAMESPACE}); demos of different '
                                             f'namespaces fly apart in one ROS_DOMAIN_ID')
    parser.add_argument('--algorithm', choices=ALGORITHM_NAMES, default=DEFAULT_ALGORITHM,
                        help="ufo (ours, default), paper (the paper's whole algorithm) or se3 "
                             "(our calibration, the SE(3) baseline)")
    parser.add_argument('--a-hat-error', type=_fraction, default=0.0, metavar='F',
                        help='fly with every A-hat entry times 1 + F or 1 - F (signs from the '
                             'seed), F in [0, 0.9] (default 0)')
    parser.add_argument('--payload-guess-error', type=_fraction, default=0.0, metavar='F',
                        help='calibrate with the payload-mass guess times 1 + F, F in (-1, 10) '
                             '(-0.4: 40 %% low; default 0)')
    args = parser.parse_args(argv)
    try:
        check_a_hat_error(args.a_hat_error, '--a-hat-error')
        check_payload_guess_error(args.payload_guess_error, '--payload-guess-error')
    except ModelErrorError as err:
        parser.error(str(err))
    if args.flight_seconds is None:
        args.flight_seconds = Mission.default_flight_s(
            _helix_plan() if args.trajectory == 'helix' else None)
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
    """Until something subscribes to ``topic`` (absolute)."""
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
            print(f'[demo] {node.graph_name(CALIBRATION_PROGRESS)} stopped at '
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
    modules_path = _bringup_config('modules_paper.yaml')
    try:
        platform = load_platform(platform_path)
        model = build_model(platform, load_modules(modules_path))
    except (PlatformError, ModuleSpecError) as err:
        raise DemoError(f'platform {platform_path}: {err}') from None
    try:
        faults = load_faults(args.faults, model.num_rotors) if args.faults else None
    except FaultFileError as err:
        raise DemoError(f'--faults {err}') from None
    try:
        load_sim_profile(args.profile)     # a bad file is refused before any node starts
    except SimProfileError as err:
        raise DemoError(f'--profile {err}') from None
    stamp = time.strftime('%Y%m%d-%H%M%S')
    out = args.out or Path('runs') / f'{platform.name}-seed{args.seed}-{stamp}'
    _make_output_dir(out)

    mission = Mission(calibration_s=args.calibration_seconds, flight_s=args.flight_seconds,
                      helix=_helix_plan() if args.trajectory == 'helix' else None)
    n = len(platform.spins)
    print(f'[demo] platform {platform.name} ({n} propelling modules, {model.mass:.3f} kg), '
          f'seed {args.seed}, namespace {args.namespace}, ROS_DOMAIN_ID '
          f'{os.environ.get("ROS_DOMAIN_ID", "0")}, output {out}', flush=True)
    procs = NodeProcesses(out / 'logs')
    # rclpy's own SIGTERM handler only shuts its context down: the main thread would keep
    # waiting for sim time that no longer comes, with every node still running.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    raise_on_stop_signals()
    # In one process in lockstep no node lags the sim: each tick ends once every event it
    # caused is handled (SimNode._drain), the calibration node's sets included, so the paused
    # sim's calibration node holds the window's last set. The demo then leaves the progress
    # (100 Hz) alone: a reader in this process cost the graph's process about 48 us more per
    # set, about 10 us per tick (docs/architecture.md, "One process").
    follow_calibration = not args.single_process or args.real_time
    node = DemoNode(args.namespace, follow_calibration)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    summary = {'platform': platform.name, 'seed': args.seed, 'profile': args.profile,
               'algorithm': args.algorithm, 'a_hat_error': args.a_hat_error,
               'payload_guess_error': args.payload_guess_error,
               'namespace': args.namespace, 'crashed': False,
               'mode': 'real time' if args.real_time else 'lockstep',
               'single_process': args.single_process,
               'num_rotors': n, 'mass_kg': round(model.mass, 4), 'trajectory': args.trajectory,
               'faults': list(faults.given) if faults else []}
    t_end = mission.end_s
    try:
        _start_graph(procs, node, args, mission, platform, platform_path, modules_path, out)
        print(f'[demo] calibrating: {mission.calibration_s:.0f} s of hand motion in the sim',
              flush=True)
        while node.sim_time <= 0.0:        # the real-time factor counts from the first tick
            procs.check_alive()
            time.sleep(0.01)
        wall_start = time.monotonic()
        _wait_for_sim_time(node, procs, mission.calibration_s, t_end, wall_start, 'calibration')
        if follow_calibration:
            _wait_for_last_calibration_set(node, procs, mission.calibration_s)
        try:
            node.call(CALIBRATION_FINISH)
        except DemoError as err:
            summary.update(crashed=False, calibration=None, error=str(err))
            raise
        node.call(SIM_RESUME)
        deadline = time.monotonic() + 10.0
        while node.config_matrix is None and time.monotonic() < deadline:
            time.sleep(0.05)
        if node.config_matrix is None:
            raise DemoError(f'no A-hat on {node.graph_name(CONFIG_MATRIX)} after the '
                            f'calibration finished')
        m = node.config_matrix
        summary['calibration'] = calibration_errors(
            np.reshape(m.module_positions, (-1, 3)), model.imu_positions_body,
            np.reshape(m.module_rotations, (-1, 3, 3)), model.imu_rotations)
        summary['calibration']['mass_estimate_kg'] = round(m.mass, 4)
        print(f'[demo] calibrated: position RMSE {summary["calibration"]["position_rmse_cm"]:.2f}'
              f' cm, rotation RMSE {summary["calibration"]["rotation_rmse_deg"]:.2f} deg, '
              f'mass {m.mass:.3f} kg (true {model.mass:.3f})', flush=True)

        _wait_for_sim_time(node, procs, mission.takeoff_s, t_end, wall_start, 'settling')
        node.call(ARM)
        node.call(TAKEOFF)
        node.call(SIM_RESUME)
        print(f'[demo] take-off at sim {mission.takeoff_s:.1f} s', flush=True)
        _wait_for_sim_time(node, procs, mission.land_s, t_end, wall_start, 'flying')
        try:
            node.call(LAND)
        except DemoError as err:
            print(f'[demo] {err}', flush=True)
        node.call(SIM_RESUME)
        _wait_for_sim_time(node, procs, t_end, t_end, wall_start, 'landing')
        wall = time.monotonic() - wall_start
        summary['real_time_factor'] = round(t_end / wall, 2)
        summary['sim_seconds'] = t_end
        summary['wall_seconds'] = round(wall, 1)
    except (KeyboardInterrupt, StopSignal) as err:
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
            _finish_summary(summary, out, mission, args.namespace,
                            _withheld_commands(faults, mission))
    return 0 if not summary['crashed'] else 1


def _start_graph(procs: NodeProcesses, node: DemoNode, args, mission: Mission, platform,
                 platform_path: Path, modules_path: Path, out: Path) -> None:
    """Start the graph's nodes, every one under the demo's namespace (graph_ros_args), in the
    order the run needs: the two recorders, subscribed before anything publishes; imu_aggregator,
    calibration and controller; the calibration window opened; then the sim, which ticks once
    its consumers are subscribed. With --single-process every node runs in one sim_graph process
    (ufo_sim.graph) with the same arguments, and the sim waits paused for the start call. The one
    place the demo starts nodes."""
    namespace = args.namespace

    def topic(name: str) -> str:
        return absolute(name, namespace)

    sim_time = ['-p', 'use_sim_time:=true']
    recorded = '[' + ','.join(f"'{topic(t)} {m}'" for t, m in RECORDED_TOPICS.items()) + ']'
    # The module IMUs of the calibration window, for `calibrate_bag RUN/calibration.mcap`.
    imu_topics = [topic(module_imu_topic(i)) for i in range(len(platform.spins) + 1)]
    spin = '[' + ','.join(f"'{s}'" for s in platform.spins) + ']'
    trajectory_params = (['--params-file', str(_bringup_config('controller_trajectory.yaml'))]
                         if mission.helix is not None else [])
    profile = (args.profile if args.profile in PROFILE_NAMES
               else str(Path(args.profile).resolve()))
    fault_params = ['-p', f'faults_file:={args.faults.resolve()}'] if args.faults else []
    pause_times = '[' + ', '.join(str(t) for t, _ in mission.timeline()) + ']'
    controller_variant, calibration_variant = variant_parameters(
        args.algorithm, args.a_hat_error, args.payload_guess_error, args.seed,
        helix=mission.helix is not None)
    graph = {   # name: (package, executable, ROS arguments), in start order
        'recorder': ('ufo_sim', 'recorder', [
            *sim_time, '-p', f'output:={(out / "flight.mcap").resolve()}', '-p',
            f'topics:={recorded}']),
        'calibration_recorder': ('ufo_sim', 'recorder', [
            *sim_time, '-r', '__node:=calibration_recorder', '-p',
            f'output:={(out / "calibration.mcap").resolve()}', '-p', 'topics:=[' + ','.join(
                f"'{imu} sensor_msgs/msg/Imu'" for imu in imu_topics) + ']']),
        'imu_aggregator': ('ufo_estimation', 'imu_aggregator', [
            '--params-file', str(_bringup_config('imu_aggregator.yaml')), *sim_time,
            '-p', f'num_propelling_modules:={len(platform.spins)}',
            '-p', 'reliability:=reliable']),
        'calibration': ('ufo_estimation', 'calibration', [
            '--params-file', str(_bringup_config('calibration.yaml')),
            *sim_time, '-p', f'spin:={spin}', '-p', f'modules_file:={modules_path}',
            '-p', f'output_file:={(out / "calibration.yaml").resolve()}',
            *calibration_variant]),
        'controller': ('ufo_control', 'controller', [
            '--params-file', str(_bringup_config('controller.yaml')),
            *trajectory_params, *sim_time, '-p', 'sensor_reliability:=reliable',
            *controller_variant]),
        'sim': ('ufo_sim', 'sim', [
            '--params-file', str(_bringup_config('sim.yaml')),
            '-p', f'platform:={platform_path.resolve()}', '-p', f'seed:={args.seed}',
            '-p', f'calibration_seconds:={mission.calibration_s}',
            '-p', f'lockstep:={not args.real_time}', '-p', f'pause_times:={pause_times}',
            '-p', f'takeoff_time:={mission.takeoff_s}', '-p', f'profile:={profile}',
            *fault_params,
            '-p', f"wait_for_subscribers:=['{topic(IMU)}', '{topic(MOCAP_POSE)} 2', "
                  f"'{topic(GROUND_TRUTH)}']"]),
    }
    graph = {name: (package, executable, [*graph_ros_args(namespace), *ros_args])
             for name, (package, executable, ros_args) in graph.items()}
    if args.single_process:
        graph['sim'][2].extend(['-p', 'start_paused:=true'])
        options = ['--no-hand-off'] if args.no_hand_off else []
        procs.start('ufo_sim', 'sim_graph', options + graph_arguments(
            (executable, ros_args) for _, executable, ros_args in graph.values()))
        _wait_for_subscriber(node, procs, topic(IMU_SET))     # the calibration node is up
        node.call(CALIBRATION_START)
        node.call(SIM_RESUME)
        return
    procs.start(*graph['recorder'])
    _wait_for_subscriber(node, procs, topic(GROUND_TRUTH))
    procs.start(*graph['calibration_recorder'], name='calibration_recorder')
    for imu in imu_topics:
        _wait_for_subscriber(node, procs, imu)
    for name in ('imu_aggregator', 'calibration', 'controller'):
        procs.start(*graph[name])
    node.call(CALIBRATION_START)
    procs.start(*graph['sim'])

def _flight_tracks(bag: Path, namespace: str):
    """From the flight bag, times in sim seconds from the message stamps: ground truth (K, 8:
    t x y z qx qy qz qw), setpoints (L, 4: t x y z), V_s (J, 2: t v_s), the rotor commands
    (C, 1 + N: t and the thrusts, N), the flight events [(t, kind, message)] and the messages
    missing per fixed-rate stream (absolute topic -> count)."""
    def topic(name: str) -> str:
        return absolute(name, namespace)

    streams = {topic(name): period for name, period in STREAM_PERIODS_S.items()}
    messages = read_messages(bag, [*streams, topic(SETPOINT), topic(CONTROLLER_STATE),
                                   topic(FLIGHT_EVENTS)])
    truth = np.array([(stamp_seconds(m.header.stamp), m.pose.pose.position.x,
                       m.pose.pose.position.y, m.pose.pose.position.z, m.pose.pose.orientation.x,
                       m.pose.pose.orientation.y, m.pose.pose.orientation.z,
                       m.pose.pose.orientation.w)
                      for _, m in messages[topic(GROUND_TRUTH)]]).reshape(-1, 8)
    setpoints = np.array([(stamp_seconds(m.header.stamp), m.position.x, m.position.y, m.position.z)
                          for _, m in messages[topic(SETPOINT)]]).reshape(-1, 4)
    lyapunov = np.array([(stamp_seconds(m.header.stamp), m.v_s)
                         for _, m in messages[topic(CONTROLLER_STATE)]]).reshape(-1, 2)
    commands = [(stamp_seconds(m.header.stamp), np.asarray(m.thrust, dtype=float))
                for _, m in messages[topic(ROTOR_THRUSTS)]]
    # before an A-hat the controller commands no rotor: those commands are empty (all zero)
    width = max((len(thrust) for _, thrust in commands), default=0)
    thrust = np.zeros((len(commands), 1 + width))
    for row, (t, command) in zip(thrust, commands):
        row[0] = t
        row[1:1 + len(command)] = command
    events = [(stamp_seconds(m.header.stamp), m.kind, m.message)
              for _, m in messages[topic(FLIGHT_EVENTS)]]
    missing = {name: missing_samples(np.array([stamp_seconds(m.header.stamp)
                                               for _, m in messages[name]]), period)
               for name, period in streams.items()}
    return truth, setpoints, lyapunov, thrust, events, missing


def _withheld_commands(faults, mission: Mission) -> int:
    """Ticks of the run whose /ufo/imu an imu_stale fault withheld: no /ufo/rotor_thrusts
    answers them, and the bag's gap count must not call them lost."""
    if faults is None:
        return 0
    ticks = np.arange(round(mission.end_s * STREAM_RATE_HZ) + 1) / STREAM_RATE_HZ
    return sum(faults.attitude_missing(t - mission.takeoff_s) for t in ticks)


def _finish_summary(summary: dict, out: Path, mission: Mission, namespace: str,
                    withheld_commands: int = 0) -> None:
    """The flight's figures from OUT/flight.mcap (ufo_sim.core.summary.flight_summary), the
    plots, OUT/summary.json and the result table."""
    try:
        truth, setpoints, lyapunov, thrust, events, missing = _flight_tracks(
            out / 'flight.mcap', namespace)
    except BagReadError as err:
        summary['error'] = f'flight bag: {err}'
    else:
        commands = absolute(ROTOR_THRUSTS, namespace)
        missing[commands] = max(0, missing[commands] - withheld_commands)
        summary['bag_missing_messages'] = missing
        for topic, count in missing.items():
            if count:
                print(f'[demo] WARNING: flight.mcap is missing {count} {topic} messages '
                      f'(the recorder fell behind)', flush=True)
        summary.update(flight_summary(mission, truth, setpoints, thrust, events,
                                      summary['faults']))
        if np.any(truth[:, 0] >= mission.takeoff_s):
            plot_flight(out, truth[:, 0] - mission.takeoff_s, truth[:, 1:4],
                        setpoints[:, 0] - mission.takeoff_s, setpoints[:, 1:4],
                        lyapunov[:, 0] - mission.takeoff_s, lyapunov[:, 1])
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
    except (DemoError, NodeProcessError) as err:
        print(f'demo: {err}', file=sys.stderr, flush=True)
        sys.exit(1)
    except KeyboardInterrupt:
        print('demo: interrupted', file=sys.stderr)
        sys.exit(130)
    except StopSignal as err:
        print(f'demo: stopped by {err}', file=sys.stderr, flush=True)
        sys.exit(128 + signal.Signals[str(err)].value)


if __name__ == '__main__':
    main()
