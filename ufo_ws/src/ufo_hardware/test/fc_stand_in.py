"""A PX4 v1.13-like flight controller over real MAVLink 2 (pymavlink, UDP), for the bridge's and
px4_check's tests: what v1.13 does where the ufo stack depends on it.

- HEARTBEAT at 1 Hz: MAV_AUTOPILOT_PX4, the armed bit of ``armed``, the custom mode of ``mode``
  (PX4's main modes; OFFBOARD = 6 << 16).
- The streams asked for with SET_MESSAGE_INTERVAL (HIGHRES_IMU, ATTITUDE_QUATERNION).
- TIMESYNC: answers the bridge's requests in its boot clock and sends its own requests at 10 Hz
  (PX4's mavlink_timesync), recording the answers.
- PARAM_REQUEST_READ (by name or index) answered from ``params`` with PARAM_VALUE, integers
  bytewise as PX4 sends them; an unknown name gets no answer (PX4 v1.13 sends none).
- MAV_CMD_REQUEST_MESSAGE for AUTOPILOT_VERSION (``version``, default 1.13.3).
- SET_ACTUATOR_CONTROL_TARGET: all are recorded in ``received``; those that arrive in OFFBOARD
  while armed also in ``accepted`` (v1.13's mavlink_receiver publishes them only when offboard
  control is enabled).
- COMMAND_LONG MAV_CMD_DO_SET_MODE (custom main mode in param2) and
  MAV_CMD_COMPONENT_ARM_DISARM answered with COMMAND_ACK (to the sender), the result reflected in
  the next HEARTBEAT: OFFBOARD only while the offboard signal is present (a
  SET_ACTUATOR_CONTROL_TARGET within COM_OF_LOSS_T, else TEMPORARILY_REJECTED: v1.13's
  main_state_transition in `src/modules/commander/state_machine_helper.cpp`); arming accepted in
  any mode, as PX4 arms in MANUAL too (the bridge is what refuses it outside OFFBOARD); a
  disarm refused with DENIED while not ``landed`` unless param2 is 21196 ("Disarming denied! Not
  landed", `src/modules/commander/Commander.cpp`). ``ack_commands`` False: no answer at all.
- ``drop_link(seconds)``: for that long nothing is sent and everything received is lost (a
  serial dropout).
"""

import os
import threading
import time

import numpy as np
from scipy.spatial.transform import Rotation

os.environ['MAVLINK20'] = '1'
from pymavlink import mavutil  # noqa: E402  (after MAVLINK20: the stand-in speaks MAVLink 2)
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from ufo_hardware.core.px4_parameters import (  # noqa: E402
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    encode_param_value,
)

# The stand-in's attitude (NED/FRD, roll, pitch, yaw) and IMU readings (FRD).
RPY_NED = np.radians([10.0, -5.0, 30.0])
GYRO_FRD = np.array([0.01, -0.02, 0.03])
ACCEL_FRD = np.array([0.1, 0.2, -9.81])
# PX4 custom_mode = main_mode << 16 (px4_custom_mode.h): 1 MANUAL, 6 OFFBOARD.
PX4_MODES = {'MANUAL': 1 << 16, 'POSCTL': 3 << 16, 'OFFBOARD': 6 << 16}
PX4_FORCE_ARM_DISARM = 21196              # Commander.cpp: param2 of a forced arm / disarm

