#!/usr/bin/env python3
"""Forwarding latency of the mavlink_bridge, measured from a flight controller's point of view.

A pymavlink FC stand-in (udpin, in this process) streams HIGHRES_IMU + ATTITUDE_QUATERNION at
150 Hz, each HIGHRES_IMU carrying a sequence number in xgyro. An echo node (the controller's
place) answers each /ufo/imu at once with /ufo/rotor_thrusts whose thrusts encode that number.
The bridge (a separate process, ./scripts/run) maps them to SET_ACTUATOR_CONTROL_TARGET, from
which the stand-in decodes the number: the round trip is FC send -> bridge -> DDS -> echo -> DDS ->
bridge -> FC receive. Also prints the bridge's own command_age_ms (/diagnostics: ROS now minus
the IMU stamp when the command leaves) and the rates.

    python scripts/bench_mavlink_bridge.py [--seconds 10]
"""

import argparse
import os
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from ufo_msgs.msg import RotorThrusts

os.environ['MAVLINK20'] = '1'
from pymavlink import mavutil  # noqa: E402  (after MAVLINK20)
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RATE_HZ = 150.0
CODE_STEP = 1e-4          # rad/s of xgyro per sequence number
THRUST_BASE, THRUST_STEP, CODES = 0.1, 5e-4, 10000      # N: thrust = base + step * (seq % CODES)
MAX_THRUST = 6.5          # N, the paper's curve: u = sqrt(T / 6.5)


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


class StandIn(threading.Thread):
    def __init__(self, port):
        super().__init__(daemon=True)
        self.link = mavutil.mavlink_connection(f'udpin:127.0.0.1:{port}', source_system=1,
                                               source_component=1, dialect='common')
        self.boot = time.monotonic_ns()
        self.sent = {}            # seq -> monotonic s
        self.round_trips = []     # s
        self.commands = 0
        self.stop = threading.Event()

    def run(self):
        seq, next_imu, next_heartbeat = 0, time.monotonic(), time.monotonic()
        streaming = False
        while not self.stop.is_set():
            while (message := self.link.recv_msg()) is not None:
                now = time.monotonic()
                kind = message.get_type()
                if kind == 'COMMAND_LONG' and not streaming:
                    streaming, next_imu = True, now
                elif kind == 'TIMESYNC' and message.tc1 == 0:
                    self.link.mav.timesync_send(time.monotonic_ns() - self.boot, message.ts1)
                elif kind == 'SET_ACTUATOR_CONTROL_TARGET':
                    self.commands += 1
                    thrust = MAX_THRUST * message.controls[0] ** 2
                    code = int(round((thrust - THRUST_BASE) / THRUST_STEP))
                    for candidate in range(seq, max(seq - CODES, -1), -1):
                        if candidate % CODES == code and candidate in self.sent:
                            self.round_trips.append(now - self.sent.pop(candidate))
                            break
            now = time.monotonic()
            if self.link.clients and now >= next_heartbeat:
                self.link.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                             mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0,
                                             mavlink.MAV_STATE_ACTIVE)
                next_heartbeat = now + 1.0
            if streaming and now >= next_imu:
                boot_us = (time.monotonic_ns() - self.boot) // 1000
                self.link.mav.attitude_quaternion_send(boot_us // 1000, 1.0, 0.0, 0.0, 0.0,
                                                       0.0, 0.0, 0.0)
                self.sent[seq] = time.monotonic()
                self.link.mav.highres_imu_send(boot_us, 0.0, 0.0, -9.81, seq % CODES * CODE_STEP,
                                               0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0)
                seq += 1
                next_imu += 1.0 / RATE_HZ
            self.link.select(0.0005)


class Echo(Node):
    def __init__(self):
        super().__init__('bench_mavlink_echo')
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(RotorThrusts, '/ufo/rotor_thrusts', qos)
        self.create_subscription(Imu, '/ufo/imu', self.on_imu, qos)
        self.create_subscription(DiagnosticArray, '/diagnostics', self.on_diag, 10)
        self.diagnostics = []

    def on_imu(self, msg):
        code = int(round(msg.angular_velocity.x / CODE_STEP))
        out = RotorThrusts()
        out.header.stamp = msg.header.stamp
        out.thrust = [THRUST_BASE + THRUST_STEP * code] * 4
        self.pub.publish(out)

    def on_diag(self, msg):
        self.diagnostics.append({kv.key: kv.value for kv in msg.status[0].values})


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    args = parser.parse_args()
    port = free_udp_port()
    stand_in = StandIn(port)
    stand_in.start()
    bridge = subprocess.Popen([str(ROOT / 'scripts' / 'run'), 'ufo_hardware', 'mavlink_bridge',
                               '--ros-args', '-p', f'fcu_url:=udpout:127.0.0.1:{port}',
                               # its stand-in has no parameters: latency only
                               '-p', 'require_safe_parameters:=false'],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rclpy.init()
    echo = Echo()
    executor = SingleThreadedExecutor()
    executor.add_node(echo)
    try:
        deadline = time.monotonic() + 30.0
        while stand_in.commands < 50 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        stand_in.round_trips.clear()
        start_commands, start = stand_in.commands, time.monotonic()
        while time.monotonic() < start + args.seconds:
            executor.spin_once(timeout_sec=0.01)
        elapsed = time.monotonic() - start
        commands = stand_in.commands - start_commands
    finally:
        bridge.send_signal(signal.SIGINT)
        bridge.wait(timeout=10)
        stand_in.stop.set()
        echo.destroy_node()
        rclpy.shutdown()
    trips = np.array(stand_in.round_trips) * 1e3
    if trips.size == 0:
        raise SystemExit('no command came back: is the workspace built (./scripts/setup.sh)?')
    p50, p90, p99 = np.percentile(trips, [50, 90, 99])
    print(f'commands at the FC: {commands / elapsed:.1f} Hz for {RATE_HZ:.0f} Hz of HIGHRES_IMU')
    print(f'round trip FC -> bridge -> echo -> bridge -> FC: p50 {p50:.2f} ms, p90 {p90:.2f} ms, '
          f'p99 {p99:.2f} ms, max {trips.max():.2f} ms ({trips.size} samples)')
    ages = [(float(d['command_age_ms_p50']), float(d['command_age_ms_max']))
            for d in echo.diagnostics[-int(args.seconds) + 1:] if d.get('command_age_ms_p50')
            not in (None, 'nan')]
    if ages:
        print(f'bridge command_age_ms (IMU stamp -> command sent, TIMESYNC stamps): p50 '
              f'{np.median([a for a, _ in ages]):.2f} ms, worst max {max(m for _, m in ages):.2f} '
              f'ms')


if __name__ == '__main__':
    main()
