"""run_node's one-line texts for the parameters rclpy refuses, from real rclpy declarations."""

import pytest
import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.parameter import Parameter

from ufo_common.node_support import (command_line_error_text, float_range, int_range,
                                         parameter_error_text)


@pytest.fixture
def context():
    rclpy.init()
    yield
    rclpy.try_shutdown()


def refusal(value, default, descriptor):
    node = Node('bad_parameter', parameter_overrides=[Parameter('rate', value=value)])
    try:
        with pytest.raises((InvalidParameterTypeException, InvalidParameterValueException)) \
                as caught:
            node.declare_parameter('rate', default, descriptor)
    finally:
        node.destroy_node()
    return parameter_error_text(caught.value)


@pytest.mark.parametrize('value, default, descriptor, expected', [
    (5000.0, 150.0, float_range('Hz', 10.0, 1000.0),
     'parameter rate: 5000.0 is outside the allowed range [10.0, 1000.0]'),
    (float('nan'), 150.0, float_range('Hz', 10.0, 1000.0),
     'parameter rate: nan is outside the allowed range [10.0, 1000.0]'),
    (-1, 0, int_range('seed', 0, 100), 'parameter rate: -1 is outside the allowed range [0, 100]'),
    ('abc', 150.0, float_range('Hz', 10.0, 1000.0),
     "parameter rate: 'abc' has type STRING, expected DOUBLE"),
    (7, 150.0, float_range('Hz', 10.0, 1000.0),
     "parameter rate: '7' has type INTEGER, expected DOUBLE (write it with a decimal point)"),
], ids=['out of range', 'nan', 'negative integer', 'string for a float', 'integer for a float'])
def test_a_refused_parameter_is_named_with_its_value_and_range(context, value, default,
                                                               descriptor, expected):
    assert refusal(value, default, descriptor) == expected


def test_an_unparsable_command_line_loses_rcl_source_location():
    with pytest.raises(rclpy_implementation.RCLError) as caught:
        rclpy.init(args=['node', '--ros-args', '-p', 'fcu_url:='])
    text = command_line_error_text(caught.value)
    assert text == ("bad command line: Couldn't parse parameter override rule: '-p fcu_url:=' "
                    "(an empty string is written NAME:=\"''\")")