# Parameters of a vehicle set up as docs/mavlink_bridge.md says (typed as PX4 types them), written
# out here rather than taken from the rules under test.
SAFE_PARAMETERS = {
    'NAV_RCL_ACT': (6, MAV_PARAM_TYPE_INT32), 'COM_RCL_EXCEPT': (0, MAV_PARAM_TYPE_INT32),
    'COM_OBL_ACT': (4, MAV_PARAM_TYPE_INT32), 'COM_OBL_RC_ACT': (7, MAV_PARAM_TYPE_INT32),
    'COM_OF_LOSS_T': (0.5, MAV_PARAM_TYPE_REAL32), 'COM_PREARM_MODE': (0, MAV_PARAM_TYPE_INT32),
    'SYS_CTRL_ALLOC': (0, MAV_PARAM_TYPE_INT32), 'MAV_FWDEXTSP': (1, MAV_PARAM_TYPE_INT32),
    'SYS_AUTOSTART': (4001, MAV_PARAM_TYPE_INT32), 'EKF2_AID_MASK': (24, MAV_PARAM_TYPE_INT32),
    'EKF2_HGT_MODE': (3, MAV_PARAM_TYPE_INT32), 'EKF2_EV_DELAY': (150.0, MAV_PARAM_TYPE_REAL32),
    'EKF2_EV_POS_X': (0.0, MAV_PARAM_TYPE_REAL32), 'EKF2_EV_POS_Y': (0.0, MAV_PARAM_TYPE_REAL32),
    'EKF2_EV_POS_Z': (-0.03, MAV_PARAM_TYPE_REAL32),
    'PWM_MAIN_DISARM': (900, MAV_PARAM_TYPE_INT32), 'PWM_MAIN_MIN': (1000, MAV_PARAM_TYPE_INT32),
    'PWM_MAIN_MAX': (2000, MAV_PARAM_TYPE_INT32),
    'MAV_SYS_ID': (1, MAV_PARAM_TYPE_INT32),
}
# PX4 v1.13 defaults where they are unsafe for this stack.
UNSAFE_DEFAULTS = {'NAV_RCL_ACT': (2, MAV_PARAM_TYPE_INT32),
                   'COM_OBL_RC_ACT': (0, MAV_PARAM_TYPE_INT32)}


