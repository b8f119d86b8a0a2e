"""px4_check: the pre-flight check of a PX4 v1.13 flight controller's parameters
(docs/mavlink_bridge.md, "The pre-flight check").

    ./scripts/run ufo_hardware px4_check --ros-args -p fcu_url:=/dev/serial0

Connects as the bridge does (the same parameter names), waits for the FC's HEARTBEAT, asks for
AUTOPILOT_VERSION and reads every parameter of ``core.px4_parameters.RULES`` with
PARAM_REQUEST_READ (retried), then prints the table (value found, value required, why, PX4
source) and the FC's state. Exit code 0: every parameter safe; 1: some unsafe (each named on
stderr); 2: no HEARTBEAT within ``connect_timeout`` (or a bad parameter, one line).
"""

import sys
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink
from rclpy.node import Node
from ufo_common.core.parameters import nested, parameter
from ufo_common.node_support import declare_config, run_node

from ufo_hardware.core.px4_parameters import (
    FIRMWARE_RULE,
    RULE_NAMES,
    Finding,
    ParameterFetcher,
    decode_param_value,
    evaluate,
    firmware_version,
    table,
    unsafe,
)
from ufo_hardware.mavlink_bridge_node import LinkConfig, open_configured_link

EXIT_SAFE, EXIT_UNSAFE, EXIT_UNREACHABLE = 0, 1, 2
HEARTBEAT_PERIOD_S = 0.5


@dataclass(frozen=True)
class Px4CheckConfig:
    """px4_check's parameters (read-only: it runs once and exits)."""
    link: LinkConfig = nested(LinkConfig, prefix='')
    connect_timeout: float = parameter(3.0, unit='s', low=0.5, high=60.0, read_only=True,
                                       description='no HEARTBEAT for this long: the flight '
                                                   'controller is not reached')
    param_retry: float = parameter(0.3, unit='s', low=0.05, high=5.0, read_only=True,
                                   description='a PARAM_REQUEST_READ unanswered this long is sent '
                                               'again')
    param_attempts: int = parameter(5, low=1, high=20, read_only=True,
                                    description='PARAM_REQUEST_READ per parameter before it '
                                                'counts as not read')


class Px4CheckNode(Node):
    """Holds the parameters; :meth:`run` does the check and returns the exit code."""

    def __init__(self, **kwargs):
        super().__init__('px4_check', **kwargs)
        declare_config(self, Px4CheckConfig)
        value = self._value
        self._url = value('fcu_url')
        self._target_system = value('target_system')
        self._target_component = value('target_component')
        self._connect_timeout = value('connect_timeout')
        self._fetcher = ParameterFetcher(RULE_NAMES, retry_s=value('param_retry'),
                                         attempts=value('param_attempts'))
        self._link = open_configured_link(self)
        self._component = None
        self._heartbeat = None
        self._version = None

    def _value(self, name):
        return self.get_parameter(name).value

    def _send_heartbeat(self):
        self._link.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                      mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                      mavlink.MAV_STATE_ACTIVE)

    def _receive(self, timeout: float) -> None:
        """Handle what arrives within ``timeout`` s."""
        self._link.select(timeout)
        while (message := self._link.recv_msg()) is not None:
            if message.get_type() == 'BAD_DATA' or \
                    message.get_srcSystem() != self._target_system:
                continue
            kind = message.get_type()
            if kind == 'HEARTBEAT' and message.autopilot != mavlink.MAV_AUTOPILOT_INVALID and \
                    self._target_component in (0, message.get_srcComponent()):
                self._heartbeat = message
                self._component = message.get_srcComponent()
            elif kind == 'PARAM_VALUE':
                self._fetcher.receive(message.param_id,
                                      decode_param_value(message.param_value,
                                                         message.param_type))
            elif kind == 'AUTOPILOT_VERSION':
                self._version = firmware_version(message.flight_sw_version)

    def run(self) -> int:
        start = time.monotonic()
        next_heartbeat = start
        while self._heartbeat is None:
            now = time.monotonic()
            if now - start > self._connect_timeout:
                print(f'px4_check: no HEARTBEAT from system {self._target_system} on '
                      f'{self._url} within {self._connect_timeout:.1f} s: flight controller '
                      f'not reached', file=sys.stderr, flush=True)
                return EXIT_UNREACHABLE
            if now >= next_heartbeat:
                self._send_heartbeat()
                next_heartbeat = now + HEARTBEAT_PERIOD_S
            self._receive(0.05)
        self._link.mav.command_long_send(
            self._target_system, self._component, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
            float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION), 0, 0, 0, 0, 0, 0)
        while not self._fetcher.finished(time.monotonic()):
            for name in self._fetcher.due(time.monotonic()):
                self._link.mav.param_request_read_send(self._target_system, self._component,
                                                       name.encode(), -1)
            self._receive(0.02)
        self._receive(0.1)                    # a late AUTOPILOT_VERSION
        findings = evaluate(self._fetcher.values)
        version = self._version
        findings += (Finding(FIRMWARE_RULE, version, 'absent' if version is None else
                             'safe' if FIRMWARE_RULE.allows(version) else 'unsafe'),)
        heartbeat = self._heartbeat
        armed = bool(heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        print(f'flight controller: system {self._target_system} component {self._component} '
              f'on {self._url}, autopilot {heartbeat.autopilot} (PX4 is '
              f'{mavlink.MAV_AUTOPILOT_PX4}), {"armed" if armed else "disarmed"}, custom mode '
              f'{heartbeat.custom_mode}, firmware '
              f'{"not reported" if version is None else f"{version:.2f}"}')
        print(table(findings))
        # PX4 exposes no parameter naming the mixer file: what the SD card holds is not checked.
        print('mixer: not readable over MAVLink; check etc/mixers/<airframe>.main.mix on the SD '
              'card and the outputs with the motor test (docs/mavlink_bridge.md)', flush=True)
        bad = unsafe(findings)
        if heartbeat.autopilot != mavlink.MAV_AUTOPILOT_PX4:
            print(f'px4_check: the flight controller is not PX4 (autopilot '
                  f'{heartbeat.autopilot}): the rules are PX4 v1.13\'s', file=sys.stderr)
            return EXIT_UNSAFE
        if bad:
            for finding in bad:
                print(f'px4_check: unsafe: {finding.describe()}: {finding.rule.reason}',
                      file=sys.stderr)
            sys.stderr.flush()
            return EXIT_UNSAFE
        print('px4_check: every parameter is safe')
        return EXIT_SAFE

    def destroy_node(self):
        self._link.close()
        return super().destroy_node()


def _check(node, _executor) -> None:
    raise SystemExit(node.run())


def main(args=None):
    run_node('px4_check', Px4CheckNode, args, spin=_check)


if __name__ == '__main__':
    main()
