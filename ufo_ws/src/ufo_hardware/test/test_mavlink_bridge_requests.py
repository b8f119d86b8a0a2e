"""The mavlink_bridge's mode and arming services (/ufo/fc/offboard, arm, disarm, force_disarm)
as a process against the PX4 v1.13-like stand-in over UDP loopback: the safe order end to end,
each refusal with its reason (and nothing sent to the FC), the FC's answers passed on."""

import math
import sys
import time
from pathlib import Path

import pytest
import rclpy
from pymavlink.dialects.v20 import common as mavlink
from rclpy.executors import SingleThreadedExecutor
from std_srvs.srv import Trigger

sys.path.insert(0, str(Path(__file__).parent))
from fc_stand_in import FcStandIn  # noqa: E402
from test_mavlink_bridge_node import (  # noqa: E402
    Harness,
    ThrustPattern,
    commands_between,
    free_udp_port,
    spin_for,
    spin_until,
    start_bridge,
    stop_process,
)

RATE = 150.0                     # Hz, the controller's command rate


@pytest.fixture()
def ros():
    rclpy.init()
    harness = Harness()
    executor = SingleThreadedExecutor()
    executor.add_node(harness)
    yield harness, executor
    executor.shutdown()
    harness.destroy_node()
    rclpy.shutdown()


def call(executor, client, pattern=None, timeout=8.0):
    """Call the Trigger service ``client`` while publishing ``pattern`` at 150 Hz (commands
    keep streaming, as the controller's do); returns (success, message)."""
    assert client.wait_for_service(timeout_sec=5.0), client.srv_name
    future = client.call_async(Trigger.Request())
    start, wall, next_call = time.monotonic(), time.time_ns(), time.monotonic()
    while not future.done() and time.monotonic() - start < timeout:
        if pattern is not None and time.monotonic() >= next_call:
            pattern(wall + int((next_call - start) * 1e9))
            next_call += 1.0 / RATE
        executor.spin_once(timeout_sec=0.0005)
    assert future.done(), f'{client.srv_name}: no answer'
    return future.result().success, future.result().message


def fc_commands(stand_in, command):
    return [m for _, m in stand_in.of_type('COMMAND_LONG') if m.command == command]


def wait_until_ready(executor, harness, tmp_path):
    assert spin_until(executor, lambda: harness.last_diagnostic().get('parameters') == 'safe'
                      and len(harness.imu) > 20, 20.0), (tmp_path / 'bridge.log').read_text()


def test_safe_order_end_to_end_and_refusals(ros, tmp_path):
    """Disarmed in MANUAL: offboard refused before commands stream, arm refused outside
    OFFBOARD (the stand-in, like PX4, would have armed); then commands stream -> offboard
    accepted -> arm accepted -> the FC takes the commands; a disarm in the air is PX4's DENIED,
    passed on; force_disarm stops it."""
    harness, executor = ros
    port = free_udp_port()
    stand_in = FcStandIn(f'udpin:127.0.0.1:{port}', armed=False, mode='MANUAL')
    stand_in.start()
    bridge = start_bridge(tmp_path, 'bridge', f'fcu_url:=udpout:127.0.0.1:{port}')
    client = {name: harness.create_client(Trigger, f'/ufo/fc/{name}')
              for name in ('offboard', 'arm', 'disarm', 'force_disarm')}
    try:
        wait_until_ready(executor, harness, tmp_path)
        ok, message = call(executor, client['offboard'])
        assert not ok and 'refused' in message and 'streamed for 0.00 s' in message
        assert not fc_commands(stand_in, mavlink.MAV_CMD_DO_SET_MODE)

        pattern = ThrustPattern(harness)
        spin_for(executor, 0.8, every=(1.0 / RATE, pattern))
        ok, message = call(executor, client['arm'], pattern)
        assert not ok and 'flight controller in MANUAL: arm only in OFFBOARD' in message
        assert not fc_commands(stand_in, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
        ok, message = call(executor, client['offboard'], pattern)
        assert ok and message == 'flight controller answered ACCEPTED', message
        assert stand_in.mode == 'OFFBOARD' and not stand_in.armed
        set_mode = fc_commands(stand_in, mavlink.MAV_CMD_DO_SET_MODE)
        assert [(m.param1, m.param2) for m in set_mode] == [(1.0, 6.0)]
        assert not stand_in.accepted                  # disarmed: PX4 takes none
        ok, message = call(executor, client['arm'], pattern)
        assert ok and 'ACCEPTED' in message, message
        assert stand_in.armed
        armed_at = time.time()
        spin_for(executor, 0.5, every=(1.0 / RATE, pattern))
        assert commands_between(stand_in, armed_at, math.inf) and stand_in.accepted

        stand_in.landed = False
        ok, message = call(executor, client['disarm'], pattern)
        assert not ok and message == 'flight controller answered DENIED'
        assert stand_in.armed
        ok, message = call(executor, client['force_disarm'], pattern)
        assert ok and 'ACCEPTED' in message and not stand_in.armed
        forced = fc_commands(stand_in, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)[-1]
        assert (forced.param1, forced.param2) == (0.0, 21196.0)
        spin_until(executor, lambda: harness.last_diagnostic().get('armed') == 'False', 2.0)
        diag = harness.last_diagnostic()
        assert int(diag['request_offboard_refused']) == 1
        assert int(diag['request_arm_refused']) == 1
    finally:
        stop_process(bridge)
        stand_in.stop()
    assert bridge.returncode == 0, (tmp_path / 'bridge.log').read_text()


def test_arm_refused_while_latched_disarm_always_sent(ros, tmp_path):
    """Armed in OFFBOARD, the link lost and back: latched, arm refused with the reason; disarm
    sent anyway and accepted, which ends the latch. A silent FC: the disarm is sent twice
    (confirmation 0, 1) and the answer says no COMMAND_ACK came."""
    harness, executor = ros
    port = free_udp_port()
    stand_in = FcStandIn(f'udpin:127.0.0.1:{port}')
    stand_in.start()
    bridge = start_bridge(tmp_path, 'bridge', f'fcu_url:=udpout:127.0.0.1:{port}',
                          'command_ack_timeout:=0.3')
    client = {name: harness.create_client(Trigger, f'/ufo/fc/{name}')
              for name in ('arm', 'disarm')}
    try:
        wait_until_ready(executor, harness, tmp_path)
        pattern = ThrustPattern(harness)
        spin_for(executor, 0.5, every=(1.0 / RATE, pattern))
        stand_in.drop_link(1.0)
        spin_for(executor, 1.6, every=(1.0 / RATE, pattern))
        assert spin_until(executor, lambda: harness.last_diagnostic().get('link') == 'latched',
                          3.0)
        ok, message = call(executor, client['arm'], pattern)
        assert not ok and 'link latched' in message and 'until it reports disarmed' in message
        assert not fc_commands(stand_in, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
        ok, message = call(executor, client['disarm'], pattern)
        assert ok and 'ACCEPTED' in message and not stand_in.armed
        assert spin_until(executor, lambda: harness.last_diagnostic().get('link') == 'up', 3.0)

        stand_in.ack_commands = False
        ok, message = call(executor, client['disarm'])
        assert not ok and 'no COMMAND_ACK' in message
        sent = fc_commands(stand_in, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)[-2:]
        assert [m.confirmation for m in sent] == [0, 1]
    finally:
        stop_process(bridge)
        stand_in.stop()
    assert bridge.returncode == 0, (tmp_path / 'bridge.log').read_text()
