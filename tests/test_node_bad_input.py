"""Nodes refuse a bad parameter or command line with one line naming node, parameter, value and
what it must be, exit code 2, no traceback (node_support.run_node): real node processes."""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_node(package, executable, *ros_args):
    return subprocess.run([str(ROOT / 'scripts' / 'run'), package, executable, '--ros-args',
                           *ros_args], capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, ROS_DOMAIN_ID=os.environ.get('ROS_DOMAIN_ID',
                                                                            '0')))


@pytest.mark.parametrize('package, executable, ros_args, expected', [
    ('ufo_control', 'controller', ['-p', 'control_rate:=5000.0'],
     'controller: parameter control_rate: 5000.0 is outside the allowed range [10.0, 1000.0]'),
    ('ufo_control', 'controller', ['-p', 'control_rate:=abc'],
     "controller: parameter control_rate: 'abc' has type STRING, expected DOUBLE"),
    ('ufo_control', 'controller', ['-p', 'control_rate:=200'],
     "controller: parameter control_rate: '200' has type INTEGER, expected DOUBLE (write it "
     "with a decimal point)"),
    ('ufo_estimation', 'imu_aggregator', ['-p', 'num_propelling_modules:=99'],
     'imu_aggregator: parameter num_propelling_modules: 99 is outside the allowed range [4, 32]'),
    ('ufo_hardware', 'mavlink_bridge', ['-p', "fcu_url:=''"],
     "mavlink_bridge: fcu_url: empty; give e.g. udpout:127.0.0.1:14540 or /dev/serial0, "
     "got ''"),
    ('ufo_hardware', 'mavlink_bridge', ['-p', 'fcu_url:='],
     "mavlink_bridge: bad command line: Couldn't parse parameter override rule: "
     "'-p fcu_url:=' (an empty string is written NAME:=\"''\")"),
    ('ufo_estimation', 'calibration', ['-p', 'payload_guess_error:=-1.0'],
     'calibration: payload_guess_error: must be in (-1, 10), got -1'),
    ('ufo_control', 'controller', ['-p', 'allocation:=clamp'],
     "controller: allocation: one of ('ours', 'clip'), got 'clamp'"),
], ids=['out of range', 'mistyped', 'integer for a float', 'integer out of range',
        'empty fcu_url', 'fcu_url:= with nothing', 'payload guess -100 %', 'unknown allocation'])
def test_a_bad_parameter_is_one_line_and_exit_code_2(package, executable, ros_args, expected):
    result = run_node(package, executable, *ros_args)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().splitlines() == [expected]
    assert 'Traceback' not in result.stdout


def test_the_sim_refuses_a_negative_seed_and_nan_times():
    # pybullet prints its build time on stderr when imported: the refusal is the last line.
    for ros_args, expected in (
            (['-p', 'seed:=-1'], 'sim: parameter seed: -1 is outside the allowed range '
                                 '[0, 2147483647]'),
            (['-p', 'calibration_seconds:=.nan'], 'sim: parameter calibration_seconds: nan is '
                                                  'outside the allowed range [0.0, 3600.0]'),
            (['-p', 'pause_times:=[1.0, .nan]'], 'sim: parameter pause_times: expected finite '
                                                 'sim times (s), got [1.0, nan]')):
        result = run_node('ufo_sim', 'sim', *ros_args)
        assert result.returncode == 2, result.stderr
        assert result.stderr.strip().splitlines()[-1] == expected
        assert 'Traceback' not in result.stderr + result.stdout
