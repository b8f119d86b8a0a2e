"""The PX4 v1.13 parameters this stack depends on: what each must be and why
(docs/mavlink_bridge.md, "The pre-flight check").

ROS-free: the rules are data (``RULES``); :func:`evaluate` turns the values read from a flight
controller (PARAM_VALUE) into one :class:`Finding` per rule; :class:`ParameterFetcher` schedules
PARAM_REQUEST_READ with retries for whoever owns the link (the ``px4_check`` script, which may
block, and the bridge, whose executor may not); :func:`decode_param_value` undoes PX4's bytewise
encoding of integer parameters.

Each rule names the PX4 file its claim comes from (``source``). ``verified`` says how it was
checked here: the v1.13.0 tag itself could not be read from this workplace, so "stored sources"
means the claim (the enum numbers) is the same in the stored PX4 commander_params.c before v1.13
(commit 629f7ba) and in v1.14, and therefore in v1.13 between them; "issue 10" means it is the
reading of the v1.13.0 sources reported in issue 10, not re-read here; "not verified" says so.
"""

import math
import struct
from dataclasses import dataclass
from typing import Dict, Mapping, Optional, Sequence, Tuple

# MAV_PARAM_TYPE values PX4 sends (common.xml); integers travel bytewise in the float field.
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
_INTEGER_TYPES = {1: '<B', 2: '<b', 3: '<H', 4: '<h', 5: '<I', MAV_PARAM_TYPE_INT32: '<i'}

COMMANDER = 'src/modules/commander/commander_params.c'
EKF2 = 'src/modules/ekf2/ekf2_params.c'
STORED = 'stored sources (pre-v1.13 629f7ba and v1.14 agree)'
ISSUE = 'issue 10 (v1.13.0 sources), not re-read here'
NOT_VERIFIED = 'not verified against PX4 sources'


class ParameterRuleError(ValueError):
    """A rule or a value the check cannot use; names the parameter."""


@dataclass(frozen=True)
class Rule:
    """What one PX4 parameter must be.

    kind: 'one_of' (value in ``values``), 'range' (low <= value <= high, either may be None),
    'bits' (every bit of ``bits_set`` set and of ``bits_clear`` clear) or 'info' (shown, never
    unsafe: the right value depends on the vehicle). required: the requirement as the table
    prints it; reason: why; source: the PX4 file the claim comes from; verified: how
    (module docstring). optional: a parameter some v1.13 builds lack; absent, it is safe.
    """

    name: str
    kind: str
    required: str
    reason: str
    source: str
    verified: str
    values: Tuple[float, ...] = ()
    low: Optional[float] = None
    high: Optional[float] = None
    bits_set: int = 0
    bits_clear: int = 0
    optional: bool = False

    def allows(self, value: float) -> bool:
        """Whether ``value`` meets the rule ('info' rules allow everything)."""
        if self.kind == 'one_of':
            return any(value == allowed for allowed in self.values)
        if self.kind == 'range':
            return (self.low is None or value >= self.low) and \
                (self.high is None or value <= self.high)
        if self.kind == 'bits':
            bits = int(value)
            return bits == value and bits & self.bits_set == self.bits_set and \
                not bits & self.bits_clear
        if self.kind == 'info':
            return True
        raise ParameterRuleError(f'{self.name}: unknown rule kind {self.kind!r}')


