"""The MAVLink link's logic, free of ROS and of sockets: the connection-string check, link health
(the failsafe), the TIMESYNC clock-offset estimate and the .tlog format.

Times are passed in by the caller (seconds of a monotonic clock for the health, nanoseconds of
the local clock for TIMESYNC, microseconds for the tlog), so every piece is testable without a
link and replays exactly from a log.
"""

import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, List, Optional, Tuple, Union

UDP_SCHEMES = ('udpin', 'udpout', 'udp', 'udpbcast', 'tcp', 'tcpin')
MAVLINK1_MARKER = 0xFE
MAVLINK2_MARKER = 0xFD
_SIGNED_FLAG = 0x01
_TLOG_STAMP = struct.Struct('>Q')


class LinkConfigError(ValueError):
    """A connection string, timeout or file the bridge cannot use; names the parameter."""


class TlogError(ValueError):
    """A .tlog file that is not 8-byte timestamps followed by MAVLink frames."""


def check_fcu_url(url: str) -> str:
    """The kind of link ``url`` names: 'network' (udpin:/udpout:/udp:/udpbcast:/tcp:/tcpin:
    HOST:PORT, PORT in 1..65535) or 'serial' (a device path such as /dev/serial0, baud set
    apart). Raises LinkConfigError naming fcu_url for anything else, so a typo is one clear line
    instead of pymavlink trying to open it as a serial port."""
    if not isinstance(url, str) or not url:
        raise LinkConfigError(f'fcu_url: empty; give e.g. udpout:127.0.0.1:14540 or '
                              f'/dev/serial0, got {url!r}')
    scheme, _, rest = url.partition(':')
    if scheme in UDP_SCHEMES:
        host, _, port = rest.rpartition(':')
        if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
            raise LinkConfigError(f'fcu_url: {url!r}: expected {scheme}:HOST:PORT with PORT in '
                                  f'1..65535')
        return 'network'
    if url.startswith('/dev/') or url.startswith('COM'):
        return 'serial'
    raise LinkConfigError(f'fcu_url: {url!r} is not a pymavlink connection string (udpin:HOST:'
                          f'PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial device /dev/...)')


@dataclass(frozen=True)
class LinkStatus:
    """The link's health at one time.

    state: 'waiting' (never up), 'up' (HEARTBEAT and IMU fresh: commands may go out), 'lost', or
    'latched' (fresh again, but it was lost while the FC was armed: commands stay withheld until
    the FC reports disarmed). reason: why it is not up ('' when up). heartbeat_age, imu_age: s
    since the last one (inf if none yet). heartbeat_fresh: a HEARTBEAT within the timeout (the
    link itself is alive).
    """

    state: str
    reason: str
    heartbeat_age: float
    imu_age: float
    heartbeat_fresh: bool


