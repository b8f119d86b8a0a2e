"""core.fc_commands: the safe order of mode and arming requests, the commands they become, the
command stream's duration; LinkMonitor trusting the ACK of the bridge's own arm / disarm."""

import pytest

from ufo_hardware.core.fc_commands import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    CommandStream,
    FcCommandError,
    FcView,
    armed_after_ack,
    decide,
    result_name,
)
from ufo_hardware.core.mavlink_link import LinkMonitor

READY = FcView(link='up', link_reason='', parameters_block='', armed=False, mode='MANUAL',
               streaming_s=1.0)


def view(**changes):
    return FcView(**{**READY.__dict__, **changes})


def test_offboard_is_do_set_mode_with_px4_main_mode_6_once_commands_stream():
    decision = decide('offboard', READY, min_stream_s=0.5)
    assert decision.reason == ''
    assert decision.command.command == MAV_CMD_DO_SET_MODE == 176
    assert decision.command.params[:3] == (1.0, 6.0, 0.0)     # custom mode flag, OFFBOARD
    refused = decide('offboard', view(streaming_s=0.2), min_stream_s=0.5)
    assert refused.command is None and 'streamed for 0.20 s, 0.50 s needed' in refused.reason


@pytest.mark.parametrize('request_name', ['offboard', 'arm'])
@pytest.mark.parametrize('changes, expected', [
    ({'link': 'latched', 'link_reason': 'link lost while armed'}, 'link latched: link lost'),
    ({'link': 'lost', 'link_reason': 'no HEARTBEAT for 3.2 s'}, 'link lost: no HEARTBEAT'),
    ({'parameters_block': 'flight controller parameters unsafe: NAV_RCL_ACT = 2'},
     'NAV_RCL_ACT = 2'),
    ({'streaming_s': 0.0}, 'streamed for 0.00 s'),
])
def test_offboard_and_arm_refused_with_the_reason(request_name, changes, expected):
    decision = decide(request_name, view(mode='OFFBOARD', **changes), min_stream_s=0.5)
    assert decision.command is None and expected in decision.reason


def test_offboard_refused_while_armed_in_another_mode_and_allowed_in_offboard():
    refused = decide('offboard', view(armed=True, mode='POSCTL'), min_stream_s=0.5)
    assert refused.command is None and 'armed in POSCTL' in refused.reason
    assert decide('offboard', view(armed=True, mode='OFFBOARD'), 0.5).command is not None


def test_arm_only_in_offboard():
    refused = decide('arm', view(mode='MANUAL'), min_stream_s=0.5)
    assert refused.command is None and 'arm only in OFFBOARD' in refused.reason
    armed = decide('arm', view(mode='OFFBOARD'), min_stream_s=0.5)
    assert armed.command.command == MAV_CMD_COMPONENT_ARM_DISARM == 400
    assert armed.command.params[:2] == (1.0, 0.0)


def test_disarm_always_sent_force_disarm_with_px4s_magic_number():
    worst = view(link='latched', link_reason='x', parameters_block='unsafe', streaming_s=0.0,
                 armed=True, mode='POSCTL')
    disarm = decide('disarm', worst, min_stream_s=0.5)
    assert disarm.command.command == 400 and disarm.command.params[:2] == (0.0, 0.0)
    force = decide('force_disarm', worst, min_stream_s=0.5)
    assert force.command.params[:2] == (0.0, 21196.0)
    with pytest.raises(FcCommandError, match='request'):
        decide('takeoff', READY, min_stream_s=0.5)


def test_command_stream_duration_restarts_after_a_gap():
    stream = CommandStream(max_gap=0.1)
    assert stream.duration(0.0) == 0.0
    for k in range(76):                          # 150 Hz for 0.5 s
        stream.sent(10.0 + k / 150.0)
    assert stream.duration(10.5) == pytest.approx(0.5)
    assert stream.duration(10.7) == 0.0          # stopped: no stream
    stream.sent(10.7)
    assert stream.duration(10.7) == 0.0          # a new stream starts
    with pytest.raises(FcCommandError, match='max_gap'):
        CommandStream(max_gap=0.0)


def test_what_an_ack_proves():
    assert armed_after_ack('arm', 0) is True
    assert armed_after_ack('disarm', 0) is False and armed_after_ack('force_disarm', 0) is False
    assert armed_after_ack('arm', 1) is None and armed_after_ack('disarm', 2) is None
    assert armed_after_ack('offboard', 0) is None
    assert result_name(1) == 'TEMPORARILY_REJECTED' and result_name(42) == 'MAV_RESULT 42'


def up_monitor():
    monitor = LinkMonitor(heartbeat_timeout=3.0, imu_timeout=0.2)
    monitor.heartbeat(0.0, armed=False)
    monitor.imu(0.0)
    assert monitor.status(0.1).state == 'up'
    return monitor


def test_an_accepted_arm_counts_before_the_heartbeat_so_a_loss_then_latches():
    monitor = up_monitor()
    monitor.command_acknowledged(0.15, armed=True)
    assert monitor.status(0.5).state == 'lost'   # IMU stale, no HEARTBEAT since the arm
    monitor.imu(0.6)
    monitor.heartbeat(0.6, armed=True)
    assert monitor.status(0.6).state == 'latched'


def test_only_a_disarm_ends_a_latch():
    monitor = up_monitor()
    monitor.heartbeat(0.1, armed=True)
    monitor.imu(0.1)
    assert monitor.status(0.5).state == 'lost'
    monitor.imu(0.6)
    monitor.heartbeat(0.6, armed=True)
    monitor.command_acknowledged(0.62, armed=True)
    assert monitor.status(0.65).state == 'latched'
    monitor.command_acknowledged(0.7, armed=False)
    assert monitor.status(0.7).state == 'up'