# The parameters the ufo stack depends on, in the order the table prints them.
RULES: Tuple[Rule, ...] = (
    Rule('NAV_RCL_ACT', 'one_of', '5 (Terminate) or 6 (Lockdown)',
         'RC loss in OFFBOARD switches to this action; 2 (Return, the default), 1 (Hold) or 3 '
         '(Land) run the rate controller through the pass-through mixer and drive the motors',
         COMMANDER, STORED, values=(5.0, 6.0)),
    Rule('COM_RCL_EXCEPT', 'bits', 'bit 2 (Offboard) clear, e.g. 0',
         'with bit 2 set RC loss in OFFBOARD is ignored: the kill switch is gone and no action '
         'stops the motors', COMMANDER, STORED, bits_clear=0b100),
    Rule('COM_OBL_ACT', 'one_of', '3 (Terminate) or 4 (Lockdown)',
         'offboard loss without RC: Land / Hold / Return drive the motors through the '
         'pass-through mixer', COMMANDER, STORED, values=(3.0, 4.0)),
    Rule('COM_OBL_RC_ACT', 'one_of', '6 (Terminate) or 7 (Lockdown)',
         'offboard loss with RC: Position / Altitude / Manual / Return / Land / Hold drive the '
         'motors through the pass-through mixer', COMMANDER, STORED, values=(6.0, 7.0)),
    Rule('COM_OF_LOSS_T', 'range', '0 < x <= 0.5 s',
         'how long PX4 waits without SET_ACTUATOR_CONTROL_TARGET before the offboard-loss '
         'action; the bridge stops sending within imu_timeout (0.2 s) of a loss',
         COMMANDER, STORED, low=0.01, high=0.5),
    Rule('COM_PREARM_MODE', 'one_of', '0 (Disabled)',
         'pre-armed, PX4 outputs control 3 (module 4) as NaN and holds it at 0 in the spin-up '
         'ramp; 0 keeps every output at PWM_MAIN_DISARM until armed', COMMANDER, ISSUE,
         values=(0.0,)),
    Rule('SYS_CTRL_ALLOC', 'one_of', '0 (mixer files)',
         'control allocation ignores the SD card\'s pass-through mixer',
         'src/modules/control_allocator', NOT_VERIFIED, values=(0.0,), optional=True),
    Rule('MAV_FWDEXTSP', 'one_of', '1 (the default)',
         'forwarding of external setpoints; whether v1.13 still gates message 139 with it is '
         'not verified, 1 is the safe side', 'src/modules/mavlink/mavlink_params.c',
         NOT_VERIFIED, values=(1.0,), optional=True),
    Rule('SYS_AUTOSTART', 'one_of', '4001, 6001 or 8001 (generic quad / hexa X / octo X)',
         'the airframe whose main mixer (quad_x / hexa_x / octo_x.main.mix) the SD card '
         'replaces with the pass-through', 'ROMFS/px4fmu_common/init.d/airframes',
         NOT_VERIFIED, values=(4001.0, 6001.0, 8001.0)),
    Rule('EKF2_AID_MASK', 'bits', '24 (bit 3 vision position, bit 4 vision yaw; bit 0 GPS clear)',
         'EKF2 fuses VISION_POSITION_ESTIMATE; GPS indoors would fight the mocap', EKF2, ISSUE,
         bits_set=0b11000, bits_clear=0b1),
    Rule('EKF2_HGT_MODE', 'one_of', '3 (vision)',
         'height from the mocap, not the barometer', EKF2, ISSUE, values=(3.0,)),
    Rule('EKF2_EV_DELAY', 'range', '1..300 ms: the mocap latency (capture to FC)',
         'the bridge stamps vision with its send time, so EKF2 must subtract the whole mocap '
         'latency (/diagnostics mocap_age_ms_p50 measures the part up to the bridge)', EKF2,
         ISSUE, low=1.0, high=300.0),
    Rule('EKF2_EV_POS_X', 'info', 'x of the IMUs\' centre from the FC IMU, m (FRD)',
         'mocap reports the centre of the module IMUs, not the FC\'s IMU', EKF2, ISSUE),
    Rule('EKF2_EV_POS_Y', 'info', 'y of the IMUs\' centre from the FC IMU, m (FRD)',
         'as EKF2_EV_POS_X', EKF2, ISSUE),
    Rule('EKF2_EV_POS_Z', 'info', 'z of the IMUs\' centre from the FC IMU, m (FRD)',
         'as EKF2_EV_POS_X', EKF2, ISSUE),
    Rule('PWM_MAIN_DISARM', 'range', '800..1000 us, below PWM_MAIN_MIN',
         'the pulse of a stopped motor while disarmed and after Lockdown / Terminate',
         'src/drivers/pwm_out', NOT_VERIFIED, low=800.0, high=1000.0),
    Rule('PWM_MAIN_MIN', 'range', '900..1200 us, above PWM_MAIN_DISARM',
         'u = 0 of the pass-through maps here', 'src/drivers/pwm_out', NOT_VERIFIED,
         low=900.0, high=1200.0),
    Rule('PWM_MAIN_MAX', 'range', '1800..2100 us',
         'u = 1 of the pass-through maps here; the thrust curve was measured against it',
         'src/drivers/pwm_out', NOT_VERIFIED, low=1800.0, high=2100.0),
)

