"""calibrate_bag: the platform's configuration from a recorded calibration (rosbag2 in, YAML out).

    ./scripts/run ufo_estimation calibrate_bag BAG_DIR --modules MODULES.yaml \
        [--output OUT.yaml] [--plot PNG] [--force] [--spin cw,ccw,...] [--paper]
        [--accept-poor-fit]

BAG_DIR is a rosbag2 directory (MCAP or sqlite3 storage) holding ``/ufo/module_<i>/imu``
(sensor_msgs/msg/Imu, i = 0..N, 0 = control module), as the demo's calibration.mcap/ or
``ros2 bag record /ufo/module_0/imu ...`` on a full ROS install writes it. The streams are
aligned into sets by the imu_aggregator's core (``ImuAligner``) and solved by the calibration
node's core (``solve_calibration``), so the result is the one the nodes would give. Samples are
read by their header stamps (the IMU's clock), not by the recorder's receive times.

Prints the per-axis excitation, each module's position with its predicted 1-sigma and its fit
(the RMS accelerometer residual of eqn.imualgorithm against the noise floor estimated from the
data, and the gyro residual) and the A-hat. A recording the rigid-body model does not fit (some
module's residual above MAX_FIT_RATIO x its floor: a loose mount, a wrong axis map, swapped
modules) is refused naming the worst module, unless --accept-poor-fit (then a WARNING line on
stderr). Writes OUT.yaml (and the PNG) only after success, atomically; an existing file is
replaced only with --force. Any problem with the input is one line on stderr naming it (the
file, topic and message index of undecodable bytes), exit code 2.
"""

import argparse
import os
import struct
import sys
import tempfile
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np
import yaml
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.serde import SerdeError
from threadpoolctl import threadpool_limits

from ufo_common.bag import BagReadError, check_bag_dir, ufo_typestore
from ufo_estimation.core.calibration import (AXES, MAX_FIT_RATIO, MIN_IMUS, CalibrationOptions,
                                             CalibrationResult, InsufficientExcitationError,
                                             ModuleFaultError, PoorFitError, Recording,
                                             check_fit, solve_calibration)
from ufo_estimation.core.calibration_io import (CalibrationFileError, CalibrationFileExistsError,
                                                write_calibration)
from ufo_common.core.modules import ModuleSpecError, load_modules, parse_spin
from ufo_common.core.stamps import stamp_seconds, to_seconds
from ufo_common.topics import MODULE_IMU, absolute, module_imu_id, module_imu_topic
from ufo_estimation.core.recording import ModuleStream, align_streams

IMU_TYPE = 'sensor_msgs/msg/Imu'
IMU_FLOATS = 37   # float64 after the header: orientation, rates, accelerations, covariances
# What a damaged storage file makes rosbags raise while reading records (garbage lengths give
# OverflowError and struct.error besides its own ReaderError).
STORAGE_ERRORS = (ReaderError, OSError, ValueError, KeyError, struct.error, OverflowError)
EXIT_BAD_INPUT = 2


class BagContentError(ValueError):
    """The bag lacks what a calibration needs (module topics, messages); the message says what."""


class ImuDecodeError(ValueError):
    """One message's bytes are not a sensor_msgs/msg/Imu; the message says why."""


def module_topic(module_id: int) -> str:
    return absolute(module_imu_topic(module_id))


def bag_storage(path: Path) -> str:
    """The storage identifier in a bag's metadata.yaml ('mcap', 'sqlite3'), or 'unknown'."""
    try:
        info = yaml.safe_load((path / 'metadata.yaml').read_text())
        return str(info['rosbag2_bagfile_information']['storage_identifier'])
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return 'unknown'


