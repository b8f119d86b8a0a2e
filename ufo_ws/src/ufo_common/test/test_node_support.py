"""run_node's one-line texts for the parameters rclpy refuses, from real rclpy declarations;
call_trigger's repeat of a request whose answer was lost, over real DDS."""

import threading
import time

import pytest
import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.parameter import Parameter

from std_srvs.srv import Trigger

from ufo_common.node_support import (FIRST_REPEAT_S, call_trigger, command_line_error_text,
                                     float_range, int_range, parameter_error_text)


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


class TriggerCaller:
    """A client node spun by its own executor thread, and call_trigger run on another."""

    def __init__(self, service: str):
        self.service = service
        self.node = Node('trigger_client')
        self.client = self.node.create_client(Trigger, service)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        threading.Thread(target=self.executor.spin, daemon=True).start()
        self.outcome = None

    def start(self, timeout_s: float) -> threading.Thread:
        def call():
            try:
                self.outcome = call_trigger(self.client, self.service, timeout_s, RuntimeError)
            except RuntimeError as err:
                self.outcome = err
        caller = threading.Thread(target=call)
        caller.start()
        return caller

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def test_call_trigger_asks_again_when_the_answer_is_lost(context):
    # the server that took the first request goes away without answering (as a Fast DDS reply
    # dropped before discovery matched it); the repeat reaches the one that takes its place
    answered = []

    def answer(_request, response):
        answered.append(time.monotonic())
        response.success, response.message = True, 'done'
        return response
    caller = TriggerCaller('/probe/start')
    deaf = Node('deaf_server')              # never spun: it never answers
    deaf.create_service(Trigger, '/probe/start', answer)
    started = time.monotonic()
    thread = caller.start(timeout_s=20.0)
    time.sleep(0.5 * FIRST_REPEAT_S)
    deaf.destroy_node()
    server = Node('server')
    server.create_service(Trigger, '/probe/start', answer)
    caller.executor.add_node(server)
    thread.join(25.0)
    try:
        assert caller.outcome == 'done'
        assert answered and answered[0] - started >= FIRST_REPEAT_S
    finally:
        caller.close()
        server.destroy_node()


def test_call_trigger_names_the_service_that_never_answers(context):
    caller = TriggerCaller('/probe/finish')
    deaf = Node('deaf_server')
    deaf.create_service(Trigger, '/probe/finish', lambda _request, response: response)
    caller.start(timeout_s=3.0).join(10.0)
    try:
        # requests at 0 and 1 s; the next would be at 3 s, the deadline
        assert str(caller.outcome) == 'service /probe/finish did not answer within 3 s ' \
                                      '(2 requests)'
    finally:
        caller.close()
        deaf.destroy_node()
