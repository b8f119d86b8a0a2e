"""Mode and arming requests to a PX4 v1.13 flight controller, free of ROS and of the link: which
request is safe now, the COMMAND_LONG it becomes, and how its COMMAND_ACK reads.

The safe order (docs/mavlink_bridge.md, "Arming order"): actuator commands
stream first, then OFFBOARD while disarmed, then arm in OFFBOARD. "Arm, then OFFBOARD" would let
the rate controller's outputs reach the motors through the pass-through mixer in between. v1.13
allows OFFBOARD only while its offboard signal is present (SET_ACTUATOR_CONTROL_TARGET within
COM_OF_LOSS_T: `src/modules/commander/state_machine_helper.cpp`, main_state_transition) and arms
in OFFBOARD on MAV_CMD_COMPONENT_ARM_DISARM (`src/modules/commander/Commander.cpp`).

Times are seconds of a monotonic clock passed in by the caller.
"""

import math
from dataclasses import dataclass
from typing import Optional, Tuple

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
PX4_CUSTOM_MAIN_MODE_OFFBOARD = 6          # px4_custom_mode.h
# Commander.cpp: param2 = 21196 skips the checks of an arm / disarm (a disarm in the air).
PX4_FORCE_ARM_DISARM = 21196.0
MAV_RESULT_NAMES = {0: 'ACCEPTED', 1: 'TEMPORARILY_REJECTED', 2: 'DENIED', 3: 'UNSUPPORTED',
                    4: 'FAILED', 5: 'IN_PROGRESS', 6: 'CANCELLED'}
MAV_RESULT_ACCEPTED = 0
REQUESTS = ('offboard', 'arm', 'disarm', 'force_disarm')
# A gap longer than this between two actuator commands restarts the stream: well under PX4's
# COM_OF_LOSS_T (0.5 s required, docs/mavlink_bridge.md), 15 periods at 150 Hz.
STREAM_MAX_GAP_S = 0.1


class FcCommandError(ValueError):
    """A request or setting the mode/arming logic does not know; names it."""


def result_name(result: int) -> str:
    """MAV_RESULT's name without its prefix ('ACCEPTED', 'DENIED', ...), or 'MAV_RESULT n'."""
    return MAV_RESULT_NAMES.get(int(result), f'MAV_RESULT {int(result)}')


class CommandStream:
    """How long the bridge's actuator commands have streamed without a gap over
    ``max_gap`` (s). Call :meth:`sent` at each SET_ACTUATOR_CONTROL_TARGET sent."""

    def __init__(self, max_gap: float = STREAM_MAX_GAP_S):
        if not (math.isfinite(max_gap) and max_gap > 0):
            raise FcCommandError(f'max_gap: a positive number of seconds, got {max_gap!r}')
        self.max_gap = float(max_gap)
        self._start = -math.inf
        self._last = -math.inf

    def sent(self, t: float) -> None:
        """One command sent at ``t`` (s)."""
        if t - self._last > self.max_gap:
            self._start = t
        self._last = max(self._last, t)

    def duration(self, t: float) -> float:
        """Seconds the stream has lasted at ``t``; 0 when the last command is older than
        max_gap (or none was sent)."""
        if t - self._last > self.max_gap:
            return 0.0
        return self._last - self._start


@dataclass(frozen=True)
class FcView:
    """What the bridge knows when a request comes.

    link: LinkStatus.state ('waiting', 'up', 'lost', 'latched'), link_reason: why it is not up.
    parameters_block: why the parameter check withholds commands ('' when it does not).
    armed: the FC's armed state (None: no HEARTBEAT yet). mode: PX4's mode name of the last
    HEARTBEAT ('OFFBOARD', 'POSCTL', ...). streaming_s: CommandStream.duration now.
    """

    link: str
    link_reason: str
    parameters_block: str
    armed: Optional[bool]
    mode: str
    streaming_s: float


@dataclass(frozen=True)
class FcCommand:
    """A COMMAND_LONG to send: ``command`` (MAV_CMD) and its seven params."""

    command: int
    params: Tuple[float, float, float, float, float, float, float]


@dataclass(frozen=True)
class Decision:
    """A request judged: ``command`` to send, or None with ``reason`` saying why not."""

    request: str
    command: Optional[FcCommand]
    reason: str


def _command(request: str) -> FcCommand:
    if request == 'offboard':
        return FcCommand(MAV_CMD_DO_SET_MODE, (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                                               float(PX4_CUSTOM_MAIN_MODE_OFFBOARD),
                                               0.0, 0.0, 0.0, 0.0, 0.0))
    if request == 'arm':
        return FcCommand(MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    if request == 'disarm':
        return FcCommand(MAV_CMD_COMPONENT_ARM_DISARM, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    return FcCommand(MAV_CMD_COMPONENT_ARM_DISARM,
                     (0.0, PX4_FORCE_ARM_DISARM, 0.0, 0.0, 0.0, 0.0, 0.0))


def decide(request: str, view: FcView, min_stream_s: float) -> Decision:
    """Whether ``request`` ('offboard', 'arm', 'disarm', 'force_disarm') may go to the FC now.

    offboard: the link up (not latched), the parameters safe, actuator commands streaming for
    at least ``min_stream_s`` (s), and the FC disarmed (or already in OFFBOARD).
    arm: the same, and the FC reporting OFFBOARD. disarm and force_disarm: always (the safe
    direction; force_disarm stops the motors in the air too, see docs/mavlink_bridge.md).
    FcCommandError for an unknown request.
    """
    if request not in REQUESTS:
        raise FcCommandError(f'request: {request!r}, expected one of {", ".join(REQUESTS)}')
    if request in ('disarm', 'force_disarm'):
        return Decision(request, _command(request), '')
    if view.link != 'up':
        return Decision(request, None, f'flight controller link {view.link}: {view.link_reason}')
    if view.parameters_block:
        return Decision(request, None, view.parameters_block)
    if view.streaming_s < min_stream_s:
        return Decision(request, None, f'actuator commands have streamed for '
                                       f'{view.streaming_s:.2f} s, {min_stream_s:.2f} s needed '
                                       f'(PX4 needs its offboard signal)')
    if request == 'offboard':
        if view.armed and view.mode != 'OFFBOARD':
            return Decision(request, None, f'armed in {view.mode}: switch to OFFBOARD only '
                                           f'while disarmed (disarm first)')
        return Decision(request, _command(request), '')
    if view.mode != 'OFFBOARD':
        return Decision(request, None, f'flight controller in {view.mode or "no mode yet"}: '
                                       f'arm only in OFFBOARD (request offboard first)')
    return Decision(request, _command(request), '')


def armed_after_ack(request: str, result: int) -> Optional[bool]:
    """The FC's armed state an accepted COMMAND_ACK of the bridge's own ``request`` proves
    (Commander.cpp answers ARM_DISARM after the arming transition): True for arm, False for
    (force_)disarm; None when it proves nothing (refused, or a mode change)."""
    if result != MAV_RESULT_ACCEPTED:
        return None
    return {'arm': True, 'disarm': False, 'force_disarm': False}.get(request)
