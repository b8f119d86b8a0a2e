"""mavlink_bridge: the link between the ROS graph and a PX4 v1.13 flight controller (pymavlink,
dialect common, MAVLink 2), docs/mavlink_bridge.md.

From the FC: HEARTBEAT (armed bit, mode), HIGHRES_IMU + ATTITUDE_QUATERNION -> /ufo/imu in
FLU/ENU (ufo_hardware.core.ned_enu), stamped in ROS time through the TIMESYNC offset
(core.mavlink_link.TimesyncEstimator; receive time until it converges). The streams are asked for
with MAV_CMD_SET_MESSAGE_INTERVAL at start and at every (re)connect.
To the FC: HEARTBEAT at 1 Hz as an onboard controller, each /ufo/rotor_thrusts as one
SET_ACTUATOR_CONTROL_TARGET (group 0, module k+1 -> controls[k], u from the thrust curve),
/ufo/mocap/pose as VISION_POSITION_ESTIMATE (NED/FRD, stamped with its send time) at most
``vision_max_rate``. At every (re)connect the FC's parameters are read (PARAM_REQUEST_READ from
the health timer) and judged by px4_check's rules (core.px4_parameters); with
``require_safe_parameters`` no actuator command goes out until all are safe.
Failsafe (core.mavlink_link.LinkMonitor): no HEARTBEAT for ``heartbeat_timeout`` or no
HIGHRES_IMU for ``imu_timeout`` -> actuator commands are dropped (the last one is never
repeated) and /diagnostics says so at once; on its return the streams are asked for again. A
loss while the FC is armed latches: commands stay withheld until the FC reports disarmed (PX4
does not latch its own offboard-loss action, so resuming would restart the motors).
Mode and arming on request (core.fc_commands): the Trigger services /ufo/fc/offboard, /ufo/fc/arm,
/ufo/fc/disarm and /ufo/fc/force_disarm send MAV_CMD_DO_SET_MODE / COMPONENT_ARM_DISARM in the
safe order (commands stream, OFFBOARD while disarmed, arm in OFFBOARD), refuse with the reason
when it is not safe, and answer with the FC's COMMAND_ACK (one retry). They run on a second node
with its own executor thread, so waiting for an ACK never stalls the commands.

A reader thread blocks on the link (select) and handles each message under a lock, so the
executor never waits on the serial port. Every frame in and out can be written to a .tlog
(``tlog_path``), and ``replay_tlog`` plays a .tlog into the bridge instead of a link (the FC's
frames at their recorded pace, stamped with their recorded times; nothing is sent).
"""

import math
import os
import socket
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
from ament_index_python.packages import get_package_share_directory
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger
from ufo_common.core.parameters import nested, parameter
from ufo_common.core.stamps import stamp_nanoseconds
from ufo_common.node_support import RELIABILITY, declare_config, log_at, run_node
from ufo_common.qos import topic_qos
from ufo_common.stamps import time_msg_from_nanoseconds
from ufo_common.topics import (DEFAULT_NAMESPACE, DIAGNOSTICS, FC_ARM, FC_OFFBOARD,
                               FC_REQUEST_SERVICES, IMU, MOCAP_POSE, ROTOR_THRUSTS)
from ufo_msgs.msg import RotorThrusts

from ufo_hardware.core.fc_commands import (
    MAV_RESULT_ACCEPTED,
    REQUESTS,
    CommandStream,
    FcView,
    armed_after_ack,
    decide,
    result_name,
)
from ufo_hardware.core.mavlink_link import (
    LinkConfigError,
    LinkMonitor,
    TimesyncEstimator,
    TlogWriter,
    check_fcu_url,
    read_tlog,
)
from ufo_hardware.core.px4_parameters import (
    RULE_NAMES,
    ParameterFetcher,
    decode_param_value,
    evaluate,
    unsafe,
)
from ufo_hardware.core.ned_enu import (
    FrameInputError,
    attitude_enu_flu_to_ned_frd,
    attitude_ned_frd_to_enu_flu,
    enu_to_ned,
    euler_zyx,
    frd_to_flu,
    wxyz_to_xyzw,
)
from ufo_hardware.core.thrust_curve import load_thrust_curve

ACTUATOR_CONTROLS = 8                    # SET_ACTUATOR_CONTROL_TARGET.controls
MAV_COMP_ID_ONBOARD_COMPUTER = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
STREAM_RETRY_S = 1.0                     # ask again for a stream that has not come for this long
STREAM_ATTEMPTS = 5                      # per (re)connect
# A TIMESYNC-converted stamp further than this from the receive time is not believed.
STAMP_FUTURE_NS, STAMP_PAST_NS = 5_000_000, 500_000_000
REPLAY_WAIT_S = 5.0
PARAM_RETRY_S, PARAM_ATTEMPTS = 0.3, 5   # PARAM_REQUEST_READ of the parameter check
# The command subscription differs from the contract (ufo_common.topics) on purpose: best effort
# matches any publisher (the controller's is reliable); a command is worth sending only when it
# is new, so nothing is gained by a late retransmission.
COMMAND_RELIABILITY, COMMAND_DEPTH = 'best_effort', 50
IMU_RELIABILITY = 'reliable'             # the imu publisher: every subscriber matches it
COMMAND_ATTEMPTS = 2                     # a mode / arming COMMAND_LONG: sent, then once again


