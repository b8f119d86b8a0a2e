#!/usr/bin/env python3
"""Benchmark of the calibration: 90 s of 100 Hz data from 9 IMUs (platform C, N = 8).

    . scripts/env.sh && python scripts/bench_calibration.py [--runs 7] [--seconds 90]

The recording is made once by the sim core with the IMU errors of docs/calibration.md
(calibration_report.HARDWARE_ERRORS). Timed, median and range over ``--runs``:
solve_calibration on the aligned sets (target: under 1 s), with our model and the paper's;
align_streams (the aggregator's ImuAligner over all 8,100 samples); and the whole
`calibrate_bag` (read the MCAP bag, align, solve, report) on a bag of the same recording.
"""

import argparse
import contextlib
import io
import tempfile
import time
from pathlib import Path

import numpy as np
from ament_index_python.packages import get_package_share_directory
from calibration_report import record
from rosbags.typesys import Stores, get_typestore
from threadpoolctl import threadpool_limits
from ufo_estimation import calibrate_bag
from ufo_common.bag import BagRecorder
from ufo_estimation.core.calibration import CalibrationOptions, solve_calibration
from ufo_common.core.modules import load_modules
from ufo_common.core.stamps import nanoseconds_to_fields
from ufo_estimation.core.recording import align_streams
from ufo_sim.core.platform import build_model, load_platform, paper_platform_path

TARGET_S = 1.0


def write_bag(path: Path, streams) -> None:
    """The streams as /ufo/module_<i>/imu (sensor_msgs/msg/Imu) in an MCAP rosbag2 directory."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    types = typestore.types
    recorder = BagRecorder(path, {stream.name: 'sensor_msgs/msg/Imu' for stream in streams})
    events = sorted((float(t), i, k) for i, stream in enumerate(streams)
                    for k, t in enumerate(stream.stamps))
    for stamp, i, k in events:
        nanoseconds = int(round(stamp * 1e9))
        sec, nanosec = nanoseconds_to_fields(nanoseconds)
        w, a = streams[i].gyro[k], streams[i].accel[k]
        msg = types['sensor_msgs/msg/Imu'](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
                frame_id=f'module_{i}'),
            orientation=types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=np.r_[-1.0, np.zeros(8)],
            angular_velocity=types['geometry_msgs/msg/Vector3'](x=w[0], y=w[1], z=w[2]),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=types['geometry_msgs/msg/Vector3'](x=a[0], y=a[1], z=a[2]),
            linear_acceleration_covariance=np.zeros(9))
        recorder.write(streams[i].name, nanoseconds,
                       typestore.serialize_cdr(msg, 'sensor_msgs/msg/Imu'))
    recorder.close()


def timed(function, runs: int):
    """(median, min, max) wall seconds of ``runs`` calls."""
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), min(times), max(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--runs', type=int, default=7)
    parser.add_argument('--seconds', type=float, default=90.0)
    args = parser.parse_args()
    modules_file = Path(get_package_share_directory('ufo_bringup')) / 'config' / \
        'modules_paper.yaml'
    modules = load_modules(modules_file)
    model = build_model(load_platform(paper_platform_path('C')), modules)
    print(f'recording {args.seconds:.0f} s of hand motion of platform C (9 IMUs) in the sim ...',
          flush=True)
    streams = record(model, seed=1, seconds=args.seconds)
    recording = align_streams(streams)
    sets = recording.stamps.size
    rows = []
    for label, options in (('solve_calibration, ours', CalibrationOptions()),
                           ("solve_calibration, paper's equations", CalibrationOptions.paper())):
        for threads, limit in (('one BLAS thread, as calibrate_bag', 1), ('default BLAS', None)):
            with threadpool_limits(limits=limit, user_api='blas'):
                rows.append((f'{label} ({threads})', timed(
                    lambda options=options: solve_calibration(
                        recording, modules, model.spins, options), args.runs), True))
    rows.append(('align_streams (ImuAligner)', timed(lambda: align_streams(streams), args.runs),
                 False))
    with tempfile.TemporaryDirectory() as directory:
        bag = Path(directory) / 'calibration.mcap'
        write_bag(bag, streams)
        argv = [str(bag), '--modules', str(modules_file), '--spin', ','.join(model.spins)]

        def whole_tool():
            with contextlib.redirect_stdout(io.StringIO()):
                if calibrate_bag.main(argv) != 0:
                    raise RuntimeError('calibrate_bag failed on the benchmark bag')
        rows.append(('calibrate_bag (read MCAP, align, solve, report)',
                     timed(whole_tool, max(1, args.runs // 2)), False))
    print(f'\n{sets} sets x 9 IMUs ({sum(s.stamps.size for s in streams)} samples), '
          f'{args.runs} runs each\n')
    print(f'| {"step":72s} | median (s) | min-max (s) | target |')
    print(f'| {"-" * 72} | ---------- | ----------- | ------ |')
    for label, (median, low, high), targeted in rows:
        target = f'< {TARGET_S:.0f} s' if targeted else '-'
        print(f'| {label:72s} | {median:10.3f} | {low:.3f}-{high:.3f} | {target:6s} |')


if __name__ == '__main__':
    main()
