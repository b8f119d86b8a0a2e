"""sim: the PyBullet simulation of a ufo platform as a ROS 2 node.

Thin node around ufo_sim.core.engine.SimulationEngine. It owns time: it publishes /clock, and in
lockstep (the default) it advances one control tick only once /ufo/rotor_thrusts stamped with that
tick's /ufo/imu sample has arrived, so a run repeats for a seed and is as fast as the graph
allows. With ``lockstep:=false`` it runs paced at ``real_time_factor`` with the newest command.

``profile`` picks the sim profile (hardware, the default: aerodynamics, wind, per-module rotors and
batteries; or ideal, the controller's own model; docs/sim_profiles.md). ``faults_file`` injects the
faults of a fault file (ufo_sim.core.faults; flight faults count from ``takeoff_time``, the sim time
of the take-off command). On a tick whose /ufo/imu an imu_stale fault withholds, it publishes no
/ufo/imu, waits for no answer and applies the newest command it has.

It stops advancing at each of ``pause_times`` (sim seconds) until /ufo/sim/resume is called, so a
mission script can act on exact ticks; ``start_paused`` waits for it before the first tick too.

Publishes (default namespace, docs/topics.md; frames REP-103: world ENU, body FLU):
  /clock                     rosgraph_msgs/Clock
  /ufo/module_<i>/imu        sensor_msgs/Imu, module i frame, 100 Hz
  /ufo/imu                   sensor_msgs/Imu with orientation, control module, 150 Hz
  /ufo/mocap/pose            geometry_msgs/PoseStamped, world, 75 Hz, 100-300 ms late
  /ufo/sim/ground_truth      nav_msgs/Odometry, reference point (GC of the IMUs, body axes)
"""

import time
from dataclasses import dataclass

import numpy as np
import rclpy
from ament_index_python.packages import get_package_share_directory
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger
from ufo_common.core.rotation import quaternion_to_matrix
from ufo_common.core.modules import load_modules
from ufo_common.core.parameters import nested, parameter
from ufo_common.core.stamps import seconds_to_fields, stamp_seconds
from ufo_common.node_support import declare_config, node_values, run_node, watch_config
from ufo_common.qos import topic_qos
from ufo_common.stamps import time_msg
from ufo_common.topics import (CLOCK, DEFAULT_NAMESPACE, GROUND_TRUTH, IMU, MOCAP_POSE, MODULE_IMU,
                               ROTOR_THRUSTS, SIM_RESUME, module_imu)
from ufo_msgs.msg import RotorThrusts

from ufo_sim.core.engine import (SimConfig, SimulationEngine,
                                 sim_config_from_parameters)
from ufo_sim.core.faults import load_faults
from ufo_sim.core.platform import build_model, load_platform, paper_platform_path
from ufo_sim.core.profiles import DEFAULT_PROFILE, PROFILE_NAMES
from ufo_sim.core.sensors import ImuErrorConfig

# The sim's sensor publishers differ from the contract (ufo_common.topics) on purpose: reliable
# (a lockstep run repeats exactly) and deep enough that a slow reliable reader (a recorder or the
# aggregator on a loaded machine, up to seconds behind the lockstep, which waits for the
# controller only) loses nothing.
SENSOR_RELIABILITY, SENSOR_PUB_DEPTH = 'reliable', 1000
# The module IMUs keep their history for late-matched transient-local subscribers (volatile
# ones match as well). The demo's aggregator stays volatile: a history burst arriving after the
# first live samples reached it out of order, and the calibration lost a tenth of its accuracy;
# the lockstep's discovery_settle is what keeps a late match from costing samples.
MODULE_IMU_DURABILITY = 'transient_local'
COMMAND_DEPTH = 10              # the lockstep reads the newest command only


_SIM = SimConfig()
# Taken while the sim runs; every other parameter built the engine or its pacing.
RUNTIME_PARAMETERS = ('resend_timeout', 'clock_divider', 'ground_truth_divider',
                      'module_imus_in_flight')