@dataclass
class PendingRequest:
    """A mode / arming request waiting for its COMMAND_ACK: the reader thread fills ``result``
    (MAV_RESULT) and sets ``answered``; the service thread waits on it without the lock."""

    request: str
    command: int
    answered: threading.Event = field(default_factory=threading.Event)
    result: int = -1


def read_signing_key(path: str) -> bytes:
    """The 32-byte MAVLink 2 signing key of ``path``: 32 raw bytes or 64 hexadecimal digits.
    LinkConfigError naming signing_key_file otherwise."""
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise LinkConfigError(f'signing_key_file: {path}: cannot read: {err.strerror}') from None
    if len(data) == 32:
        return data
    text = data.decode('ascii', errors='replace').strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b''
    if len(key) != 32:
        raise LinkConfigError(f'signing_key_file: {path}: expected 32 raw bytes or 64 hex digits')
    return key


def open_link(url: str, baud: int, source_system: int):
    """A pymavlink connection to ``url`` speaking MAVLink 2 (common dialect) as the onboard
    computer of ``source_system``. LinkConfigError naming fcu_url if it cannot be opened."""
    if check_fcu_url(url) == 'network':
        host = url.split(':')[1]
        try:
            socket.getaddrinfo(host, None)
        except OSError as err:          # pymavlink would drop every frame to it silently
            raise LinkConfigError(f'fcu_url: {url!r}: host {host!r} unknown: {err}') from None
    os.environ['MAVLINK20'] = '1'        # pymavlink picks the wire version when it connects
    try:
        link = mavutil.mavlink_connection(url, baud=baud, source_system=source_system,
                                          source_component=MAV_COMP_ID_ONBOARD_COMPUTER,
                                          dialect='common')
    except (OSError, ValueError) as err:    # serial.SerialException is an OSError
        raise LinkConfigError(f'fcu_url: cannot open {url!r}: {err}') from None
    # pymavlink would rebuild link.mav (losing signing) when the first byte looks like v1 or v2.
    link.first_byte = False
    if link.WIRE_PROTOCOL_VERSION != '2.0':
        raise LinkConfigError(f'fcu_url: {url!r}: pymavlink opened MAVLink '
                              f'{link.WIRE_PROTOCOL_VERSION}, not 2.0')
    return link


@dataclass(frozen=True)
class LinkConfig:
    """The link parameters the bridge and px4_check share (read-only: the link is opened once)."""
    fcu_url: str = parameter(
        '/dev/serial0', read_only=True,
        description='pymavlink connection string: /dev/serial0 (baud apart; the Pi: PX4 TELEM2, '
                    'MAV_1_CONFIG), udpout:HOST:PORT (this side sends first), udpin:HOST:PORT, '
                    'tcp:HOST:PORT')
    baud: int = parameter(921600, low=9600, high=3000000, read_only=True,
                          description='serial baud rate')
    source_system: int = parameter(
        1, low=1, high=255, read_only=True,
        description="MAVLink system id of this onboard computer (the vehicle's, as MAVROS; the "
                    "bridge is component 191)")
    target_system: int = parameter(
        1, low=1, high=255, read_only=True,
        description='system id of the flight controller; other systems are dropped and counted')
    target_component: int = parameter(
        0, low=0, high=255, read_only=True,
        description='component id of the flight controller; 0: whichever autopilot component '
                    'sends HEARTBEAT (PX4: 1)')
    signing_key_file: str = parameter(
        '', read_only=True,
        description='MAVLink 2 signing key (32 raw bytes or 64 hex digits); empty: unsigned')


def open_configured_link(node: Node):
    """open_link with ``node``'s link parameters (LinkConfig, declared), signing what it
    sends when signing_key_file is set."""
    value = node.get_parameter
    link = open_link(value('fcu_url').value, value('baud').value, value('source_system').value)
    key_file = value('signing_key_file').value
    if key_file:
        link.setup_signing(read_signing_key(key_file), sign_outgoing=True)
    return link