def module_topics(path: Path) -> List[str]:
    """The module IMU topics of a bag, module 0 first: ``/ufo/module_<i>/imu`` for i = 0..N,
    each of type sensor_msgs/msg/Imu with at least one message.

    BagReadError for a missing, non-bag or unreadable directory; BagContentError for a module
    topic of the wrong type, a gap in the ids, a silent topic or fewer than five IMUs.
    """
    path = Path(path)
    check_bag_dir(path)
    try:
        with Reader(path) as reader:
            found = {c.topic: (c.msgtype, reader.topics[c.topic].msgcount)
                     for c in reader.connections}
    except (ReaderError, OSError, ValueError, KeyError) as err:
        raise BagReadError(f'{path}: unreadable, truncated or corrupted bag: {err}') from None
    ids = {}
    for topic, (msgtype, count) in found.items():
        module_id = module_imu_id(topic)
        if module_id is not None:
            if msgtype != IMU_TYPE:
                raise BagContentError(f'{topic}: type {msgtype}, expected {IMU_TYPE}')
            ids[module_id] = count
    if not ids:
        listed = ', '.join(sorted(found)) or 'none'
        raise BagContentError(f'{path}: no {absolute(MODULE_IMU.name)} topic ({IMU_TYPE}); '
                              f'topics in the bag: {listed}')
    missing = sorted(set(range(max(ids) + 1)) - set(ids))
    if missing:
        raise BagContentError(f'{module_topic(missing[0])}: missing from the bag (module topics '
                              f'found: {", ".join(str(i) for i in sorted(ids))})')
    silent = [i for i in sorted(ids) if ids[i] == 0]
    if silent:
        raise BagContentError(f'{module_topic(silent[0])}: no messages (the module was silent)')
    if len(ids) < MIN_IMUS:
        raise BagContentError(f'{path}: {len(ids)} module IMUs (modules 0..{max(ids)}); the '
                              f'calibration needs at least {MIN_IMUS} (a control module and 4 '
                              f'propelling modules)')
    return [module_topic(i) for i in range(len(ids))]