class LinkMonitor:
    """Failsafe of the bridge: the flight controller counts as lost when its HEARTBEAT is older
    than ``heartbeat_timeout`` (s) or its IMU stream older than ``imu_timeout`` (s); actuator
    commands may be sent only while it is 'up'.

    A loss while the FC is armed latches: PX4 v1.13 does not latch its own offboard-loss
    Lockdown/Terminate (commander's set_nav_state clears armed.lockdown / force_failsafe every
    cycle and sets them only while the loss lasts), so commands resumed on the link's return
    would restart the motors of a falling vehicle. The link stays 'latched' until a HEARTBEAT
    reports the FC disarmed; commands flow again from there (PX4 ignores them until a new arm).

    Call :meth:`heartbeat` (with the HEARTBEAT's armed flag) and :meth:`imu` at each arrival and
    :meth:`status` / :meth:`transition` with the same monotonic clock (s).
    """

    def __init__(self, heartbeat_timeout: float, imu_timeout: float):
        for name, value in (('heartbeat_timeout', heartbeat_timeout),
                            ('imu_timeout', imu_timeout)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise LinkConfigError(f'{name}: a positive number of seconds, got {value!r}')
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.imu_timeout = float(imu_timeout)
        self._last_heartbeat = -math.inf
        self._last_imu = -math.inf
        self._was_up = False
        self._heartbeat_was_fresh = False
        self._reported_state = 'waiting'
        self._fc_armed = False
        self._latched_at: Optional[float] = None    # s, when a loss while armed latched

    def heartbeat(self, t: float, armed: bool) -> bool:
        """Record a HEARTBEAT at ``t`` (s) reporting the FC ``armed`` or not. True when it
        (re)connects the link: the first one, or the first after the heartbeat timed out; the
        caller then asks for the streams. A HEARTBEAT reporting disarmed ends a latch."""
        self._latch_if_lost(t)
        reconnect = not self._heartbeat_was_fresh or t - self._last_heartbeat > \
            self.heartbeat_timeout
        self._last_heartbeat = max(self._last_heartbeat, t)
        self._heartbeat_was_fresh = True
        self._fc_armed = bool(armed)
        if not self._fc_armed:
            self._latched_at = None
        return reconnect

    def command_acknowledged(self, t: float, armed: bool) -> None:
        """The FC accepted (COMMAND_ACK ACCEPTED) the bridge's own arm (``armed`` True) or
        disarm (False) at ``t`` (s), before its next HEARTBEAT says so. An arm counts at once,
        so a loss in the second before that HEARTBEAT latches too. A disarm ends a latch like a
        HEARTBEAT reporting disarmed: Commander.cpp acknowledges only after the transition, and
        the caller passes only the answer to its own pending disarm (docs/mavlink_bridge.md,
        "What the bridge trusts"). Nothing else here ends a latch."""
        self._latch_if_lost(t)
        self._fc_armed = bool(armed)
        if not self._fc_armed:
            self._latched_at = None

    def _latch_if_lost(self, t: float) -> None:
        if self._latched_at is None and self._fc_armed and self._was_up \
                and self._freshness(t)[0]:
            self._latched_at = t

    def _freshness(self, t: float):
        """(reason it is not fresh or '', heartbeat age s, imu age s, heartbeat fresh)."""
        heartbeat_age = t - self._last_heartbeat
        imu_age = t - self._last_imu
        heartbeat_fresh = heartbeat_age <= self.heartbeat_timeout
        if not heartbeat_fresh:
            reason = ('no HEARTBEAT yet' if math.isinf(heartbeat_age)
                      else f'no HEARTBEAT for {heartbeat_age:.1f} s')
        elif imu_age > self.imu_timeout:
            reason = ('no IMU stream yet' if math.isinf(imu_age)
                      else f'IMU stream stale for {imu_age:.3f} s')
        else:
            reason = ''
        return reason, heartbeat_age, imu_age, heartbeat_fresh

    def imu(self, t: float) -> None:
        """Record an IMU sample (the stream that clocks the controller) at ``t`` (s)."""
        self._latch_if_lost(t)
        self._last_imu = max(self._last_imu, t)

    def status(self, t: float) -> LinkStatus:
        """The health at ``t`` (s); never earlier than the last recorded arrival. A loss seen
        here while the FC is armed latches (class docstring)."""
        self._latch_if_lost(t)
        reason, heartbeat_age, imu_age, heartbeat_fresh = self._freshness(t)
        if reason:
            state = 'lost' if self._was_up else 'waiting'
        elif self._latched_at is not None:
            state = 'latched'
            reason = ('link lost while the flight controller was armed: commands withheld '
                      'until it reports disarmed (then arm again)')
        else:
            state = 'up'
            self._was_up = True
        return LinkStatus(state=state, reason=reason, heartbeat_age=heartbeat_age,
                          imu_age=imu_age, heartbeat_fresh=heartbeat_fresh)

    def transition(self, t: float) -> Optional[LinkStatus]:
        """The status at ``t`` if its state changed since the last call (to report it), else
        None. Also notes a heartbeat timeout, so the next HEARTBEAT counts as a reconnect."""
        status = self.status(t)
        if not status.heartbeat_fresh:
            self._heartbeat_was_fresh = False
        if status.state == 'up':
            self._was_up = True
        if status.state == self._reported_state:
            return None
        self._reported_state = status.state
        return status


class TimesyncEstimator:
    """Offset of the flight controller's clock from the local one, from TIMESYNC (111)
    exchanges: the local side sends tc1 = 0, ts1 = its time; the FC answers tc1 = its time,
    ts1 = the same ts1. offset = tc1 + rtt / 2 - t_receive (ns, remote minus local), averaged
    exponentially over answers whose round trip is at most ``max_rtt_ns``; converged after
    ``min_samples`` of them. An answer more than ``reset_jump_ns`` from the estimate (the FC
    rebooted) starts the estimate again. Until it converges the caller stamps with receive time.
    """

    def __init__(self, max_rtt_ns: int, min_samples: int = 5, smoothing: float = 0.2,
                 reset_jump_ns: int = 100_000_000):
        if not max_rtt_ns > 0:
            raise LinkConfigError(f'timesync_max_rtt: must be positive, got {max_rtt_ns!r}')
        if not 0.0 < smoothing <= 1.0:
            raise LinkConfigError(f'smoothing: in (0, 1], got {smoothing!r}')
        self.max_rtt_ns = int(max_rtt_ns)
        self.min_samples = int(min_samples)
        self.smoothing = float(smoothing)
        self.reset_jump_ns = int(reset_jump_ns)
        self.offset_ns: Optional[int] = None
        self.samples = 0
        self.rejected = 0
        self.resets = 0
        self.last_rtt_ns: Optional[int] = None

    @property
    def converged(self) -> bool:
        """Whether enough answers were averaged to stamp with the FC's clock."""
        return self.samples >= self.min_samples

    def add_answer(self, local_send_ns: int, remote_ns: int, local_receive_ns: int) -> bool:
        """Use one TIMESYNC answer (all ns). False (counted in ``rejected``) when its round trip
        is negative or longer than max_rtt_ns."""
        rtt = local_receive_ns - local_send_ns
        if rtt < 0 or rtt > self.max_rtt_ns:
            self.rejected += 1
            return False
        self.last_rtt_ns = rtt
        # Integers: an epoch in ns (~1.8e18) as a float keeps only 256 ns.
        offset = int(remote_ns) + rtt // 2 - int(local_receive_ns)
        if self.offset_ns is not None and abs(offset - self.offset_ns) > self.reset_jump_ns:
            self.resets += 1
            self.offset_ns, self.samples = None, 0
        if self.offset_ns is None:
            self.offset_ns = offset
        else:
            self.offset_ns += int(round(self.smoothing * (offset - self.offset_ns)))
        self.samples += 1
        return True

    def to_local_ns(self, remote_ns: int) -> Optional[int]:
        """The local time (ns) of a remote time (ns), or None until converged."""
        if not self.converged:
            return None
        return int(remote_ns) - self.offset_ns


def mavlink_frame_length(buffer: bytes, offset: int = 0) -> int:
    """Length in bytes of the MAVLink 1 or 2 frame starting at ``buffer[offset]`` (header,
    payload, checksum, and the 13-byte signature of a signed v2 frame). TlogError if the byte
    there is no frame marker or the header is cut off."""
    if offset >= len(buffer):
        raise TlogError(f'byte {offset}: end of data where a frame should start')
    marker = buffer[offset]
    if marker == MAVLINK1_MARKER:
        if offset + 2 > len(buffer):
            raise TlogError(f'byte {offset}: MAVLink 1 header cut off')
        return 8 + buffer[offset + 1]
    if marker == MAVLINK2_MARKER:
        if offset + 3 > len(buffer):
            raise TlogError(f'byte {offset}: MAVLink 2 header cut off')
        signed = buffer[offset + 2] & _SIGNED_FLAG
        return 12 + buffer[offset + 1] + (13 if signed else 0)
    raise TlogError(f'byte {offset}: 0x{marker:02x} is not a MAVLink frame marker')


class TlogWriter:
    """Writes a .tlog: for each frame an 8-byte big-endian timestamp (microseconds since the
    Unix epoch, the format of MAVProxy, QGroundControl and pymavlink's mavlogdump) followed by
    the raw MAVLink frame. Refuses an existing file (a log is never overwritten)."""

    def __init__(self, path: Union[str, Path]):
        self.path = Path(path)
        try:
            self._file: BinaryIO = open(self.path, 'xb')
        except FileExistsError:
            raise LinkConfigError(f'tlog_path: {self.path} exists; a log is never overwritten, '
                                  f'choose a new name') from None
        except OSError as err:
            raise LinkConfigError(f'tlog_path: {self.path}: cannot create: {err.strerror}') \
                from None
        self.frames = 0

    def write(self, timestamp_us: int, frame: bytes) -> None:
        """Append one frame (bytes of exactly one MAVLink frame) stamped ``timestamp_us``."""
        if mavlink_frame_length(frame) != len(frame):
            raise TlogError(f'frame: {len(frame)} bytes, but its header says '
                            f'{mavlink_frame_length(frame)}')
        self._file.write(_TLOG_STAMP.pack(int(timestamp_us)) + bytes(frame))
        self.frames += 1

    def flush(self) -> None:
        """Push the written frames to the file (the bridge does so once a second)."""
        self._file.flush()

    def close(self) -> None:
        """Flush and close the file."""
        self._file.close()


@dataclass(frozen=True)
class TlogContents:
    """A read .tlog: frames as (timestamp_us, frame bytes) in file order; trailing_bytes: the
    size of an incomplete last record (a log cut off by a crash), 0 for a complete file."""

    frames: List[Tuple[int, bytes]]
    trailing_bytes: int


def read_tlog(path: Union[str, Path]) -> TlogContents:
    """All frames of the .tlog at ``path`` (TlogWriter's format, also MAVProxy's). An incomplete
    last record is reported in trailing_bytes; TlogError names the path and byte otherwise."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise TlogError(f'{path}: cannot read: {err.strerror}') from None
    frames = []
    offset = 0
    while offset < len(data):
        if offset + _TLOG_STAMP.size + 3 > len(data):
            break
        (stamp,) = _TLOG_STAMP.unpack_from(data, offset)
        try:
            length = mavlink_frame_length(data, offset + _TLOG_STAMP.size)
        except TlogError as err:
            raise TlogError(f'{path}: {err}') from None
        end = offset + _TLOG_STAMP.size + length
        if end > len(data):
            break
        frames.append((stamp, data[offset + _TLOG_STAMP.size:end]))
        offset = end
    return TlogContents(frames=frames, trailing_bytes=len(data) - offset)