@dataclass(frozen=True)
class MavlinkBridgeConfig:
    """The bridge's parameters, all read-only: the link, the streams asked for, the failsafe
    and the logs are set up once (a runtime change is refused by name; restart the bridge)."""
    link: LinkConfig = nested(LinkConfig, prefix='')
    thrust_curve_file: str = parameter(
        '', read_only=True,
        description="thrust curve YAML of the propelling modules (empty: the paper's assumed "
                    "curve, config/thrust_curve_paper.yaml)")
    num_rotors: int = parameter(
        4, low=1, high=ACTUATOR_CONTROLS, read_only=True,
        description=f'propelling modules N = length of {ROTOR_THRUSTS.name} (group 0 has 8 '
                    'controls; other lengths are dropped)')
    imu_rate: float = parameter(150.0, unit='Hz', low=1.0, high=1000.0, read_only=True,
                                description='HIGHRES_IMU rate asked for (it clocks the controller)')
    attitude_rate: float = parameter(150.0, unit='Hz', low=1.0, high=1000.0, read_only=True,
                                     description='ATTITUDE_QUATERNION rate asked for')
    vision_max_rate: float = parameter(
        50.0, unit='Hz', low=1.0, high=200.0, read_only=True,
        description='VISION_POSITION_ESTIMATE at most this often (75 Hz mocap -> 37.5 Hz)')
    heartbeat_timeout: float = parameter(3.0, unit='s', low=0.5, high=30.0, read_only=True,
                                         description='no HEARTBEAT for this long: flight '
                                                     'controller lost')
    imu_timeout: float = parameter(
        0.2, unit='s', low=0.01, high=5.0, read_only=True,
        description='no HIGHRES_IMU for this long: flight controller lost (30 control periods)')
    attitude_timeout: float = parameter(
        0.2, unit='s', low=0.01, high=5.0, read_only=True,
        description=f'a HIGHRES_IMU goes to {IMU.name} only with an ATTITUDE_QUATERNION this '
                    'recent')
    timesync_rate: float = parameter(5.0, unit='Hz', low=0.1, high=50.0, read_only=True,
                                     description='TIMESYNC requests per second')
    timesync_max_rtt: float = parameter(
        0.05, unit='s', low=0.001, high=1.0, read_only=True,
        description='TIMESYNC answers with a longer round trip are not used')
    sensor_reliability: str = parameter(
        'best_effort', choices=tuple(RELIABILITY), read_only=True,
        description=f'QoS reliability of the {MOCAP_POSE.name} subscription')
    tlog_path: str = parameter('', read_only=True,
                               description='write every frame in and out to this new .tlog '
                                           '(empty: none)')
    replay_tlog: str = parameter('', read_only=True,
                                 description='play this .tlog into the bridge instead of opening '
                                             'fcu_url')
    replay_rate: float = parameter(1.0, low=0.1, high=100.0, read_only=True,
                                   description='replay speed, multiples of real time')
    require_safe_parameters: bool = parameter(
        True, read_only=True,
        description="read the FC's parameters at every (re)connect (px4_check's rules) and send "
                    "no actuator command until all are safe (false only on a bench, props off)")
    offboard_min_stream: float = parameter(
        0.5, unit='s', low=0.1, high=10.0, read_only=True,
        description=f'{FC_OFFBOARD.name} and {FC_ARM.name} need actuator commands streaming '
                    'this long')
    command_ack_timeout: float = parameter(
        1.0, unit='s', low=0.05, high=5.0, read_only=True,
        description='a mode / arming command is sent again after this long without COMMAND_ACK')