RULE_NAMES: Tuple[str, ...] = tuple(rule.name for rule in RULES)

# Not a parameter: the firmware AUTOPILOT_VERSION reports (px4_check asks for it).
FIRMWARE_RULE = Rule('firmware', 'one_of', 'PX4 1.13.x',
                     'v1.14 removed SET_ACTUATOR_CONTROL_TARGET (PR #20837): nothing would '
                     'reach the motors', 'src/modules/mavlink/mavlink_receiver.cpp', ISSUE,
                     values=(1.13,), optional=True)


def firmware_version(flight_sw_version: int) -> float:
    """major.minor (e.g. 1.13) of AUTOPILOT_VERSION.flight_sw_version (bytes major, minor,
    patch, type from the most significant)."""
    major, minor = (flight_sw_version >> 24) & 0xFF, (flight_sw_version >> 16) & 0xFF
    return round(major + minor / 100.0, 2)


@dataclass(frozen=True)
class Finding:
    """One parameter's verdict. verdict: 'safe', 'unsafe', 'unread' (no PARAM_VALUE: counts as
    unsafe), 'absent' (an optional parameter this build lacks: safe) or 'info' (shown, never
    unsafe). value: as read (None when unread)."""

    rule: Rule
    value: Optional[float]
    verdict: str

    @property
    def blocks(self) -> bool:
        """Whether this finding makes the vehicle unsafe to command."""
        return self.verdict in ('unsafe', 'unread')

    def describe(self) -> str:
        """One line: 'NAV_RCL_ACT = 2 (needs 5 (Terminate) or 6 (Lockdown))'."""
        found = 'not read' if self.value is None else format_value(self.value)
        return f'{self.rule.name} = {found} (needs {self.rule.required})'


def format_value(value: float) -> str:
    """A parameter value as the table prints it: integers without a decimal point."""
    if math.isfinite(value) and value == int(value) and abs(value) < 1e9:
        return str(int(value))
    return f'{value:.4g}'


def evaluate(values: Mapping[str, float], rules: Sequence[Rule] = RULES) -> Tuple[Finding, ...]:
    """One Finding per rule for the parameters read (``values``: name -> value; a name missing
    was not answered)."""
    findings = []
    for rule in rules:
        value = values.get(rule.name)
        if value is None:
            verdict = 'absent' if rule.optional else 'unread'
        elif rule.kind == 'info':
            verdict = 'info'
        elif not math.isfinite(value):
            verdict = 'unsafe'
        else:
            verdict = 'safe' if rule.allows(value) else 'unsafe'
        findings.append(Finding(rule=rule, value=value, verdict=verdict))
    by_name = {finding.rule.name: finding for finding in findings}
    # Cross-parameter: a stopped motor's pulse must lie below the one of u = 0.
    disarm, low = by_name.get('PWM_MAIN_DISARM'), by_name.get('PWM_MAIN_MIN')
    if disarm and low and disarm.verdict == 'safe' and low.verdict == 'safe' and \
            not disarm.value < low.value:
        findings[findings.index(disarm)] = Finding(disarm.rule, disarm.value, 'unsafe')
    return tuple(findings)


def unsafe(findings: Sequence[Finding]) -> Tuple[Finding, ...]:
    """The findings that make the vehicle unsafe to command."""
    return tuple(finding for finding in findings if finding.blocks)


