"""Runtime parameter changes on the controller node in-process: applied while disarmed,
refused with the reason otherwise (read-only, a value the config refuses, armed)."""

import sys
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from ufo_control.controller_node import ControllerNode

sys.path.insert(0, str(Path(__file__).parent))
from test_controller_node import Harness, call, feed, publish_config  # noqa: E402


@pytest.fixture()
def graph():
    rclpy.init()
    controller, harness, executor = ControllerNode(), Harness(), SingleThreadedExecutor()
    executor.add_node(controller)
    executor.add_node(harness)
    yield controller, harness, executor
    executor.shutdown()
    controller.destroy_node()
    harness.destroy_node()
    rclpy.shutdown()


def set_one(controller, name, value):
    (result,) = controller.set_parameters([Parameter(name, value=value)])
    return result


def test_a_safe_change_takes_effect_while_disarmed(graph):
    controller, harness, executor = graph
    publish_config(harness)
    feed(executor, harness, 10.0, 20)
    assert controller._flight.controller is not None
    result = set_one(controller, 'gains.k_phi', 12.0)
    assert result.successful, result.reason
    assert controller.get_parameter('gains.k_phi').value == 12.0
    assert controller._flight.config.gains.k_phi == 12.0
    # the controller is rebuilt around the calibrated A-hat with the new gains
    assert controller._flight.controller._gains.k_phi == 12.0
    result = set_one(controller, 'mission.hover_position', [0.0, 0.0, 1.2])
    assert result.successful, result.reason
    assert controller._flight.config.hover_position == (0.0, 0.0, 1.2)
    assert call(executor, harness, '/ufo/arm').success


def test_refusals_name_the_reason_and_keep_the_value(graph):
    controller, harness, executor = graph
    result = set_one(controller, 'control_rate', 200.0)
    assert not result.successful and 'read-only' in result.reason
    assert controller.get_parameter('control_rate').value == 150.0
    result = set_one(controller, 'supervisor.imu_timeout', 0.05)
    assert not result.successful
    assert result.reason.startswith('refused: supervisor.imu_timeout_s: must be >= imu_stale_s')
    result = set_one(controller, 'position_source', 'radar')
    assert not result.successful and 'position_source' in result.reason
    assert controller._flight.config.position_source == 'filter'


def test_while_armed_the_stack_keeps_its_settings_and_says_why(graph):
    controller, harness, executor = graph
    publish_config(harness)
    feed(executor, harness, 10.0, 20)
    assert call(executor, harness, '/ufo/arm').success
    result = set_one(controller, 'gains.k_phi', 12.0)
    assert not result.successful
    assert result.reason == ('refused: gains.k_phi: armed: settings change only while '
                             'disarmed')
    assert controller.get_parameter('gains.k_phi').value == 9.0
    assert controller._flight.config.gains.k_phi == 9.0
    result = set_one(controller, 'state_divider', 5)      # a node setting: taken at once
    assert result.successful and controller._state_divider == 5