class MavlinkBridgeNode(Node):

    def __init__(self, **kwargs):
        super().__init__('mavlink_bridge', namespace=kwargs.pop('namespace', DEFAULT_NAMESPACE),
                         **kwargs)
        declare_config(self, MavlinkBridgeConfig)

        value = self._value
        self._target_system = value('target_system')
        self._target_component = value('target_component')
        self._source_system = value('source_system')
        self._num_rotors = value('num_rotors')
        self._vision_period_ns = int(1e9 / value('vision_max_rate') * 0.98)
        self._attitude_timeout = value('attitude_timeout')
        self._require_safe_parameters = value('require_safe_parameters')
        self._offboard_min_stream = value('offboard_min_stream')
        self._command_ack_timeout = value('command_ack_timeout')
        self._command_stream = CommandStream()
        self._pending = None             # PendingRequest while a mode / arming command waits
        self._parameter_fetch = None      # ParameterFetcher while the check reads
        self._fc_parameters = 'pending'      # 'pending', 'safe', 'unsafe'
        self._fc_parameters_unsafe = ''      # the unsafe ones, one line
        self._stream_rates = {mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: value('imu_rate'),
                              mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: value('attitude_rate')}
        curve_file = value('thrust_curve_file') or str(
            Path(get_package_share_directory('ufo_hardware')) / 'config' /
            'thrust_curve_paper.yaml')
        self._curve = load_thrust_curve(curve_file)
        self._monitor = LinkMonitor(value('heartbeat_timeout'), value('imu_timeout'))
        self._timesync = TimesyncEstimator(int(value('timesync_max_rtt') * 1e9))

        self._lock = threading.Lock()
        self.counts = Counter()          # drops and events by reason, read by /diagnostics
        self._rate_base = Counter()
        self._rate_time = time.monotonic()
        self._command_ages_ms = []
        self._mocap_ages_ms = []
        self._fc_component = self._target_component or 1
        self._armed = None
        self._mode = ''
        self._autopilot = None
        self._attitude = None            # (q_enu_flu [x, y, z, w], monotonic s of arrival)
        self._last_imu_stamp = -1
        self._last_vision_stamp = None
        self._stream_requests = {}       # msg id -> (attempts, monotonic s of the last request)
        self._stream_seen = {}           # msg id -> monotonic s of the last arrival
        self._last_status = self._monitor.status(time.monotonic())

        self._replay = None
        self._link = None
        replay_path = value('replay_tlog')
        if replay_path:
            self._replay = read_tlog(replay_path).frames
            if not self._replay:
                raise LinkConfigError(f'replay_tlog: {replay_path} holds no MAVLink frame')
            self._replay_rate = value('replay_rate')
            self._replay_index = 0
            self._replay_start = None
            self._replay_created = time.monotonic()
            self._mav = mavlink.MAVLink(None, srcSystem=self._source_system,
                                        srcComponent=MAV_COMP_ID_ONBOARD_COMPUTER)
            self._mav.robust_parsing = True
            self._url = f'replay:{replay_path}'
        else:
            self._url = value('fcu_url')
            self._link = open_configured_link(self)
            self._mav = self._link.mav
        self._tlog = TlogWriter(value('tlog_path')) if value('tlog_path') else None

        self._imu_pub = self.create_publisher(Imu, IMU.name, topic_qos(IMU, IMU_RELIABILITY))
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS.name,
                                               topic_qos(DIAGNOSTICS))
        self._command_sub = self.create_subscription(
            RotorThrusts, ROTOR_THRUSTS.name, self._on_thrusts,
            topic_qos(ROTOR_THRUSTS, COMMAND_RELIABILITY, COMMAND_DEPTH))
        self.create_subscription(PoseStamped, MOCAP_POSE.name, self._on_mocap,
                                 topic_qos(MOCAP_POSE, value('sensor_reliability')))
        self.create_timer(0.02, self._check_health)
        self.create_timer(1.0, self._publish_diagnostics)
        self._stop = threading.Event()
        self._reader = None
        self._requests_executor = None
        if self._replay is not None:
            self.create_timer(0.002, self._replay_step)
        else:
            self.create_timer(1.0, self._send_heartbeat)
            self.create_timer(1.0 / value('timesync_rate'), self._send_timesync)
            self._send_heartbeat()
            with self._lock:
                self._request_streams(time.monotonic(), reset=True)
            self._reader = threading.Thread(target=self._read_loop, name='mavlink_reader',
                                            daemon=True)
            self._reader.start()
            self._start_request_services()
        if not self._curve.measured:
            self.get_logger().warning(f'thrust curve {curve_file} is an assumed model, not a '
                                      f'measurement: {self._curve.source}')
        self.get_logger().info(f'mavlink_bridge on {self._url}: FC system {self._target_system}, '
                               f'{self._num_rotors} rotors, max thrust '
                               f'{self._curve.max_thrust:.2f} N per module')

    def _value(self, name):
        return self.get_parameter(name).value

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # --- sending ------------------------------------------------------------------------------
    def _send(self, message) -> None:
        """Send one message (lock held); log its frame."""
        if self._link is None:
            self.counts['not_sent_replay'] += 1
            return
        self._mav.send(message)
        if self._tlog is not None:
            self._tlog.write(self._now_ns() // 1000, message.get_msgbuf())

    def _heartbeat_message(self):
        return self._mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                          mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                          mavlink.MAV_STATE_ACTIVE)

    def _send_heartbeat(self) -> None:
        with self._lock:
            self._send(self._heartbeat_message())

    def _send_timesync(self) -> None:
        with self._lock:
            self._send(self._mav.timesync_encode(0, self._now_ns()))

    def _request_streams(self, mono: float, reset: bool) -> None:
        """SET_MESSAGE_INTERVAL for each stream not arriving (all when ``reset``); lock held."""
        for msg_id, rate in self._stream_rates.items():
            attempts, last = self._stream_requests.get(msg_id, (0, -math.inf))
            if reset:
                attempts = 0
            elif attempts >= STREAM_ATTEMPTS or mono - last < STREAM_RETRY_S or \
                    mono - self._stream_seen.get(msg_id, -math.inf) < STREAM_RETRY_S:
                continue
            self._send(self._mav.command_long_encode(
                self._target_system, self._fc_component, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                min(attempts, 255), float(msg_id), 1e6 / rate, 0.0, 0.0, 0.0, 0.0, 0.0))
            self._stream_requests[msg_id] = (attempts + 1, mono)
            self.counts['stream_requests'] += 1

    def _on_thrusts(self, msg: RotorThrusts) -> None:
        thrust = np.asarray(msg.thrust, dtype=float)
        with self._lock:
            self.counts['thrusts_in'] += 1
            if thrust.size != self._num_rotors:
                self.counts['dropped_thrust_wrong_length'] += 1
                self.get_logger().error(
                    f'{self._command_sub.topic_name} with {thrust.size} thrusts dropped '
                    f'(num_rotors {self._num_rotors}): no command sent', throttle_duration_sec=1.0)
                return
            if not np.all(np.isfinite(thrust)):
                self.counts['dropped_thrust_non_finite'] += 1
                self.get_logger().error(f'{self._command_sub.topic_name} with a non-finite thrust '
                                        f'dropped: no command sent', throttle_duration_sec=1.0)
                return
            if self._link is None:
                self.counts['not_sent_replay'] += 1
                return
            mono = time.monotonic()
            state = self._monitor.status(mono).state
            if state != 'up':
                self.counts['withheld_latched' if state == 'latched' else 'withheld_link_down'] += 1
                return
            if self._require_safe_parameters and self._fc_parameters != 'safe':
                self.counts[f'withheld_parameters_{self._fc_parameters}'] += 1
                return
            controls = np.zeros(ACTUATOR_CONTROLS)
            controls[:thrust.size] = self._curve.command(thrust)
            self.counts['saturated_thrusts'] += self._curve.saturated(thrust)
            stamp = stamp_nanoseconds(msg.header.stamp)
            self._send(self._mav.set_actuator_control_target_encode(
                stamp // 1000, 0, self._target_system, self._fc_component, controls.tolist()))
            self.counts['commands_out'] += 1
            self._command_stream.sent(mono)
            self._command_ages_ms.append((self._now_ns() - stamp) * 1e-6)

    def _on_mocap(self, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        stamp = stamp_nanoseconds(msg.header.stamp)
        with self._lock:
            try:
                position = enu_to_ned([p.x, p.y, p.z])
                rpy = euler_zyx(attitude_enu_flu_to_ned_frd([q.x, q.y, q.z, q.w]))
            except FrameInputError:
                self.counts['dropped_mocap_invalid'] += 1
                return
            if self._last_vision_stamp is not None and \
                    stamp - self._last_vision_stamp < self._vision_period_ns:
                self.counts['mocap_decimated'] += 1
                return
            if not self._monitor.status(time.monotonic()).heartbeat_fresh:
                self.counts['mocap_withheld_no_heartbeat'] += 1
                return
            # Unknown covariance: NaN throughout. EKF2 reads each variance where MAVLink puts it
            # (the yaw variance at index 20) and falls back to EKF2_EVP_NOISE / EKF2_EVA_NOISE
            # only for a non-finite one: [NaN, 0 x 20] gave it a yaw variance of 0.
            covariance = [math.nan] * 21
            # Stamped with the send time, not the capture time: PX4 maps
            # usec to its clock once its TIMESYNC converges and stamps on arrival before, and
            # EKF2 subtracts EKF2_EV_DELAY either way; the send time is (to the link's delay)
            # the arrival time in both, so EKF2_EV_DELAY carries the whole mocap latency from
            # the first message on, never twice. mocap_age_ms_p50 on /diagnostics measures it.
            now_ns = self._now_ns()
            self._send(self._mav.vision_position_estimate_encode(
                now_ns // 1000, *position.tolist(), *rpy.tolist(), covariance, 0))
            self._mocap_ages_ms.append((now_ns - stamp) * 1e-6)
            self._last_vision_stamp = stamp
            self.counts['vision_out'] += 1

    # --- mode and arming on request ---------------------------------------------------------
    def _start_request_services(self) -> None:
        """/ufo/fc/<request> (std_srvs/Trigger) on a second node spun by its own thread: a
        handler waits for the FC's COMMAND_ACK (up to COMMAND_ATTEMPTS x command_ack_timeout)
        while this node's executor goes on sending commands (a stalled stream would be
        PX4's offboard loss) and the reader thread handles the ACK."""
        # In the bridge's namespace, remapped or not.
        self._requests_node = Node('mavlink_bridge_fc_requests', namespace=self.get_namespace(),
                                   context=self.context)
        self._request_services = {
            request: self._requests_node.create_service(
                Trigger, FC_REQUEST_SERVICES[request].name, partial(self._on_request, request))
            for request in REQUESTS}
        self._requests_executor = SingleThreadedExecutor(context=self.context)
        self._requests_executor.add_node(self._requests_node)
        self._requests_thread = threading.Thread(target=self._spin_requests,
                                                 name='mavlink_fc_requests', daemon=True)
        self._requests_thread.start()

    def _spin_requests(self) -> None:
        try:
            self._requests_executor.spin()
        except ExternalShutdownException:        # Ctrl-C: run_node shuts the bridge down
            pass

    def _on_request(self, request: str, _request_msg, response):
        response.success, response.message = self._run_request(request)
        log_at(self.get_logger(), 'info' if response.success else 'warning',
               f'{self._request_services[request].service_name}: {response.message}')
        return response

    def _fc_view(self, mono: float) -> FcView:
        """What core.fc_commands.decide needs (lock held)."""
        status = self._monitor.status(mono)
        block = ''
        if self._require_safe_parameters and self._fc_parameters != 'safe':
            block = ('flight controller parameters unsafe: ' + self._fc_parameters_unsafe
                     if self._fc_parameters == 'unsafe' else
                     'the flight controller parameters are still being read')
        return FcView(link=status.state, link_reason=status.reason, parameters_block=block,
                      armed=self._armed, mode=self._mode,
                      streaming_s=self._command_stream.duration(mono))

    def _run_request(self, request: str):
        """(success, message) of one request: refused with the reason, or the FC's answer.
        Runs in the request thread; the lock is held only to decide and to send."""
        with self._lock:
            decision = decide(request, self._fc_view(time.monotonic()),
                              self._offboard_min_stream)
            if decision.command is None:
                self.counts[f'request_{request}_refused'] += 1
                return False, f'refused: {decision.reason}'
            pending = PendingRequest(request, decision.command.command)
            self._pending = pending
        try:
            for attempt in range(COMMAND_ATTEMPTS):
                with self._lock:
                    self._send(self._mav.command_long_encode(
                        self._target_system, self._fc_component, decision.command.command,
                        attempt, *decision.command.params))    # confirmation counts retries
                    self.counts[f'request_{request}_sent'] += 1
                if pending.answered.wait(self._command_ack_timeout):
                    break
        finally:
            with self._lock:
                self._pending = None
        if not pending.answered.is_set():
            return False, (f'no COMMAND_ACK from the flight controller in {COMMAND_ATTEMPTS} x '
                           f'{self._command_ack_timeout:.2f} s')
        return pending.result == MAV_RESULT_ACCEPTED, \
            f'flight controller answered {result_name(pending.result)}'

    # --- receiving ----------------------------------------------------------------------------
    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                message = self._link.recv_msg()
            except OSError as err:           # a serial adapter unplugged: keep trying
                self.get_logger().error(f'link read failed: {err}', throttle_duration_sec=5.0)
                self._stop.wait(0.5)
                continue
            if message is None:
                self._link.select(0.05)
                continue
            with self._lock:
                self._handle(message, self._now_ns(), time.monotonic())

    def _replay_step(self) -> None:
        if self._replay_index >= len(self._replay):
            return
        now = time.monotonic()
        if self._replay_start is None:
            # Start once /ufo/imu has a reader (at most REPLAY_WAIT_S): nothing is lost to it.
            if self._imu_pub.get_subscription_count() == 0 and \
                    now - self._replay_created < REPLAY_WAIT_S:
                return
            self._replay_start = (now, self._replay[0][0])
        due_us = self._replay_start[1] + (now - self._replay_start[0]) * 1e6 * self._replay_rate
        with self._lock:
            while self._replay_index < len(self._replay) and \
                    self._replay[self._replay_index][0] <= due_us:
                stamp_us, frame = self._replay[self._replay_index]
                self._replay_index += 1
                for message in self._mav.parse_buffer(frame) or []:
                    if message.get_srcComponent() == MAV_COMP_ID_ONBOARD_COMPUTER and \
                            message.get_srcSystem() == self._source_system:
                        continue          # the bridge's own frames in the log
                    self._handle(message, stamp_us * 1000, stamp_us * 1e-6)
            if self._replay_index == len(self._replay):
                self.get_logger().info(f'replay finished: {len(self._replay)} frames')

    def _handle(self, message, now_ns: int, mono: float) -> None:
        """One received message (lock held). now_ns: local ROS time, mono: monotonic s."""
        kind = message.get_type()
        if kind == 'BAD_DATA':
            self.counts['bad_data'] += 1
            return
        if self._tlog is not None and self._link is not None:
            self._tlog.write(now_ns // 1000, message.get_msgbuf())
        if message.get_srcSystem() != self._target_system:
            self.counts['dropped_other_system'] += 1
            return
        if message.get_srcComponent() == MAV_COMP_ID_ONBOARD_COMPUTER:
            self.counts['dropped_onboard_component'] += 1
            return
        handler = {'HEARTBEAT': self._on_heartbeat, 'HIGHRES_IMU': self._on_highres_imu,
                   'ATTITUDE_QUATERNION': self._on_attitude, 'TIMESYNC': self._on_timesync,
                   'COMMAND_ACK': self._on_command_ack,
                   'PARAM_VALUE': self._on_param_value}.get(kind)
        if handler is not None:
            handler(message, now_ns, mono)

    def _on_heartbeat(self, message, _now_ns: int, mono: float) -> None:
        if message.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return                               # a camera, a gimbal: not the FC
        component = message.get_srcComponent()
        if self._target_component and component != self._target_component:
            return
        self.counts['heartbeats_in'] += 1
        self._fc_component = component
        self._autopilot = message.autopilot
        armed = bool(message.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        mode = mavutil.mode_string_v10(message)
        if armed != self._armed or mode != self._mode:
            self.get_logger().info(f'flight controller {"armed" if armed else "disarmed"}, '
                                   f'mode {mode}')
        self._armed, self._mode = armed, mode
        if self._monitor.heartbeat(mono, armed):
            self.get_logger().info(f'flight controller heard (system {self._target_system}, '
                                   f'component {component}): asking for the streams')
            # A udpin link learns where the FC is only now: say who we are at once.
            self._send(self._heartbeat_message())
            self._request_streams(mono, reset=True)
            if self._link is not None:
                # The FC may have rebooted with other parameters: read them again.
                self._parameter_fetch = ParameterFetcher(RULE_NAMES, PARAM_RETRY_S,
                                                         PARAM_ATTEMPTS)
                self._fc_parameters = 'pending'

    def _on_attitude(self, message, _now_ns: int, mono: float) -> None:
        try:
            q = attitude_ned_frd_to_enu_flu(wxyz_to_xyzw(
                [message.q1, message.q2, message.q3, message.q4]))
        except FrameInputError:
            self.counts['dropped_attitude_invalid'] += 1
            return
        self.counts['attitude_in'] += 1
        self._stream_seen[mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION] = mono
        self._attitude = (q, mono)

    def _on_highres_imu(self, message, now_ns: int, mono: float) -> None:
        gyro = [message.xgyro, message.ygyro, message.zgyro]
        accel = [message.xacc, message.yacc, message.zacc]
        if not (np.all(np.isfinite(gyro)) and np.all(np.isfinite(accel))):
            self.counts['dropped_imu_non_finite'] += 1
            return
        self.counts['imu_in'] += 1
        self._stream_seen[mavlink.MAVLINK_MSG_ID_HIGHRES_IMU] = mono
        self._monitor.imu(mono)
        if self._attitude is None or mono - self._attitude[1] > self._attitude_timeout:
            self.counts['dropped_imu_without_attitude'] += 1
            return
        stamp = self._timesync.to_local_ns(message.time_usec * 1000)
        if stamp is None:
            stamp = now_ns
            self.counts['stamped_receive_time'] += 1
        elif not now_ns - STAMP_PAST_NS <= stamp <= now_ns + STAMP_FUTURE_NS:
            stamp = now_ns
            self.counts['stamped_receive_time_implausible_sync'] += 1
        if stamp <= self._last_imu_stamp:
            self.counts['dropped_imu_stamp_not_increasing'] += 1
            return
        self._last_imu_stamp = stamp
        out = Imu()
        out.header.stamp = time_msg_from_nanoseconds(stamp)
        out.header.frame_id = 'module_0'
        q = self._attitude[0]
        out.orientation.x, out.orientation.y, out.orientation.z, out.orientation.w = q.tolist()
        w, a = frd_to_flu(gyro), frd_to_flu(accel)
        out.angular_velocity.x, out.angular_velocity.y, out.angular_velocity.z = w.tolist()
        out.linear_acceleration.x, out.linear_acceleration.y, out.linear_acceleration.z = \
            a.tolist()
        self._imu_pub.publish(out)
        self.counts['imu_out'] += 1

    def _on_timesync(self, message, now_ns: int, _mono: float) -> None:
        if message.tc1 == 0:                     # the FC asks: answer with our clock
            self._send(self._mav.timesync_encode(now_ns, message.ts1))
            return
        if self._timesync.add_answer(message.ts1, message.tc1, now_ns):
            self.counts['timesync_answers'] += 1

    def _on_param_value(self, message, _now_ns: int, _mono: float) -> None:
        if self._parameter_fetch is not None:
            self._parameter_fetch.receive(message.param_id, decode_param_value(
                message.param_value, message.param_type))

    def _step_parameter_check(self, mono: float) -> None:
        """Send the due PARAM_REQUEST_READ; judge the parameters once all are read (lock
        held). Runs from the health timer: nothing here waits for the FC."""
        fetch = self._parameter_fetch
        for name in fetch.due(mono):
            self._send(self._mav.param_request_read_encode(
                self._target_system, self._fc_component, name.encode(), -1))
            self.counts['param_requests'] += 1
        if not fetch.finished(mono):
            return
        self._parameter_fetch = None
        bad = unsafe(evaluate(fetch.values))
        self._fc_parameters = 'unsafe' if bad else 'safe'
        self._fc_parameters_unsafe = '; '.join(finding.describe() for finding in bad)
        if bad:
            held = 'actuator commands withheld' if self._require_safe_parameters else \
                'require_safe_parameters is false: commanding anyway'
            self.get_logger().error(f'flight controller parameters unsafe ({held}; '
                                    f'px4_check prints why): {self._fc_parameters_unsafe}')
        else:
            self.get_logger().info('flight controller parameters safe')

    def _on_command_ack(self, message, _now_ns: int, mono: float) -> None:
        pending = self._pending
        if pending is not None and message.command == pending.command:
            self._on_request_ack(pending, message, mono)
            return
        if message.command != mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return
        if message.result != mavlink.MAV_RESULT_ACCEPTED:
            self.counts['stream_requests_refused'] += 1
            self.get_logger().warning(f'flight controller refused a stream request (result '
                                      f'{message.result})', throttle_duration_sec=5.0)

    def _on_request_ack(self, pending: PendingRequest, message, mono: float) -> None:
        """The COMMAND_ACK of a pending mode / arming request (lock held). What it is trusted
        for (docs/mavlink_bridge.md, "What the bridge trusts"): an accepted arm or disarm is
        the FC's arming state at once (a HEARTBEAT may take 1 s); an accepted OFFBOARD is its
        mode until the next HEARTBEAT. Answers addressed to another sender are not ours."""
        if message.target_system not in (0, self._source_system) or \
                message.target_component not in (0, MAV_COMP_ID_ONBOARD_COMPUTER):
            self.counts['command_acks_for_others'] += 1
            return
        if message.result == mavlink.MAV_RESULT_IN_PROGRESS:
            return
        armed = armed_after_ack(pending.request, message.result)
        if armed is not None:
            self._armed = armed
            self._monitor.command_acknowledged(mono, armed)
        if pending.request == 'offboard' and message.result == MAV_RESULT_ACCEPTED:
            self._mode = 'OFFBOARD'
        pending.result = message.result
        pending.answered.set()

    # --- health and diagnostics ---------------------------------------------------------------
    def _check_health(self) -> None:
        with self._lock:
            mono = time.monotonic() if self._replay is None else self._replay_clock()
            transition = self._monitor.transition(mono)
            status = self._monitor.status(mono)
            if status.heartbeat_fresh and self._link is not None:
                self._request_streams(mono, reset=False)
            if self._parameter_fetch is not None:
                self._step_parameter_check(mono)
            self._last_status = status
        if transition is None:
            return
        if transition.state == 'lost':
            self.counts['link_losses'] += 1
            self.get_logger().error(f'flight controller lost: {transition.reason}; actuator '
                                    f'commands stopped')
        elif transition.state == 'latched':
            self.get_logger().error(f'flight controller back: {transition.reason}')
        elif transition.state == 'up':
            self.get_logger().info('flight controller link up: actuator commands flow')
        self._publish_diagnostics()

    def _replay_clock(self) -> float:
        if self._replay_start is None:
            return -math.inf
        elapsed = (time.monotonic() - self._replay_start[0]) * self._replay_rate
        return self._replay_start[1] * 1e-6 + elapsed

    def _publish_diagnostics(self) -> None:
        with self._lock:
            now = time.monotonic()
            span = max(now - self._rate_time, 1e-6)
            rates = {name: (self.counts[name] - self._rate_base[name]) / span
                     for name in ('imu_in', 'attitude_in', 'imu_out', 'thrusts_in',
                                  'commands_out', 'vision_out', 'heartbeats_in')}
            self._rate_base = Counter(self.counts)
            self._rate_time = now
            ages = self._command_ages_ms
            self._command_ages_ms = []
            mocap_ages, self._mocap_ages_ms = self._mocap_ages_ms, []
            status = self._last_status
            values = {
                'link': status.state, 'reason': status.reason, 'fcu_url': self._url,
                'armed': str(self._armed), 'mode': self._mode,
                'parameters': self._fc_parameters, 'parameters_unsafe': self._fc_parameters_unsafe,
                'require_safe_parameters': str(self._require_safe_parameters),
                'heartbeat_age_s': f'{status.heartbeat_age:.3f}',
                'imu_age_s': f'{status.imu_age:.4f}',
                'timesync_converged': str(self._timesync.converged),
                'timesync_offset_ns': str(self._timesync.offset_ns),
                'timesync_rtt_ms': str(None if self._timesync.last_rtt_ns is None
                                       else self._timesync.last_rtt_ns * 1e-6),
                'command_age_ms_p50': f'{np.median(ages):.3f}' if ages else 'nan',
                'command_age_ms_max': f'{max(ages):.3f}' if ages else 'nan',
                'mocap_age_ms_p50': f'{np.median(mocap_ages):.1f}' if mocap_ages else 'nan',
                'commands_streaming_s': f'{self._command_stream.duration(now):.2f}',
            }
            values.update({f'rate_{name}_hz': f'{rate:.1f}' for name, rate in rates.items()})
            values.update({name: str(count) for name, count in sorted(self.counts.items())})
            parameters_block = self._require_safe_parameters and self._fc_parameters != 'safe' \
                and self._link is not None
            warn_mode = (status.state == 'up' and self._armed and
                         self._autopilot == mavlink.MAV_AUTOPILOT_PX4 and self._mode != 'OFFBOARD')
        diag = DiagnosticStatus()
        diag.name = 'mavlink_bridge: flight controller link'
        diag.hardware_id = self._url
        if status.state != 'up':
            diag.level = DiagnosticStatus.ERROR
            diag.message = f'flight controller {status.state}: {status.reason}; no actuator ' \
                           f'commands'
        elif parameters_block:
            diag.level = DiagnosticStatus.ERROR
            diag.message = ('flight controller parameters unsafe: ' + self._fc_parameters_unsafe
                            if self._fc_parameters == 'unsafe' else
                            'reading the flight controller parameters') + \
                '; no actuator commands (require_safe_parameters)'
        elif warn_mode:
            diag.level = DiagnosticStatus.WARN
            diag.message = f'armed in {self._mode}: PX4 ignores actuator commands outside OFFBOARD'
        else:
            diag.level = DiagnosticStatus.OK
            diag.message = 'link up'
        diag.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [diag]
        self._diag_pub.publish(array)
        if self._tlog is not None:
            with self._lock:
                self._tlog.flush()

    def destroy_node(self):
        self._stop.set()
        if self._requests_executor is not None:
            self._requests_executor.shutdown(timeout_sec=1.0)
            self._requests_thread.join(timeout=1.0)
            self._requests_node.destroy_node()
        if self._reader is not None:
            self._reader.join(timeout=1.0)
        if self._link is not None:
            self._link.close()
        if self._tlog is not None:
            self._tlog.close()
        return super().destroy_node()


def main(args=None):
    run_node('mavlink_bridge', MavlinkBridgeNode, args)


if __name__ == '__main__':
    main()