@dataclass(frozen=True)
class SimNodeConfig:
    """The sim node's parameters; the engine's defaults are SimConfig's (and ImuErrorConfig's,
    under imu.*). calibration_seconds is the node's own: the paper's 60 s of hand motion (the
    engine's SimConfig default, 0, is its API's: no hand motion unless asked). Runtime changes:
    RUNTIME_PARAMETERS only."""
    platform: str = parameter('A', description='platform A..F of the paper or a platform file '
                                               'path')
    modules_file: str = parameter('', description="MODULES.yaml of the module hardware (empty: "
                                                  "the paper's modules)")
    seed: int = parameter(0, low=0, high=2**31 - 1,
                          description='seed of every random draw (sensor errors, hand motion, '
                                      'latency)')
    calibration_seconds: float = parameter(
        60.0, unit='s', low=0.0, high=3600.0,
        description='hand motion for calibration before the flight phase (0: none)')
    still_seconds: float = parameter(_SIM.calibration_still_seconds, unit='s', low=0.0,
                                     high=60.0,
                                     description='still seconds at the start of the hand motion')
    lockstep: bool = parameter(True, description='advance only once the command for the tick '
                                                 'arrived (false: paced at real_time_factor '
                                                 'with the newest command)')
    real_time_factor: float = parameter(1.0, low=0.01, high=100.0,
                                        description='pace of the real-time mode (lockstep false)')
    pause_times: tuple = parameter((-1.0,), unit='s',
                                   description=f'sim times to pause at until {SIM_RESUME.name}; '
                                               'negative: none')
    wait_for_subscribers: tuple = parameter(
        (IMU.name, MOCAP_POSE.name),
        description="lockstep: 'TOPIC' or 'TOPIC COUNT' entries that must have (COUNT, default "
                    "1) subscribers before the first tick (the module IMU topics too when there "
                    "is a calibration phase), so no consumer misses the start")
    discovery_settle: float = parameter(
        3.0, unit='s, wall', low=0.0, high=60.0,
        description="lockstep: once every required subscriber is seen, wait this long before "
                    "the first tick: a subscriber matches the sim's writers seconds after the "
                    "sim saw it (2-5 s seen on a 2-core CI machine), and what is sent before "
                    "that is lost to it")
    start_paused: bool = parameter(
        False, description=f"wait for {SIM_RESUME.name} before the first tick (after the "
                           f"lockstep's wait for subscribers), so a mission script acts first "
                           f"on a graph started at once (sim_graph)")
    resend_timeout: float = parameter(0.25, unit='s, wall', low=0.01, high=10.0,
                                      description='lockstep: re-send the tick after this long '
                                                  'without its command')
    duration: float = parameter(0.0, unit='s', low=0.0, high=1e6,
                                description='stop after this many sim seconds (0: run until '
                                            'shut down)')
    module_imus_in_flight: bool = parameter(
        False, description=f'keep streaming {MODULE_IMU.name} after calibration (nothing in the '
                           'flight path reads them; off saves the lockstep a third of its '
                           'messages)')
    clock_divider: int = parameter(
        3, low=1, high=1000,
        description='publish /clock every n-th tick (and at every pause): every node receives '
                    'it, and the nodes act on message stamps, not on the clock')
    ground_truth_divider: int = parameter(3, low=1, high=1000,
                                          description=f'publish {GROUND_TRUTH.name} every n-th '
                                                      'tick')
    mocap_latency_min: float = parameter(_SIM.mocap_latency_s[0], name='mocap.latency_min',
                                         unit='s', low=0.0, high=2.0,
                                         description='mocap latency lower bound (the paper: '
                                                     '100-300 ms)')
    mocap_latency_max: float = parameter(_SIM.mocap_latency_s[1], name='mocap.latency_max',
                                         unit='s', low=0.0, high=2.0,
                                         description='mocap latency upper bound')
    mocap_drop_probability: float = parameter(_SIM.mocap_drop_probability,
                                              name='mocap.drop_probability', low=0.0, high=1.0,
                                              description='probability a mocap sample is lost')
    motor_time_constant: float = parameter(_SIM.motor_time_constant_s, unit='s', low=0.0,
                                           high=1.0, description='first-order motor lag')
    faults_file: str = parameter('', description='fault file to inject (ufo_sim.core.faults '
                                                 'schema; empty: none)')
    profile: str = parameter(DEFAULT_PROFILE,
                             description=f'sim profile: {" | ".join(PROFILE_NAMES)} or a profile '
                                         f'file (ufo_sim.core.profiles, docs/sim_profiles.md)')
    takeoff_time: float = parameter(0.0, unit='s', low=0.0, high=1e6,
                                    description="sim time of the take-off command: the origin "
                                                "of the flight faults' times")
    imu: ImuErrorConfig = nested(ImuErrorConfig, prefix='imu.')


