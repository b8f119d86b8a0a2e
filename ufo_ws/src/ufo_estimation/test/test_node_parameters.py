"""Runtime parameter changes on the estimation nodes in-process: the calibration takes solver
and output settings between calibrations and refuses them while collecting; the aggregator's
are read-only. Never silently ignored."""

import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from ufo_estimation.calibration_node import CalibrationNode
from ufo_estimation.imu_aggregator_node import ImuAggregatorNode


@pytest.fixture()
def nodes(tmp_path):
    rclpy.init()
    calibration = CalibrationNode(parameter_overrides=[
        Parameter('spin', value=['cw', 'ccw', 'cw', 'ccw']),
        Parameter('output_file', value=str(tmp_path / 'calibration.yaml'))])
    aggregator = ImuAggregatorNode()
    client_node = Node('parameter_test_client')
    executor = SingleThreadedExecutor()
    for node in (calibration, aggregator, client_node):
        executor.add_node(node)
    yield calibration, aggregator, client_node, executor
    executor.shutdown()
    for node in (calibration, aggregator, client_node):
        node.destroy_node()
    rclpy.shutdown()


def call(executor, client_node, name):
    client = client_node.create_client(Trigger, name)
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    deadline = time.monotonic() + 10.0
    while not future.done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    return future.result()


def set_one(node, name, value):
    (result,) = node.set_parameters([Parameter(name, value=value)])
    return result


def test_the_calibration_takes_settings_between_calibrations_only(nodes):
    calibration, _, client_node, executor = nodes
    result = set_one(calibration, 'gyro_lowpass_hz', 6.0)
    assert result.successful, result.reason
    assert calibration._options.gyro_lowpass_hz == 6.0
    result = set_one(calibration, 'estimate_biases', False)
    assert result.successful and not calibration._options.estimate_biases
    assert call(executor, client_node, '/ufo/calibration/start').success
    result = set_one(calibration, 'min_excitation', 0.5)
    assert not result.successful
    assert result.reason == ('refused: min_excitation: a calibration is being collected '
                             '(change it before /start or after /finish)')
    assert calibration.get_parameter('min_excitation').value == 0.3
    assert calibration._options.min_excitation_rad_s == 0.3
    result = set_one(calibration, 'modules_file', '/tmp/other.yaml')
    assert not result.successful and 'read-only' in result.reason


def test_the_aggregator_refuses_every_change_by_name(nodes):
    _, aggregator, _, _ = nodes
    result = set_one(aggregator, 'max_age', 1.0)
    assert not result.successful and 'max_age' in result.reason and 'read-only' in result.reason
    assert aggregator._aligner.max_age_s == 10.0
