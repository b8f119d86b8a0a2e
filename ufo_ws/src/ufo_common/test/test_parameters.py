"""Config dataclasses as node parameters: the table, the build back, nesting, switches, ranges,
and the node side (descriptors, runtime changes) on a real rclpy node."""

from dataclasses import dataclass
from typing import Optional

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from ufo_common.core.parameters import (ParameterValueError, Switch, config_from_parameters,
                                        nested, parameter, parameter_table, parameter_values)
from ufo_common.node_support import declare_config, watch_config


class LoopError(ValueError):
    pass


@dataclass(frozen=True)
class Loop:
    rate_hz: float = parameter(50.0, name='rate', unit='Hz', low=1.0, high=100.0,
                               description='loop rate')
    window: tuple = parameter((1.0, 2.0), description='window')

    def __post_init__(self):
        if self.window[0] > self.window[1]:
            raise LoopError('window: low above high')


@dataclass(frozen=True)
class Stack:
    loop: Loop = nested(Loop, prefix='loop.')
    extra: Optional[Loop] = nested(Loop, prefix='extra.', default=None, switch=Switch(
        name='extra.enabled', on=True, off=False, off_value=lambda: None,
        description='a second loop'))
    mode: str = parameter('fast', choices=('fast', 'slow'), read_only=True, description='mode')
    count: int = parameter(3, low=1, high=9, description='count')
    not_a_parameter: int = 7


def test_the_table_names_every_parameter_with_its_default():
    rows = {row.name: row for row in parameter_table(Stack)}
    assert list(rows) == ['loop.rate', 'loop.window', 'extra.enabled', 'extra.rate',
                          'extra.window', 'mode', 'count']
    assert rows['loop.rate'].default == 50.0 and rows['extra.enabled'].default is False
    assert rows['loop.rate'].spec.text == 'loop rate, Hz'
    assert rows['mode'].spec.text == 'mode (one of fast, slow)'


def test_values_by_name_build_the_config_back():
    assert config_from_parameters(Stack, {}) == Stack()
    built = config_from_parameters(Stack, {'loop.rate': 20.0, 'loop.window': [0.5, 3.0],
                                           'extra.enabled': True, 'extra.rate': 10.0,
                                           'other.node.setting': 1})
    assert built.loop == Loop(20.0, (0.5, 3.0)) and built.extra == Loop(rate_hz=10.0)
    assert parameter_values(Stack, {'count': 5})['count'] == 5
    assert parameter_values(Stack, {})['extra.rate'] == 50.0


@pytest.mark.parametrize('values, message', [
    ({'loop.rate': 500.0}, r'loop.rate: 500.0 is outside the allowed range \[1.0, 100.0\]'),
    ({'count': 'four'}, r"count: expected a number, got 'four'"),
    ({'mode': 'medium'}, r"mode: one of \('fast', 'slow'\), got 'medium'"),
    ({'extra.enabled': 'yes'}, r"extra.enabled: one of \(True, False\), got 'yes'"),
    ({'loop.window': [3.0, 1.0]}, 'loop.window: low above high'),
])
def test_a_refused_value_is_named(values, message):
    with pytest.raises(ValueError, match=message) as caught:
        config_from_parameters(Stack, values)
    assert isinstance(caught.value, (ParameterValueError, LoopError))


def test_a_range_needs_both_ends():
    with pytest.raises(ParameterValueError, match='both low and high'):
        parameter(1.0, low=0.0, description='half a range')


def test_a_node_declares_the_config_and_answers_runtime_changes():
    rclpy.init()
    node = Node('parameters_test', parameter_overrides=[Parameter('count', value=4)])
    try:
        config = declare_config(node, Stack)
        assert config == Stack(count=4)
        rate = node.describe_parameter('loop.rate')
        assert (rate.floating_point_range[0].from_value,
                rate.floating_point_range[0].to_value) == (1.0, 100.0)
        assert node.describe_parameter('count').integer_range[0].to_value == 9
        assert node.describe_parameter('mode').read_only
        taken = []
        watch_config(node, Stack, lambda c, names: taken.append((c, names)) or (
            'busy' if c.count == 8 else None))
        (result,) = node.set_parameters([Parameter('loop.rate', value=25.0)])
        assert result.successful and taken[-1][0].loop.rate_hz == 25.0
        assert taken[-1][1] == ('loop.rate',)
        (result,) = node.set_parameters([Parameter('count', value=8)])
        assert (result.successful, result.reason) == (False, 'refused: count: busy')
        assert node.get_parameter('count').value == 4
        (result,) = node.set_parameters([Parameter('loop.window', value=[3.0, 1.0])])
        assert (result.successful, result.reason) == (False, 'refused: loop.window: low above '
                                                             'high')
        (result,) = node.set_parameters([Parameter('mode', value='slow')])
        assert not result.successful and 'read-only' in result.reason
    finally:
        node.destroy_node()
        rclpy.shutdown()