class SimNode(Node):

    def __init__(self, **kwargs):
        super().__init__('sim', namespace=kwargs.pop('namespace', DEFAULT_NAMESPACE), **kwargs)
        node_config = declare_config(self, SimNodeConfig)

        platform_spec = node_config.platform
        platform_path = (paper_platform_path(platform_spec)
                         if len(platform_spec) == 1 else platform_spec)
        platform = load_platform(platform_path)
        modules = load_modules(node_config.modules_file or _default_modules_file())
        self.model = build_model(platform, modules)
        config = sim_config_from_parameters(node_values(self, SimNodeConfig))
        rng = np.random.default_rng(node_config.seed)
        faults_file = node_config.faults_file
        faults = load_faults(faults_file, self.model.num_rotors) if faults_file else None
        self.engine = SimulationEngine(self.model, config, rng, faults=faults,
                                       takeoff_s=node_config.takeoff_time)
        self._lockstep = node_config.lockstep
        self._rtf = node_config.real_time_factor
        self._discovery_settle = node_config.discovery_settle
        self._duration = node_config.duration
        self._wait_for = [_subscriber_requirement(entry) for entry in
                          node_config.wait_for_subscribers if entry]
        self._take_settings(node_config)
        watch_config(self, SimNodeConfig, self._reconfigure)
        pause_times = node_config.pause_times
        if not np.all(np.isfinite(pause_times)):    # NaN would drop out of the pauses silently
            raise ValueError(f'parameter pause_times: expected finite sim times (s), got '
                             f'{list(pause_times)}')
        self._pauses = sorted(t for t in pause_times if t >= 0)
        self._start_paused = node_config.start_paused
        self._resumed = False
        self._ticks = 0
        self._command = None            # newest RotorThrusts
        self._awaited_stamp = None      # the stamp _wait_for_command waits for an answer to
        self._answer = None             # the RotorThrusts stamped with it, once arrived
        self.commands_received = 0
        self._mocap_reader = self._imu_reader = None    # the in-process controller's (hand_off)
        self._module_readers = None     # the in-process aggregator's, module 0 first

        n = self.model.num_rotors
        self._clock_pub = self.create_publisher(Clock, CLOCK.name, topic_qos(CLOCK))
        self._module_pubs = [
            self.create_publisher(Imu, module_imu(i).name, topic_qos(
                module_imu(i), SENSOR_RELIABILITY, SENSOR_PUB_DEPTH, MODULE_IMU_DURABILITY))
            for i in range(n + 1)]
        self._imu_pub, self._mocap_pub, self._truth_pub = (
            self.create_publisher(msg_type, topic.name,
                                  topic_qos(topic, SENSOR_RELIABILITY, SENSOR_PUB_DEPTH))
            for msg_type, topic in ((Imu, IMU), (PoseStamped, MOCAP_POSE),
                                    (Odometry, GROUND_TRUTH)))
        self._command_sub = self.create_subscription(
            RotorThrusts, ROTOR_THRUSTS.name, self._on_command,
            topic_qos(ROTOR_THRUSTS, depth=COMMAND_DEPTH))
        self.create_service(Trigger, SIM_RESUME.name, self._on_resume)
        self._zero = np.zeros(n)
        self._build_messages(n)
        self.get_logger().info(
            f'platform {platform.name}: {n} rotors, {self.model.mass:.3f} kg, '
            f'{"lockstep" if self._lockstep else f"real time x{self._rtf}"}, sim profile '
            f'{config.profile.name if config.profile else "ideal"}')

    def _take_settings(self, config: 'SimNodeConfig') -> None:
        self._resend_timeout = config.resend_timeout
        self._gt_divider = config.ground_truth_divider
        self._clock_divider = config.clock_divider
        self._module_imus_in_flight = config.module_imus_in_flight
        self.engine.module_imus_in_flight = config.module_imus_in_flight

    def _reconfigure(self, config: 'SimNodeConfig', names: tuple):
        """A runtime parameter change: the output settings are taken at once; the rest built
        the engine and its pacing at start-up and are refused."""
        fixed = [name for name in names if name not in RUNTIME_PARAMETERS]
        if fixed:
            return (f'fixed once the sim runs (restart it); changeable: '
                    f'{", ".join(RUNTIME_PARAMETERS)}')
        self._take_settings(config)
        return None

    def _on_command(self, msg: RotorThrusts) -> None:
        self._command = msg
        self.commands_received += 1
        if self._answer is None and self._awaited_stamp is not None \
                and msg.header.stamp == self._awaited_stamp:
            self._answer = msg              # the lockstep's: _wait_for_command returns it

    @property
    def hand_off_topics(self) -> tuple:
        """The resolved /ufo/imu, /ufo/mocap/pose and /ufo/rotor_thrusts names the node
        writes and reads (the in-process hand-off connects it to a controller with the same
        three)."""
        return (self._imu_pub.topic_name, self._mocap_pub.topic_name, self._command_topic)

    def hand_off(self, on_mocap, on_imu):
        """In-process hand-off (sim_graph): ``on_mocap(msg)`` and ``on_imu(msg)`` are called
        with each /ufo/mocap/pose and /ufo/imu message as it is published (still published for
        every other reader), and the node drops its /ufo/rotor_thrusts subscription: the
        returned callback is to be called with every command instead. The calls keep the order
        of events of the DDS path: a mocap sample at its publication, /ufo/imu after the tick's
        last publication (where its DDS reader took it: after the tick's earlier events and
        before the /clock of that tick takes effect), and a lockstep tick ends only once every
        event queued before its answer is handled (_drain). Each reader counts as a subscriber
        of its topic for wait_for_subscribers."""
        self.destroy_subscription(self._command_sub)
        self._mocap_reader, self._imu_reader = on_mocap, on_imu
        return self._on_command

    @property
    def module_imu_topics(self) -> tuple:
        """The resolved module IMU topics the node writes, module 0 first."""
        return tuple(publisher.topic_name for publisher in self._module_pubs)

    def hand_off_module_imus(self, readers) -> None:
        """In-process hand-off (sim_graph) of the module IMUs: ``readers[i](msg)`` is called
        with each module i sample right after its publication (still published for every
        other reader: the calibration recorder). The aggregator then handles a sample at its
        publication instead of later in the tick's queue: its verdicts and sets follow the
        stamps alone, so they are the same, and its sets reach the calibration node in the
        same order; each reader counts as a subscriber of its topic for
        wait_for_subscribers."""
        readers = list(readers)
        if len(readers) != len(self._module_pubs):
            raise ValueError(f'hand_off_module_imus: expected {len(self._module_pubs)} readers '
                             f'(modules 0..{len(self._module_pubs) - 1}), got {len(readers)}')
        self._module_readers = readers

    def _on_resume(self, _request, response):
        self._resumed = True
        response.success, response.message = True, f'resumed at {self.engine.time_s:.3f} s'
        return response

    # --- publishing ---------------------------------------------------------------------------
    def _build_messages(self, n: int) -> None:
        """One message object per published stream, filled anew each tick: publish serialises
        it at once, and building an Imu (three 9-element covariance arrays) per sample was a
        large part of the sim node's share of a lockstep tick."""
        self._clock_msg = Clock()
        self._mocap_msg = PoseStamped()
        self._mocap_msg.header.frame_id = 'world'
        self._module_msgs = []
        for module_id in range(n + 1):
            msg = Imu()
            msg.header.frame_id = f'module_{module_id}'
            msg.orientation_covariance[0] = -1.0
            self._module_msgs.append(msg)
        self._attitude_msg = Imu()
        self._attitude_msg.header.frame_id = 'module_0'
        self._odom_msg = Odometry()
        self._odom_msg.header.frame_id = 'world'
        self._odom_msg.child_frame_id = 'base_link'

    def publish(self, out) -> None:
        # Mocap delivered in (t_{k-1}, t_k] goes out before /ufo/imu at t_k: one participant's
        # samples reach the controller in the order sent, so step k always sees them (a lockstep
        # run repeats exactly). /ufo/imu then goes out before the rest: its answer is what the
        # lockstep waits for.
        msg = self._mocap_msg
        for sample in out.mocap:
            _fill_stamp(msg.header.stamp, sample.stamp_s)
            _fill_vector(msg.pose.position, sample.position)
            _fill_quaternion(msg.pose.orientation, sample.quaternion)
            self._mocap_pub.publish(msg)
            if self._mocap_reader is not None:
                self._mocap_reader(msg)
        if out.attitude is not None:
            self._publish_attitude(out.attitude)
        # At a pause tick /clock waits for the pause itself (see _pause_if_due).
        if self._ticks % self._clock_divider == 0 and not self._pause_due(out.time_s):
            self._publish_clock(out.time_s)
        module_imu = out.module_imu if (out.phase == 'calibration'
                                        or self._module_imus_in_flight) else ()
        for sample in module_imu:
            msg = self._module_msgs[sample.module_id]
            _fill_stamp(msg.header.stamp, sample.stamp_s)
            _fill_vector(msg.angular_velocity, sample.gyro)
            _fill_vector(msg.linear_acceleration, sample.accel)
            self._module_pubs[sample.module_id].publish(msg)
            if self._module_readers is not None:
                self._module_readers[sample.module_id](msg)
        if self._ticks % self._gt_divider == 0:
            truth = out.truth
            odom = self._odom_msg
            _fill_stamp(odom.header.stamp, out.time_s)
            _fill_vector(odom.pose.pose.position, truth.position)
            _fill_quaternion(odom.pose.pose.orientation, truth.quaternion)
            # nav_msgs/Odometry twist is in child_frame_id: body axes
            rotation_t = quaternion_to_matrix(*truth.quaternion).T
            _fill_vector(odom.twist.twist.linear, rotation_t @ truth.velocity)
            _fill_vector(odom.twist.twist.angular, truth.angular_velocity)
            self._truth_pub.publish(odom)
        if out.attitude is not None and self._imu_reader is not None:
            self._imu_reader(self._attitude_msg)

    def _publish_attitude(self, attitude) -> None:
        msg = self._attitude_msg        # kept: _wait_for_command sends it again
        _fill_stamp(msg.header.stamp, attitude.stamp_s)
        _fill_quaternion(msg.orientation, attitude.quaternion)
        _fill_vector(msg.angular_velocity, attitude.gyro)
        _fill_vector(msg.linear_acceleration, attitude.accel)
        # Handed off, /ufo/imu often has no DDS reader left (the demo records none): a volatile
        # writer's sample without a matched reader is lost to every later one anyway, and the
        # publication (40-60 us in the graph) is the larger part of the tick's saving.
        if self._imu_reader is None or self._imu_pub.get_subscription_count():
            self._imu_pub.publish(msg)

    def _publish_clock(self, t: float) -> None:
        _fill_stamp(self._clock_msg.clock, t)
        self._clock_pub.publish(self._clock_msg)

    # --- the loop -----------------------------------------------------------------------------
    def wait_for_graph(self, executor) -> None:
        """Lockstep needs someone to answer /ufo/imu, and no consumer may lose the start of a run
        to discovery (a calibration recording its first samples, the controller's filter its first
        mocap fix, a recorder its first ground truth): wait for a subscriber on each of
        ``wait_for_subscribers`` and, with a calibration phase, on every module IMU topic."""
        required = list(self._wait_for)
        if self.engine.calibration_end_s > 0.0:
            required += [(publisher.topic_name, 1) for publisher in self._module_pubs]
        last_log = time.monotonic()
        while rclpy.ok():
            waiting = [f'{self.resolve_topic_name(topic, only_expand=True)} ({count} '
                       f'subscribers)' for topic, count in required
                       if self.count_subscribers(topic) + self._direct_readers(topic) < count]
            if self.count_publishers(ROTOR_THRUSTS.name) == 0:
                waiting.append(f'a publisher of {self._command_topic}')
            if not waiting:
                settled = time.monotonic() + self._discovery_settle
                while rclpy.ok() and time.monotonic() < settled:
                    executor.spin_once(timeout_sec=0.05)
                return
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() - last_log > 5.0:
                self.get_logger().info(f'waiting for {", ".join(waiting)}')
                last_log = time.monotonic()

    def _direct_readers(self, topic: str) -> int:
        """1 for /ufo/imu, /ufo/mocap/pose and the module IMUs when they are handed to a reader
        in process."""
        name = self.resolve_topic_name(topic)
        handed = [*((self._imu_pub.topic_name, self._mocap_pub.topic_name)
                    if self._imu_reader is not None else ()),
                  *(self.module_imu_topics if self._module_readers is not None else ())]
        return int(name in handed)

    @property
    def _command_topic(self) -> str:
        return self.resolve_topic_name(ROTOR_THRUSTS.name)

    def _drain(self, executor) -> None:
        """Handles every event queued so far (the executor runs tasks and events in the order
        queued): with the answer handed over in process, the tick's other events (every node's
        callbacks, /clock) still come before the next tick, as when the answer's DDS delivery
        ended the wait. The task completes a future of no executor, whose done callback (the
        spin's end) then runs at once: a task's own would be scheduled as a second task."""
        drained = Future()
        executor.create_task(drained.set_result, None)
        executor.spin_until_future_complete(drained)

    def _wait_for_command(self, executor, stamp) -> np.ndarray:
        # _on_command compares each command's stamp with the awaited one, so this loop, which
        # runs once per event of the tick (every node's callbacks in sim_graph), does not.
        command = self._command
        if command is not None and command.header.stamp == stamp:
            if self._imu_reader is not None:
                self._drain(executor)
            return np.array(command.thrust, dtype=float)
        self._awaited_stamp, self._answer = stamp, None
        sent = time.monotonic()
        while rclpy.ok():
            if self._answer is not None:
                return np.asarray(self._answer.thrust, dtype=float)
            executor.spin_once(timeout_sec=self._resend_timeout)
            if time.monotonic() - sent > self._resend_timeout:
                self.get_logger().warning(
                    f'no {self._command_topic} for t={stamp_seconds(stamp):.3f} s: '
                    f'sending the tick again', throttle_duration_sec=5.0)
                self._imu_pub.publish(self._attitude_msg)
                if self._imu_reader is not None:
                    self._imu_reader(self._attitude_msg)
                sent = time.monotonic()
        return self._zero

    def _latest_command(self) -> np.ndarray:
        if self._command is None:
            return self._zero
        return np.asarray(self._command.thrust, dtype=float)

    def _pause_due(self, t: float) -> bool:
        return bool(self._pauses) and t >= self._pauses[0] - 1e-9

    def _pause_if_due(self, executor, t: float) -> None:
        if not self._pause_due(t):
            return
        self._pauses.pop(0)
        self._resumed = False
        # /clock reaches t only now, once the controller has answered tick t: a mission script
        # acting on it finds every node's state at t, however loaded the machine.
        self._publish_clock(t)
        self.get_logger().info(f'paused at {t:.3f} s: waiting for '
                               f'{self.resolve_topic_name(SIM_RESUME.name)}')
        self._wait_for_resume(executor)

    def _wait_for_resume(self, executor) -> None:
        while rclpy.ok() and not self._resumed:
            executor.spin_once(timeout_sec=0.05)

    def run(self, executor) -> None:
        if self._lockstep:
            self.wait_for_graph(executor)
        if self._start_paused:
            self.get_logger().info('waiting for /ufo/sim/resume before the first tick')
            self._wait_for_resume(executor)
        cpu_start = time.process_time()
        try:
            self._run_ticks(executor)
        finally:
            self._log_cpu_per_tick(time.process_time() - cpu_start)

    def _log_cpu_per_tick(self, cpu_s: float) -> None:
        """The process's CPU time over the ticks (its start-up and the waits before the first
        tick left out), per tick: in sim_graph the whole graph's cost of a tick, the figure the
        one-process speed is measured by (docs/architecture.md, "One process")."""
        if self._ticks:
            self.get_logger().info(f'{self._ticks} ticks, {cpu_s * 1e3 / self._ticks:.3f} ms '
                                   f'of CPU per tick in this process')

    def _run_ticks(self, executor) -> None:
        out = self.engine.start()
        self.publish(out)
        tick_s = self.engine.tick_s
        wall_start = time.monotonic()
        while rclpy.ok() and not (self._duration and out.time_s >= self._duration - 1e-9):
            if self._lockstep and out.attitude is None:
                # no /ufo/imu this tick (imu_stale): nothing to answer, the newest command holds
                executor.spin_once(timeout_sec=0.0)
                self._pause_if_due(executor, out.time_s)
                thrust = self._latest_command()
            elif self._lockstep:
                thrust = self._wait_for_command(executor, time_msg(out.time_s))
                self._pause_if_due(executor, out.time_s)
            else:
                self._pause_if_due(executor, out.time_s)
                executor.spin_once(timeout_sec=0.0)
                # Every event until the tick's wall time, not just the first: spin_once runs one,
                # and in one process (sim_graph) the tick's events are every node's callbacks.
                deadline = wall_start + out.time_s / self._rtf
                while (delay := deadline - time.monotonic()) > 0:
                    executor.spin_once(timeout_sec=delay)
                thrust = self._latest_command()
            if thrust.size == 0:
                thrust = self._zero       # a controller without an A-hat commands no rotor
            elif thrust.shape != self._zero.shape or not np.all(np.isfinite(thrust)):
                self.get_logger().error(
                    f'{self._command_topic} with {thrust.size} values (need '
                    f'{self._zero.size}, finite): motors off for this tick',
                    throttle_duration_sec=1.0)
                thrust = self._zero
            out = self.engine.advance(thrust)
            self._ticks += 1
            self.publish(out)
            if not self._lockstep and self._ticks % round(1.0 / tick_s) == 0:
                wall_start = _resync(wall_start, out.time_s, self._rtf)