def table(findings: Sequence[Finding]) -> str:
    """The findings as a text table: parameter, found, verdict, required, why, PX4 source."""
    rows = [('parameter', 'found', 'verdict', 'required', 'why', 'PX4 source (verified)')]
    for finding in findings:
        found = 'not read' if finding.value is None else format_value(finding.value)
        rows.append((finding.rule.name, found, finding.verdict.upper() if finding.blocks
                     else finding.verdict, finding.rule.required, finding.rule.reason,
                     f'{finding.rule.source} ({finding.rule.verified})'))
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    lines = []
    for row in rows:
        lines.append('  '.join(cell.ljust(width) for cell, width in zip(row[:3], widths)) +
                     f'  {row[3]}')
        if row is not rows[0]:
            lines.append(' ' * (sum(widths) + 6) + f'  why: {row[4]}; {row[5]}')
    return '\n'.join(lines)


def decode_param_value(value: float, param_type: int) -> float:
    """The value of a PARAM_VALUE: PX4 sends integer parameters bytewise in the float field
    (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), floats as they are."""
    if param_type in _INTEGER_TYPES:
        raw = struct.pack('<f', value)
        fmt = _INTEGER_TYPES[param_type]
        return float(struct.unpack(fmt, raw[:struct.calcsize(fmt)])[0])
    return float(value)


def encode_param_value(value: float, param_type: int) -> float:
    """The float field that carries ``value`` of ``param_type`` bytewise (the inverse of
    :func:`decode_param_value`; a flight-controller side uses it)."""
    if param_type in _INTEGER_TYPES:
        fmt = _INTEGER_TYPES[param_type]
        raw = struct.pack(fmt, int(value)).ljust(4, b'\0')
        return struct.unpack('<f', raw)[0]
    return float(value)


class ParameterFetcher:
    """Which PARAM_REQUEST_READ to send when: each name is asked for up to ``attempts`` times,
    ``retry_s`` apart, at most ``window`` unanswered at once (a serial link is not flooded).

    Call :meth:`due` with a monotonic time (s) and send a request for each name it returns;
    :meth:`receive` each PARAM_VALUE; :attr:`finished` once every name was answered or ran out
    of attempts (its last retry timed out).
    """

    def __init__(self, names: Sequence[str], retry_s: float = 0.3, attempts: int = 5,
                 window: int = 8):
        if not (retry_s > 0 and attempts >= 1 and window >= 1):
            raise ParameterRuleError(f'parameter fetch: retry_s > 0, attempts >= 1 and window >= '
                                     f'1, got {retry_s!r}, {attempts!r}, {window!r}')
        for name in names:
            if not 0 < len(name) <= 16:
                raise ParameterRuleError(f'{name!r}: a PX4 parameter name has 1..16 characters')
        self.names = tuple(names)
        self.retry_s = float(retry_s)
        self.attempts = int(attempts)
        self.window = int(window)
        self.values: Dict[str, float] = {}
        self._asked: Dict[str, Tuple[int, float]] = {}      # name -> (requests, last time s)

    def due(self, t: float) -> Tuple[str, ...]:
        """The names to request at ``t`` (s); they count as requested."""
        waiting = [name for name in self.names if name not in self.values]
        in_flight = sum(1 for name in waiting if name in self._asked and
                        t - self._asked[name][1] < self.retry_s)
        out = []
        for name in waiting:
            count, last = self._asked.get(name, (0, -math.inf))
            if count >= self.attempts or t - last < self.retry_s:
                continue
            if in_flight >= self.window:
                break
            self._asked[name] = (count + 1, t)
            in_flight += 1
            out.append(name)
        return tuple(out)

    def receive(self, name: str, value: float) -> None:
        """Record one PARAM_VALUE (names not asked for are ignored)."""
        if name in self.names:
            self.values[name] = float(value)

    def finished(self, t: float) -> bool:
        """Whether every name was answered or gave up at ``t`` (s)."""
        for name in self.names:
            if name in self.values:
                continue
            count, last = self._asked.get(name, (0, -math.inf))
            if count < self.attempts or t - last < self.retry_s:
                return False
        return True