class FcStandIn(threading.Thread):
    """The flight controller on ``url`` (module docstring); records every message it receives
    with its arrival (monotonic s)."""

    def __init__(self, url, params=None, version=(1, 13, 3), armed=True, mode='OFFBOARD'):
        super().__init__(daemon=True)
        self.link = mavutil.mavlink_connection(url, source_system=1, source_component=1,
                                               dialect='common')
        self.boot_ns = time.monotonic_ns()
        self.heartbeat_on = True
        self.imu_on = True
        self.armed = armed
        self.mode = mode
        self.landed = True
        self.ack_commands = True
        self._last_setpoint = -float('inf')     # monotonic s of the last actuator command
        self.params = dict(SAFE_PARAMETERS if params is None else params)
        self.version = version
        self.received = []                     # (monotonic s, message, first byte)
        self.accepted = []                     # (monotonic s, SET_ACTUATOR_CONTROL_TARGET)
        self.timesync_answers = []             # (monotonic s, TIMESYNC answer to a request)
        self.heartbeats_sent = []              # wall clock s (time.time())
        self.intervals = {}                    # msg id -> s
        self.lock = threading.Lock()
        self.stopping = threading.Event()
        self._mute_until = -1.0
        w, x, y, z = Rotation.from_euler('ZYX', RPY_NED[::-1]).as_quat(scalar_first=True)
        self.q_wxyz = [w, x, y, z]

    def boot_us(self):
        return (time.monotonic_ns() - self.boot_ns) // 1000

    def send_raw(self, data: bytes):
        self.link.write(data)

    def drop_link(self, seconds: float):
        """Nothing in or out for ``seconds`` from now."""
        self._mute_until = time.monotonic() + seconds

    def muted(self) -> bool:
        return time.monotonic() < self._mute_until

    def of_type(self, kind):
        with self.lock:
            return [(t, m) for t, m, _ in self.received if m.get_type() == kind]

    def stop(self):
        self.stopping.set()
        self.join(timeout=2.0)
        self.link.close()

    def run(self):
        next_heartbeat = next_timesync = time.monotonic()
        next_stream = {}
        while not self.stopping.is_set():
            while (message := self.link.recv_msg()) is not None:
                if not self.muted():
                    self._on_message(message)
            now = time.monotonic()
            if self.link.clients and not self.muted():
                if self.heartbeat_on and now >= next_heartbeat:
                    self.link.mav.heartbeat_send(
                        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                        (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
                        | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                        PX4_MODES[self.mode], mavlink.MAV_STATE_ACTIVE)
                    self.heartbeats_sent.append(time.time())
                    next_heartbeat = now + 1.0
                if now >= next_timesync:
                    self.link.mav.timesync_send(0, time.monotonic_ns() - self.boot_ns)
                    next_timesync = now + 0.1
                for msg_id, interval in list(self.intervals.items()):
                    due = next_stream.setdefault(msg_id, now)
                    if now >= due and self.imu_on:
                        self._send_stream(msg_id)
                        next_stream[msg_id] = max(due + interval, now - interval)
            self.link.select(0.001)

    def _on_message(self, message):
        first_byte = message.get_msgbuf()[0] if message.get_type() != 'BAD_DATA' else None
        now = time.monotonic()
        with self.lock:
            self.received.append((now, message, first_byte))
        kind = message.get_type()
        if kind == 'COMMAND_LONG' and message.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.intervals[int(message.param1)] = message.param2 * 1e-6
            self.link.mav.command_ack_send(message.command, mavlink.MAV_RESULT_ACCEPTED)
        elif kind == 'COMMAND_LONG' and message.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            if int(message.param1) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self.link.mav.command_ack_send(message.command, mavlink.MAV_RESULT_ACCEPTED)
                major, minor, patch = self.version
                self.link.mav.autopilot_version_send(
                    0, (major << 24) | (minor << 16) | (patch << 8) | 255, 0, 0, 0,
                    [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)
        elif kind == 'TIMESYNC' and message.tc1 == 0:
            self.link.mav.timesync_send(time.monotonic_ns() - self.boot_ns, message.ts1)
        elif kind == 'TIMESYNC':
            with self.lock:
                self.timesync_answers.append((now, message))
        elif kind == 'PARAM_REQUEST_READ':
            self._answer_param(message)
        elif kind == 'COMMAND_LONG' and message.command in (
                mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM):
            if self.ack_commands:
                self.link.mav.command_ack_send(message.command, self._mode_or_arming(message, now),
                                               0, 0, message.get_srcSystem(),
                                               message.get_srcComponent())
        elif kind == 'SET_ACTUATOR_CONTROL_TARGET':
            self._last_setpoint = now
            if self.mode == 'OFFBOARD' and self.armed:
                with self.lock:
                    self.accepted.append((now, message))

    def _mode_or_arming(self, message, now):
        """Carry out a DO_SET_MODE or COMPONENT_ARM_DISARM like v1.13 (module docstring);
        returns the MAV_RESULT."""
        if message.command == mavlink.MAV_CMD_DO_SET_MODE:
            names = {value >> 16: name for name, value in PX4_MODES.items()}
            name = names.get(int(message.param2))
            if name is None or not int(message.param1) & \
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            signal_timeout = self.params.get('COM_OF_LOSS_T', (1.0, None))[0]
            if name == 'OFFBOARD' and now - self._last_setpoint > signal_timeout:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            self.mode = name
            return mavlink.MAV_RESULT_ACCEPTED
        if round(message.param1) == 1:
            self.armed = True
            return mavlink.MAV_RESULT_ACCEPTED
        if not self.landed and round(message.param2) != PX4_FORCE_ARM_DISARM:
            return mavlink.MAV_RESULT_DENIED
        self.armed = False
        return mavlink.MAV_RESULT_ACCEPTED

    def _answer_param(self, message):
        names = sorted(self.params)
        if message.param_index >= 0:
            if message.param_index >= len(names):
                return
            name = names[message.param_index]
        else:
            name = message.param_id
        if name not in self.params:
            return                              # v1.13: no answer for an unknown name
        value, param_type = self.params[name]
        self.link.mav.param_value_send(name.encode(), encode_param_value(value, param_type),
                                       param_type, len(names), names.index(name))

    def _send_stream(self, msg_id):
        if msg_id == mavlink.MAVLINK_MSG_ID_HIGHRES_IMU:
            self.link.mav.highres_imu_send(self.boot_us(), *ACCEL_FRD, *GYRO_FRD, 0, 0, 0, 1013.0,
                                           0, 0, 25.0, 0b111111)
        elif msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            self.link.mav.attitude_quaternion_send(self.boot_us() // 1000, *self.q_wxyz,
                                                   *GYRO_FRD)