def _subscriber_requirement(entry: str):
    """'TOPIC' or 'TOPIC COUNT' -> (TOPIC, COUNT); ValueError naming the parameter."""
    parts = entry.split()
    if len(parts) not in (1, 2) or (len(parts) == 2 and not parts[1].isdigit()):
        raise ValueError(f"wait_for_subscribers: {entry!r} is not 'TOPIC' or 'TOPIC COUNT'")
    return parts[0], int(parts[1]) if len(parts) == 2 else 1


def _resync(wall_start: float, sim_time: float, rtf: float) -> float:
    """Real-time mode: never try to catch up more than a tick after a stall."""
    behind = time.monotonic() - (wall_start + sim_time / rtf)
    return wall_start + behind if behind > 0.05 else wall_start


def _default_modules_file() -> str:
    return f'{get_package_share_directory("ufo_bringup")}/config/modules_paper.yaml'


def _fill_stamp(target, seconds: float) -> None:
    """Sets a builtin_interfaces/Time to ``seconds`` s, as time_msg does."""
    target.sec, target.nanosec = seconds_to_fields(seconds)


def _fill_vector(target, values) -> None:
    """Sets x, y, z of a Vector3 or Point from a 3-sequence."""
    target.x, target.y, target.z = np.asarray(values, dtype=float).tolist()


def _fill_quaternion(target, values) -> None:
    target.x, target.y, target.z, target.w = np.asarray(values, dtype=float).tolist()


def main(args=None):
    run_node('sim', SimNode, args, spin=lambda node, executor: node.run(executor))


if __name__ == '__main__':
    main()
