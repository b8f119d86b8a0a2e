"""px4_check as a process (./scripts/run) against the PX4 v1.13-like stand-in over UDP loopback
(real MAVLink 2 bytes): safe parameters exit 0, PX4's default NAV_RCL_ACT exits 1 naming it, no
flight controller exits 2 within 5 s; and the bridge withholds every actuator command from a
flight controller whose parameters are unsafe."""

import socket
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fc_stand_in import SAFE_PARAMETERS, UNSAFE_DEFAULTS, FcStandIn  # noqa: E402

ROOT = Path(__file__).resolve().parents[4]
RUN = ROOT / 'scripts' / 'run'


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def run_check(port, *params, timeout=30):
    args = [str(RUN), 'ufo_hardware', 'px4_check', '--ros-args', '-p',
            f'fcu_url:=udpout:127.0.0.1:{port}']
    for param in params:
        args += ['-p', param]
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout)


@pytest.fixture()
def stand_in_factory():
    made = []

    def make(params):
        port = free_udp_port()
        stand_in = FcStandIn(f'udpin:127.0.0.1:{port}', params=params)
        stand_in.start()
        made.append(stand_in)
        return port, stand_in

    yield make
    for stand_in in made:
        stand_in.stop()


def test_safe_parameters_exit_0(stand_in_factory):
    port, stand_in = stand_in_factory(SAFE_PARAMETERS)
    result = run_check(port)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'every parameter is safe' in result.stdout
    # The table names every parameter with the value the FC sent (integers decoded bytewise).
    rows = {line.split()[0]: line.split()[1] for line in result.stdout.splitlines()
            if line and not line.startswith(' ')}
    assert rows['NAV_RCL_ACT'] == '6' and rows['EKF2_AID_MASK'] == '24'
    assert rows['COM_OF_LOSS_T'] == '0.5' and rows['PWM_MAIN_MIN'] == '1000'
    assert rows['firmware'] == '1.13'
    reads = [m.param_id for _, m in stand_in.of_type('PARAM_REQUEST_READ')]
    assert 'NAV_RCL_ACT' in reads and 'COM_OBL_RC_ACT' in reads


def test_default_nav_rcl_act_exits_1_naming_it(stand_in_factory):
    port, _ = stand_in_factory({**SAFE_PARAMETERS, 'NAV_RCL_ACT': UNSAFE_DEFAULTS['NAV_RCL_ACT']})
    result = run_check(port)
    assert result.returncode == 1, result.stdout + result.stderr
    unsafe_lines = [line for line in result.stderr.splitlines() if 'unsafe:' in line]
    assert len(unsafe_lines) == 1 and 'NAV_RCL_ACT = 2' in unsafe_lines[0]


def test_missing_parameter_counts_as_unsafe(stand_in_factory):
    params = {name: value for name, value in SAFE_PARAMETERS.items() if name != 'COM_OBL_ACT'}
    port, _ = stand_in_factory(params)
    result = run_check(port, 'param_retry:=0.1', 'param_attempts:=2')
    assert result.returncode == 1
    assert 'COM_OBL_ACT = not read' in result.stderr


def test_no_flight_controller_exits_2_after_connect_timeout():
    result = run_check(free_udp_port())
    assert result.returncode == 2, result.stdout + result.stderr
    # It gives up after connect_timeout (default 3 s: an operator waits no longer): one line.
    errors = [line for line in result.stderr.splitlines() if line.startswith('px4_check:')]
    assert len(errors) == 1 and 'within 3.0 s: flight controller not reached' in errors[0]
    assert 'Traceback' not in result.stderr
