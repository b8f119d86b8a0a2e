"""The pre-flight check's core (ufo_hardware.core.px4_parameters): the rules' verdicts, PX4's
bytewise integer encoding, and the PARAM_REQUEST_READ schedule."""

import math
import struct

import pytest

from ufo_hardware.core.px4_parameters import (
    RULE_NAMES,
    RULES,
    ParameterFetcher,
    ParameterRuleError,
    decode_param_value,
    encode_param_value,
    evaluate,
    firmware_version,
    table,
    unsafe,
)

SAFE = {'NAV_RCL_ACT': 6, 'COM_RCL_EXCEPT': 0, 'COM_OBL_ACT': 4, 'COM_OBL_RC_ACT': 7,
        'COM_OF_LOSS_T': 0.5, 'COM_PREARM_MODE': 0, 'SYS_CTRL_ALLOC': 0, 'MAV_FWDEXTSP': 1,
        'SYS_AUTOSTART': 4001, 'EKF2_AID_MASK': 24, 'EKF2_HGT_MODE': 3, 'EKF2_EV_DELAY': 150.0,
        'EKF2_EV_POS_X': 0.0, 'EKF2_EV_POS_Y': 0.0, 'EKF2_EV_POS_Z': 0.0,
        'PWM_MAIN_DISARM': 900, 'PWM_MAIN_MIN': 1000, 'PWM_MAIN_MAX': 2000}


def names_of(findings):
    return {finding.rule.name for finding in findings}


def test_every_rule_names_its_source_and_how_it_was_verified():
    assert set(SAFE) == set(RULE_NAMES)
    for rule in RULES:
        assert rule.source and rule.verified and rule.required and rule.reason


def test_safe_values_pass_and_each_px4_default_that_drives_the_motors_fails():
    assert not unsafe(evaluate(SAFE))
    # PX4's defaults: Return on RC loss, Land / Position on offboard loss, GPS aiding.
    for name, value in (('NAV_RCL_ACT', 2), ('COM_OBL_ACT', 0), ('COM_OBL_RC_ACT', 0),
                        ('COM_RCL_EXCEPT', 4), ('COM_RCL_EXCEPT', 7), ('COM_OF_LOSS_T', 1.0),
                        ('COM_PREARM_MODE', 1), ('EKF2_AID_MASK', 1), ('EKF2_AID_MASK', 25),
                        ('EKF2_HGT_MODE', 0), ('SYS_CTRL_ALLOC', 1), ('EKF2_EV_DELAY', 0.0),
                        ('COM_OF_LOSS_T', math.nan)):
        assert names_of(unsafe(evaluate({**SAFE, name: value}))) == {name}, (name, value)
    # Other bits of the aid mask (e.g. optical flow, 2) beside 24 are allowed.
    assert not unsafe(evaluate({**SAFE, 'EKF2_AID_MASK': 26}))


def test_lockdown_and_terminate_both_pass():
    for rcl in (5, 6):
        for obl, obl_rc in ((3, 6), (4, 7)):
            values = {**SAFE, 'NAV_RCL_ACT': rcl, 'COM_OBL_ACT': obl, 'COM_OBL_RC_ACT': obl_rc}
            assert not unsafe(evaluate(values))


def test_unread_is_unsafe_absent_optional_is_not_and_info_never_blocks():
    values = {name: value for name, value in SAFE.items()
              if name not in ('NAV_RCL_ACT', 'SYS_CTRL_ALLOC')}
    findings = {f.rule.name: f for f in evaluate({**values, 'EKF2_EV_POS_X': 5.0})}
    assert findings['NAV_RCL_ACT'].verdict == 'unread'
    assert findings['SYS_CTRL_ALLOC'].verdict == 'absent'
    assert findings['EKF2_EV_POS_X'].verdict == 'info'
    assert names_of(unsafe(findings.values())) == {'NAV_RCL_ACT'}
    assert findings['NAV_RCL_ACT'].describe() == \
        'NAV_RCL_ACT = not read (needs 5 (Terminate) or 6 (Lockdown))'


def test_disarm_pulse_must_lie_below_the_minimum():
    bad = unsafe(evaluate({**SAFE, 'PWM_MAIN_DISARM': 1000, 'PWM_MAIN_MIN': 1000}))
    assert names_of(bad) == {'PWM_MAIN_DISARM'}


def test_table_lists_every_parameter_with_value_and_verdict():
    text = table(evaluate({**SAFE, 'NAV_RCL_ACT': 2}))
    rows = [line.split() for line in text.splitlines()[1:] if not line.startswith(' ')]
    assert [row[0] for row in rows] == list(RULE_NAMES)
    assert rows[0][:3] == ['NAV_RCL_ACT', '2', 'UNSAFE'] and rows[1][2] == 'safe'


@pytest.mark.parametrize('value, param_type', [(6, 6), (-1, 6), (4001, 6), (24, 6), (200, 1),
                                               (-3, 2), (0.5, 9)])
def test_bytewise_encoding_round_trips_as_px4_packs_it(value, param_type):
    carried = encode_param_value(value, param_type)
    assert decode_param_value(carried, param_type) == value
    if param_type == 6:                       # the int32's bytes, read as a float
        assert struct.pack('<f', carried) == struct.pack('<i', value)


def test_firmware_version_reads_major_and_minor():
    assert firmware_version((1 << 24) | (13 << 16) | (3 << 8) | 255) == 1.13
    assert firmware_version((1 << 24) | (14 << 16)) == 1.14


def test_fetcher_retries_limits_the_window_and_gives_up():
    fetch = ParameterFetcher(['A', 'B', 'C'], retry_s=0.3, attempts=2, window=2)
    assert fetch.due(0.0) == ('A', 'B')             # two in flight at most
    assert fetch.due(0.1) == ()
    fetch.receive('A', 1.0)
    fetch.receive('Z', 9.0)                         # not asked for: ignored
    assert fetch.due(0.1) == ('C',)
    assert fetch.due(0.35) == ('B',)                # B's retry
    assert not fetch.finished(0.5)
    assert fetch.due(0.7) == ('C',)                 # C's second and last
    assert fetch.due(2.0) == () and fetch.finished(2.0)
    assert fetch.values == {'A': 1.0}


def test_fetcher_refuses_names_px4_cannot_carry():
    with pytest.raises(ParameterRuleError, match='1..16 characters'):
        ParameterFetcher(['A_NAME_LONGER_THAN_16'])
    with pytest.raises(ParameterRuleError, match='retry_s'):
        ParameterFetcher(['A'], retry_s=0.0)