def imu_sample(raw: bytes, typestore=None):
    """(stamp s, gyro (3,) rad/s, accel (3,) m/s^2) of one sensor_msgs/msg/Imu in CDR.

    Little-endian CDR (what every ROS 2 host writes) is read in place: after the 4-byte
    encapsulation header come header.stamp (int32 sec, uint32 nanosec), frame_id (uint32 length
    with its NUL, the bytes) and, aligned to 8 bytes from the header's end, 37 float64:
    orientation (4), its covariance (9), angular_velocity (3), its covariance (9),
    linear_acceleration (3), its covariance (9). Any other encoding goes through the typestore
    (``typestore``, default the Jazzy one). ImuDecodeError (a ValueError) for bytes that are not
    an Imu: a message of another length than its frame_id implies, cut short, or that the
    typestore cannot decode.
    """
    if raw[:2] == b'\x00\x01':
        if len(raw) < 16:
            raise ImuDecodeError(f'{len(raw)} bytes, shorter than any {IMU_TYPE}')
        sec, nanosec, length = struct.unpack_from('<iII', raw, 4)
        floats = 4 + (((12 + length) + 7) // 8) * 8
        if len(raw) != floats + 8 * IMU_FLOATS:
            raise ImuDecodeError(f'{len(raw)} bytes where a {IMU_TYPE} with its {length}-byte '
                                 f'frame_id has {floats + 8 * IMU_FLOATS}')
        values = struct.unpack_from(f'<{IMU_FLOATS}d', raw, floats)
        return to_seconds(sec, nanosec), values[13:16], values[25:28]
    try:
        msg = (typestore or ufo_typestore()).deserialize_cdr(raw, IMU_TYPE)
    except (SerdeError, ValueError, IndexError, struct.error, OverflowError) as err:
        raise ImuDecodeError(f'{len(raw)} bytes that do not decode as {IMU_TYPE} '
                             f'({err})') from None
    w, a = msg.angular_velocity, msg.linear_acceleration
    return stamp_seconds(msg.header.stamp), (w.x, w.y, w.z), (a.x, a.y, a.z)


def read_module_streams(path: Path) -> List[ModuleStream]:
    """Each module's IMU samples from a bag, module 0 first, in recording order, by their
    header stamps. BagReadError for an unreadable or truncated bag (see module_topics for the
    content checks)."""
    path = Path(path)
    topics = module_topics(path)
    index = {topic: i for i, topic in enumerate(topics)}
    samples = [[] for _ in topics]
    typestore = ufo_typestore()
    where = 'before the first message'
    try:
        with Reader(path) as reader:
            connections = [c for c in reader.connections if c.topic in index]
            for connection, _, raw in reader.messages(connections=connections):
                rows = samples[index[connection.topic]]
                where = f'after {connection.topic} message {len(rows)}'
                try:
                    rows.append(imu_sample(raw, typestore))
                except ImuDecodeError as err:
                    raise BagContentError(f'{path}: {connection.topic} message {len(rows)} (0 = '
                                          f'first): {err} (another type\'s bytes, or a '
                                          f'corrupted bag)') from None
    except BagContentError:
        raise
    except STORAGE_ERRORS as err:
        storage = ', '.join(sorted(p.name for p in path.iterdir() if p.name != 'metadata.yaml'))
        raise BagReadError(f'{path}: unreadable, truncated or corrupted bag ({storage}, '
                           f'{where}): {type(err).__name__}: {err}') from None
    streams = []
    for topic, rows in zip(topics, samples):
        stamps, gyro, accel = (np.array(column, dtype=float) for column in zip(*rows))
        streams.append(ModuleStream(topic, stamps, gyro, accel))
    return streams


def check_coverage(streams: Sequence[ModuleStream], min_fraction: float = 0.5) -> None:
    """BagContentError naming a module whose stream spans less than ``min_fraction`` of the
    longest one's time (it fell silent, or started late): the sets would cover only the overlap,
    and the calibration would quietly use a fraction of the recording."""
    spans = [stream.stamps[-1] - stream.stamps[0] for stream in streams]
    longest = max(spans)
    for stream, span in zip(streams, spans):
        if span < min_fraction * longest:
            raise BagContentError(
                f'{stream.name}: samples over {span:.1f} s ({stream.stamps[0]:.2f} to '
                f'{stream.stamps[-1]:.2f} s) of the {longest:.1f} s the other modules recorded '
                f'(the module fell silent or started late)')


def _resolve_spin(modules, spin_argument: Optional[str], num_rotors: int,
                  modules_path: Path) -> tuple:
    if spin_argument:
        spin = tuple(s.strip().lower() for s in spin_argument.split(',') if s.strip())
        for k, value in enumerate(spin):
            parse_spin(value, f'--spin[{k}]')
        source = '--spin'
    elif modules.spin is not None:
        spin, source = modules.spin, f'{modules_path}: spin'
    else:
        raise ModuleSpecError(f'{modules_path}: no spin list; add spin: [cw, ccw, ...] (one per '
                              f'propelling module) or pass --spin')
    if len(spin) != num_rotors:
        raise ModuleSpecError(f'{source}: {len(spin)} entries, but the bag has N = {num_rotors} '
                              f'propelling modules ({module_topic(1)} .. '
                              f'{module_topic(num_rotors)})')
    return spin


def format_report(bag: Path, recording: Recording, result: CalibrationResult) -> str:
    """The short text report: input, excitation, positions with 1-sigma, mass, A-hat."""
    num_imus = result.positions.shape[0]
    duration = recording.stamps[-1] - recording.stamps[0]
    lines = [f'bag {bag} ({bag_storage(bag)}): {num_imus} module IMUs (N = {num_imus - 1}), '
             f'{recording.stamps.size} sets over {duration:.1f} s; {result.kept_duration_s:.1f} s '
             f'used in {result.segments} segment(s)',
             'excitation (RMS body rate, rad/s): ' + '  '.join(
                 f'{axis} {value:.2f}' for axis, value in zip(AXES, result.excitation_rad_s)),
             'module  position x, y, z (m, body axes, from the GC of the IMUs)   1-sigma (mm)'
             '   accel residual (m/s^2) / floor = ratio   gyro residual (rad/s)']
    for i, (position, sigma) in enumerate(zip(result.positions, result.position_sigma)):
        role = 'control' if i == 0 else 'propel.'
        lines.append(f'  {i:2d} {role}  [{position[0]:+.4f}, {position[1]:+.4f}, '
                     f'{position[2]:+.4f}]{"":26s}{1e3 * sigma:6.2f}   '
                     f'{result.module_accel_residuals[i]:.4f} / {result.module_accel_floors[i]:.4f}'
                     f' = {result.fit_ratios[i]:5.2f}{"":15s}{result.module_gyro_residuals[i]:.4f}')
    lines.append(f'fit: worst accelerometer residual {result.fit_ratios.max():.2f} x its noise '
                 f'floor (module {int(np.argmax(result.fit_ratios))}; refused above '
                 f'{MAX_FIT_RATIO:g} x)')
    lines.append(f'mass {result.mass:.3f} kg; time offsets to module 0 (ms): ' + ', '.join(
        f'{1e3 * offset:+.1f}' for offset in result.time_offsets_s))
    lines.append(f'A-hat (4 x {num_imus - 1}, eqn.dynamicmodel2; rows: thrust/m, roll, pitch, '
                 f'yaw accelerations per N):')
    for row in result.config_matrix:
        lines.append('  [' + ', '.join(f'{value:+9.3f}' for value in row) + ']')
    return '\n'.join(lines)


def render_plot(path: Path, recording: Recording, result: CalibrationResult) -> Path:
    """PNG of module positions (top and side view, 3-sigma circles) and module 0's gyro, written
    to a temporary file beside ``path``, whose path is returned: the caller moves it into place
    (os.replace) once everything else succeeded, or deletes it."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    figure, (top, side, rates) = pyplot.subplots(1, 3, figsize=(15, 4.6))
    positions_cm = 100.0 * result.positions
    sigma_cm = 100.0 * result.position_sigma
    for axes, (u, v), title in ((top, (0, 1), 'top view'), (side, (0, 2), 'side view')):
        for i, (position, sigma) in enumerate(zip(positions_cm, sigma_cm)):
            axes.add_patch(pyplot.Circle((position[u], position[v]), 3.0 * sigma,
                                         color='tab:red', alpha=0.3))
            axes.plot(position[u], position[v], 'ks' if i == 0 else 'bo')
            axes.annotate(str(i), (position[u], position[v]), textcoords='offset points',
                          xytext=(5, 5))
        axes.plot(0.0, 0.0, 'g+', markersize=12)
        axes.set_xlabel(f'{AXES[u]} (cm)')
        axes.set_ylabel(f'{AXES[v]} (cm)')
        axes.set_title(f'{title}: IMUs from their GC (+), 3-sigma shaded')
        axes.set_aspect('equal', adjustable='datalim')
        axes.grid(True)
    time_s = recording.stamps - recording.stamps[0]
    for axis, name in enumerate(AXES):
        rates.plot(time_s, recording.gyro[:, 0, axis], lw=0.6,
                   label=f'{name}: RMS {result.excitation_rad_s[axis]:.2f} rad/s')
    rates.set_xlabel('time (s)')
    rates.set_ylabel('control-module gyro (rad/s)')
    rates.set_title('excitation')
    rates.legend(loc='upper right')
    rates.grid(True)
    figure.tight_layout()
    handle, temporary = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.png', dir=path.parent)
    os.close(handle)
    try:
        figure.savefig(temporary, dpi=110, format='png')
    except (OSError, ValueError):
        os.unlink(temporary)
        raise
    finally:
        pyplot.close(figure)
    return Path(temporary)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='calibrate_bag', description='Compute the ufo configuration (module positions, '
        'rotations, mass, inertia, A-hat) from a rosbag2 recording of the module IMUs.')
    parser.add_argument('bag', type=Path, help='rosbag2 directory (MCAP or sqlite3)')
    parser.add_argument('--modules', type=Path, required=True,
                        help='MODULES.yaml: what is known of the modules before calibrating')
    parser.add_argument('--output', type=Path, help='write the calibration here (YAML)')
    parser.add_argument('--plot', type=Path, help='write a PNG of positions and excitation')
    parser.add_argument('--force', action='store_true', help='replace existing output files')
    parser.add_argument('--spin', help="cw/ccw per propelling module, comma-separated "
                        "(default: the modules file's spin list)")
    parser.add_argument('--paper', action='store_true',
                        help="the paper's plain equations (no bias, scale or time-offset terms)")
    parser.add_argument('--accept-poor-fit', action='store_true',
                        help='write the calibration even when the rigid-body model does not fit '
                        f'the recording (a module\'s accelerometer residual above '
                        f'{MAX_FIT_RATIO:g} x its noise floor); warns')
    parser.add_argument('--gyro-lowpass-hz', type=float, default=CalibrationOptions.gyro_lowpass_hz,
                        help='low-pass cut-off, Hz (the paper: 4)')
    parser.add_argument('--min-excitation', type=float,
                        default=CalibrationOptions.min_excitation_rad_s,
                        help='minimum RMS body rate about each axis, rad/s')
    return parser


def run(args: argparse.Namespace) -> str:
    """The whole tool for parsed arguments: returns the report; raises the input's errors."""
    for option, target in (('--output', args.output), ('--plot', args.plot)):
        if target is None:
            continue
        if target.exists() and not args.force:
            raise CalibrationFileExistsError(f'{option} {target}: exists; pass --force to '
                                             f'replace it')
        if not target.parent.is_dir():
            raise CalibrationFileError(f'{option} {target}: directory {target.parent} does not '
                                       f'exist')
    modules = load_modules(args.modules)
    options = (CalibrationOptions.paper if args.paper else CalibrationOptions)(
        gyro_lowpass_hz=args.gyro_lowpass_hz, min_excitation_rad_s=args.min_excitation)
    streams = read_module_streams(args.bag)
    spin = _resolve_spin(modules, args.spin, len(streams) - 1, args.modules)
    check_coverage(streams)
    recording = align_streams(streams)
    result = solve_calibration(recording, modules, spin, options)
    poor_fit = False
    try:
        check_fit(result)
    except PoorFitError as err:
        if not args.accept_poor_fit:
            raise
        poor_fit = True
        print(f'calibrate_bag: WARNING: {err}; accepted (--accept-poor-fit): the geometry '
              f'may be wrong', file=sys.stderr)
    report = format_report(args.bag, recording, result)
    plot = render_plot(args.plot, recording, result) if args.plot is not None else None
    try:
        if args.output is not None:
            write_calibration(args.output, result, force=args.force, metadata={
                'source': 'calibrate_bag', 'bag': str(args.bag.resolve()),
                'modules_file': str(args.modules.resolve()), 'spin': list(spin),
                'model': 'paper' if args.paper else 'extended',
                'sets': int(recording.stamps.size),
                'fit_ratios': [round(float(ratio), 3) for ratio in result.fit_ratios],
                'poor_fit_accepted': poor_fit})
            report += f'\ncalibration written to {args.output}'
        if plot is not None:
            os.replace(plot, args.plot)
            report += f'\nplot written to {args.plot}'
    finally:
        if plot is not None and plot.exists():
            plot.unlink()
    return report


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Console entry point: 0 on success, 2 with one line on stderr for any bad input."""
    args = _parser().parse_args(argv)
    try:
        # The least squares are small: BLAS threads only contend (90 s of 9 IMUs solved in
        # 0.9 s with them on a loaded 2-core host, 0.25 s on one).
        with threadpool_limits(limits=1, user_api='blas'):
            report = run(args)
    except PoorFitError as err:
        print(f'calibrate_bag: {args.bag}: {err}; nothing written (--accept-poor-fit writes it '
              f'anyway)', file=sys.stderr)
        return EXIT_BAD_INPUT
    except (InsufficientExcitationError, ModuleFaultError) as err:
        print(f'calibrate_bag: {args.bag}: {err}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except (ValueError, CalibrationFileExistsError) as err:
        print(f'calibrate_bag: {err}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as err:
        print(f'calibrate_bag: {err.filename or ""}: {err.strerror or err}', file=sys.stderr)
        return EXIT_BAD_INPUT
    print(report)
    return 0


if __name__ == '__main__':
    sys.exit(main())
