"""calibrate_bag on real rosbag2 recordings (MCAP and sqlite3) written with rosbags' Writer."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from ufo_estimation import calibrate_bag
from ufo_estimation.core.calibration_io import read_calibration

from . import imu_bags, synthetic

REPO = Path(__file__).resolve().parents[4]
MODULES_FILE = Path(__file__).resolve().parents[2] / 'ufo_bringup' / 'config' / 'modules_paper.yaml'
SPIN_5 = 'cw,ccw,cw,ccw,cw'
# What MPU9250-class modules on real mounts do: accel biases up to 0.5 m/s^2, gyro biases of
# 1 deg/s, 1.5 % scale factors, MPU9250 white noise, read delays up to 5 ms.
HARDWARE_ERRORS = synthetic.ImuErrors(
    gyro_noise_std=synthetic.MPU9250_GYRO_NOISE_STD,
    accel_noise_std=synthetic.MPU9250_ACCEL_NOISE_STD,
    gyro_bias=np.deg2rad(1.0), accel_bias=0.4, scale_factor=0.015, max_delay_s=0.005)


def position_rmse(estimate, truth):
    return float(np.sqrt((np.linalg.norm(estimate - truth, axis=1) ** 2).mean()))


@pytest.fixture(scope='module')
def platform():
    return synthetic.random_platform(np.random.default_rng(21), num_propelling=5)


@pytest.fixture(scope='module')
def streams(platform):
    """Six module streams with hardware errors, sampled at different phases per module (up to
    +-4 ms), stamped from 1000 s as a wall clock would."""
    recording = synthetic.simulate_recording(platform, np.random.default_rng(22),
                                             duration_s=30.0, errors=HARDWARE_ERRORS)
    phases = np.random.default_rng(23).uniform(-0.004, 0.004, 6)
    return imu_bags.recording_streams(recording, 1000.0 + phases)


@pytest.fixture(scope='module')
def mcap_bag(tmp_path_factory, streams):
    return imu_bags.write_imu_bag(tmp_path_factory.mktemp('bags') / 'calibration.mcap', streams)


def run_tool(capsys, *argv):
    code = calibrate_bag.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_mcap_recording_gives_positions_to_millimetres_and_writes_every_required_key(
        capsys, tmp_path, platform, mcap_bag):
    output, plot = tmp_path / 'out.yaml', tmp_path / 'geometry.png'
    code, out, err = run_tool(capsys, mcap_bag, '--modules', MODULES_FILE, '--spin', SPIN_5,
                              '--output', output, '--plot', plot)
    assert code == 0, err
    stored = read_calibration(output)
    rmse = position_rmse(stored.positions, platform.positions)
    print(f'position RMSE from the MCAP bag: {1e3 * rmse:.2f} mm')
    assert rmse < 0.003
    cosine = (np.trace(np.swapaxes(stored.rotations, 1, 2) @ platform.rotations,
                       axis1=1, axis2=2) - 1.0) / 2.0
    assert np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))).max() < 0.2
    assert stored.config_matrix.shape == (4, 5)
    assert stored.metadata['spin'] == SPIN_5.split(',')
    assert max(stored.metadata['fit_ratios']) < 2.0 and not stored.metadata['poor_fit_accepted']
    for text in ('excitation', 'A-hat', '1-sigma', '(mcap)'):
        assert text in out
    assert plot.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_sqlite3_recording_gives_the_same_calibration_as_mcap(capsys, tmp_path, streams,
                                                               mcap_bag):
    sqlite_bag = imu_bags.write_imu_bag(tmp_path / 'calibration.db3', streams, 'sqlite3')
    outputs = []
    for bag, name in ((mcap_bag, 'mcap.yaml'), (sqlite_bag, 'sqlite.yaml')):
        code, out, err = run_tool(capsys, bag, '--modules', MODULES_FILE, '--spin', SPIN_5,
                                  '--output', tmp_path / name)
        assert code == 0, err
        outputs.append(read_calibration(tmp_path / name))
    assert '(sqlite3)' in out
    np.testing.assert_array_equal(outputs[0].positions, outputs[1].positions)
    np.testing.assert_array_equal(outputs[0].config_matrix, outputs[1].config_matrix)


def test_paper_equations_are_worse_on_the_same_recording_and_their_poor_fit_is_said(
        capsys, tmp_path, platform, mcap_bag):
    # The paper's model has no accelerometer biases: on these IMUs it does not fit, which the
    # fit check refuses by default and --accept-poor-fit lets through with a warning.
    code, out, err = run_tool(capsys, mcap_bag, '--modules', MODULES_FILE, '--spin', SPIN_5,
                              '--output', tmp_path / 'refused.yaml', '--paper')
    assert code == 2 and out == '' and not (tmp_path / 'refused.yaml').exists()
    assert 'poor fit: module' in err and '--accept-poor-fit' in err
    assert len(err.strip().splitlines()) == 1
    errors = {}
    for flag, name in (((), 'ours'), (('--paper', '--accept-poor-fit'), 'paper')):
        code, out, err = run_tool(capsys, mcap_bag, '--modules', MODULES_FILE, '--spin', SPIN_5,
                                  '--output', tmp_path / f'{name}.yaml', *flag)
        assert code == 0, err
        assert ('WARNING' in err and 'poor fit' in err) == (name == 'paper'), err
        assert 'accel residual' in out and 'x its noise floor' in out
        errors[name] = position_rmse(read_calibration(tmp_path / f'{name}.yaml').positions,
                                     platform.positions)
    assert errors['paper'] > 5.0 * errors['ours']


def test_existing_output_is_kept_without_force_and_replaced_with_it(capsys, tmp_path, mcap_bag):
    output = tmp_path / 'out.yaml'
    output.write_text('mine\n')
    code, out, err = run_tool(capsys, mcap_bag, '--modules', MODULES_FILE, '--spin', SPIN_5,
                              '--output', output)
    assert code == 2 and output.read_text() == 'mine\n'
    assert 'exists' in err and '--force' in err and len(err.strip().splitlines()) == 1
    code, _, err = run_tool(capsys, mcap_bag, '--modules', MODULES_FILE, '--spin', SPIN_5,
                            '--output', output, '--force')
    assert code == 0, err
    assert read_calibration(output).config_matrix.shape == (4, 5)


def test_console_script_through_scripts_run(tmp_path, mcap_bag):
    output = tmp_path / 'out.yaml'
    env = {**os.environ, 'PYTHONUNBUFFERED': '1'}
    completed = subprocess.run(
        [str(REPO / 'scripts' / 'run'), 'ufo_estimation', 'calibrate_bag', str(mcap_bag),
         '--modules', str(MODULES_FILE), '--spin', SPIN_5, '--output', str(output)],
        capture_output=True, text=True, timeout=120, env=env, cwd=REPO)
    assert completed.returncode == 0, completed.stderr
    assert 'A-hat' in completed.stdout and output.is_file()
    bad = subprocess.run(
        [str(REPO / 'scripts' / 'run'), 'ufo_estimation', 'calibrate_bag', str(tmp_path),
         '--modules', str(MODULES_FILE)], capture_output=True, text=True, timeout=120, env=env,
        cwd=REPO)
    assert bad.returncode == 2
    assert 'Traceback' not in bad.stderr and 'no metadata.yaml' in bad.stderr


def _edited(streams, module, row, column, value, key=2):
    """A copy of the streams with one value replaced: key 0 = stamps, 1 = gyro, 2 = accel."""
    copy = [[np.array(part, dtype=float) for part in stream] for stream in streams]
    target = copy[module][key]
    if key == 0:
        target[row] = value
    else:
        target[row, column] = value
    return copy


def _bad_inputs(tmp_path: Path, streams):
    """Bags of the first 4 s of ``streams`` (each is refused before the solve), and one
    recording turned about z only.

    (name, bag path, options, words the one-line message must contain); options are
    --modules and --spin values replacing the defaults (spin None: no --spin)."""
    streams = [tuple(part[:400] for part in stream) for stream in streams]
    cases = []
    empty = tmp_path / 'empty'
    empty.mkdir()
    cases.append(('empty directory', empty, {}, ('empty directory',)))
    not_a_bag = tmp_path / 'not_a_bag'
    not_a_bag.mkdir()
    (not_a_bag / 'notes.txt').write_text('hello\n')
    cases.append(('not a bag', not_a_bag, {}, ('no metadata.yaml',)))
    cases.append(('missing path', tmp_path / 'nowhere', {}, ('no such bag directory',)))
    a_file = tmp_path / 'file.mcap'
    a_file.write_bytes(b'\x89MCAP0\r\n')
    cases.append(('a file', a_file, {}, ('not a directory',)))
    gap = imu_bags.write_imu_bag(tmp_path / 'missing_topic', streams[:3] + streams[4:],
                                 module_ids=[0, 1, 2, 4, 5])
    cases.append(('missing module topic', gap, {}, ('/ufo/module_3/imu', 'missing')))
    silent = imu_bags.write_imu_bag(tmp_path / 'silent', streams[:5], silent_ids=[5])
    cases.append(('silent module topic', silent, {}, ('/ufo/module_5/imu', 'no messages')))
    quiet = [tuple(part[:100] for part in stream) if k == 3 else stream
             for k, stream in enumerate(streams)]
    fell_silent = imu_bags.write_imu_bag(tmp_path / 'fell_silent', quiet)
    cases.append(('module falls silent', fell_silent, {}, ('/ufo/module_3/imu', 'fell silent')))
    four = imu_bags.write_imu_bag(tmp_path / 'four', streams[:4])
    cases.append(('fewer than five IMUs', four, {}, ('4 module IMUs', 'at least 5')))
    nan = imu_bags.write_imu_bag(tmp_path / 'nan', _edited(streams, 2, 300, 1, np.nan))
    cases.append(('non-finite sample', nan, {}, ('/ufo/module_2/imu', 'non-finite',
                                                  'sample 300')))
    stamps = streams[4][0]
    backwards = imu_bags.write_imu_bag(tmp_path / 'backwards', _edited(
        streams, 4, 200, None, stamps[180], key=0))
    cases.append(('stamps backwards', backwards, {}, ('/ufo/module_4/imu', 'backwards')))
    unclosed = imu_bags.write_imu_bag(tmp_path / 'unclosed', streams)
    (unclosed / 'metadata.yaml').unlink()
    cases.append(('truncated: not closed', unclosed, {}, ('no metadata.yaml', 'truncated')))
    cut = imu_bags.write_imu_bag(tmp_path / 'cut', streams)
    storage = next(cut.glob('*.mcap'))
    storage.write_bytes(storage.read_bytes()[:storage.stat().st_size // 2])
    cases.append(('truncated: cut file', cut, {}, ('truncated',)))
    good = imu_bags.write_imu_bag(tmp_path / 'good', streams)
    cases.append(('spin list of the wrong length', good, {'spin': 'cw,ccw,cw,ccw'},
                  ('4 entries', 'N = 5')))
    spinless = tmp_path / 'spinless.yaml'
    spinless.write_text(MODULES_FILE.read_text())
    cases.append(('no spin anywhere', good, {'modules': spinless, 'spin': None},
                  ('no spin list',)))
    with_spin = tmp_path / 'with_spin.yaml'
    with_spin.write_text(MODULES_FILE.read_text() + 'spin: [cw, ccw, cw, ccw, cw, ccw]\n')
    cases.append(("MODULES.yaml spin does not match N", good, {'modules': with_spin, 'spin': None},
                  ('6 entries', 'N = 5')))
    rng = np.random.default_rng(5)
    yaw_only = synthetic.simulate_recording(
        synthetic.random_platform(rng, num_propelling=4), rng, duration_s=30.0,
        rate_rms_rad_s=(0.05, 0.05, 1.0))
    flat = imu_bags.write_imu_bag(tmp_path / 'yaw_only', imu_bags.recording_streams(yaw_only))
    cases.append(('too little rotation', flat, {'spin': 'cw,ccw,cw,ccw'},
                  ('insufficient rotation', 'x/y axis')))
    return cases


def test_every_bad_input_is_one_line_exit_2_and_writes_nothing(capsys, tmp_path, streams):
    outputs = tmp_path / 'outputs'
    outputs.mkdir()
    messages = []
    for name, bag, options, words in _bad_inputs(tmp_path, streams):
        options = {'modules': MODULES_FILE, 'spin': SPIN_5, **options}
        arguments = ['--modules', options['modules'], '--output', outputs / 'out.yaml',
                     '--plot', outputs / 'out.png']
        if options['spin'] is not None:
            arguments += ['--spin', options['spin']]
        code, out, err = run_tool(capsys, bag, *arguments)
        assert code == 2, f'{name}: exit {code}, stderr {err!r}'
        lines = err.strip().splitlines()
        assert len(lines) == 1, f'{name}: {err!r}'
        assert 'Traceback' not in err
        for word in words:
            assert word in lines[0], f'{name}: {word!r} not in {lines[0]!r}'
        assert out == ''
        assert list(outputs.iterdir()) == [], f'{name}: wrote {list(outputs.iterdir())}'
        messages.append(f'{name}: {lines[0]}')
    with capsys.disabled():
        print('\n' + '\n'.join(messages))


def test_module_entry_point_runs_as_python_module(tmp_path):
    completed = subprocess.run([sys.executable, '-m', 'ufo_estimation.calibrate_bag', '--help'],
                               capture_output=True, text=True, timeout=60)
    assert completed.returncode == 0 and '--modules' in completed.stdout


@pytest.mark.parametrize('frame_id', ['', 'm', 'module_1', 'module_10', 'a_longer_frame_id'])
@pytest.mark.parametrize('little_endian', [True, False])
def test_imu_cdr_reader_matches_the_typestore(frame_id, little_endian):
    from rosbags.typesys import Stores, get_typestore
    typestore = get_typestore(Stores.ROS2_JAZZY)
    types = typestore.types
    msg = types['sensor_msgs/msg/Imu'](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=1765, nanosec=123456789),
            frame_id=frame_id),
        orientation=types['geometry_msgs/msg/Quaternion'](x=0.1, y=0.2, z=0.3, w=0.9),
        orientation_covariance=np.arange(9.0),
        angular_velocity=types['geometry_msgs/msg/Vector3'](x=1.5, y=-2.25, z=3.125),
        angular_velocity_covariance=np.arange(9.0) + 10.0,
        linear_acceleration=types['geometry_msgs/msg/Vector3'](x=-0.5, y=0.75, z=9.81),
        linear_acceleration_covariance=np.arange(9.0) + 20.0)
    raw = bytes(typestore.serialize_cdr(msg, 'sensor_msgs/msg/Imu', little_endian=little_endian))
    stamp, gyro, accel = calibrate_bag.imu_sample(raw, typestore)
    assert stamp == pytest.approx(1765.123456789, abs=1e-9)
    assert tuple(gyro) == (1.5, -2.25, 3.125) and tuple(accel) == (-0.5, 0.75, 9.81)


def _single_line_refusal(capsys, bag, outputs, *extra):
    """Run the tool on ``bag`` with --output and --plot in ``outputs``: (exit code, the one
    stderr line); asserts nothing was written and no traceback."""
    code, out, err = run_tool(capsys, bag, '--modules', MODULES_FILE, '--spin', SPIN_5,
                              '--output', outputs / 'out.yaml', '--plot', outputs / 'out.png',
                              *extra)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in err, err
    assert out == '' and list(outputs.iterdir()) == []
    return code, lines[0]


def test_a_bag_with_flipped_bytes_is_one_line_naming_the_file_or_the_topic(capsys, tmp_path,
                                                                          streams):
    # Flipped bytes inside a message's CDR (the frame_id length: the message no longer has an
    # Imu's size) and in the MCAP file's header records (the reader cannot parse it).
    short = [tuple(part[:400] for part in stream) for stream in streams]
    outputs = tmp_path / 'outputs'
    outputs.mkdir()
    in_message = imu_bags.write_imu_bag(tmp_path / 'in_message', short)
    storage = next(in_message.glob('*.mcap'))
    data = bytearray(storage.read_bytes())
    frame_id = data.find(b'module_3\x00')
    assert frame_id > 0
    data[frame_id - 4:frame_id] = bytes(b ^ 0xFF for b in data[frame_id - 4:frame_id])
    storage.write_bytes(bytes(data))
    code, message_line = _single_line_refusal(capsys, in_message, outputs)
    assert code == 2
    assert str(in_message) in message_line, message_line
    assert '/ufo/module_3/imu message 0' in message_line, message_line
    in_header = imu_bags.write_imu_bag(tmp_path / 'in_header', short)
    storage = next(in_header.glob('*.mcap'))
    data = bytearray(storage.read_bytes())
    data[8:40] = bytes(b ^ 0xFF for b in data[8:40])
    storage.write_bytes(bytes(data))
    code, line = _single_line_refusal(capsys, in_header, outputs)
    assert code == 2 and str(in_header) in line, line
    with capsys.disabled():
        print(f'\nflipped bytes in a message: {message_line}\nin the header: {line}')


def test_an_imu_topic_carrying_another_types_bytes_is_named(capsys, tmp_path, streams):
    short = [tuple(part[:400] for part in stream) for stream in streams]
    good = imu_bags.write_imu_bag(tmp_path / 'good', short)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    types = typestore.types
    mixed = tmp_path / 'mixed'
    # The same bag, but module 4's Imu connection carries geometry_msgs/Vector3Stamped bytes.
    with Writer(mixed, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {}
        with Reader(good) as reader:
            for connection in reader.connections:
                connections[connection.topic] = writer.add_connection(
                    connection.topic, connection.msgtype, typestore=typestore)
            for connection, timestamp, raw in reader.messages():
                if connection.topic == '/ufo/module_4/imu':
                    raw = typestore.serialize_cdr(types['geometry_msgs/msg/Vector3Stamped'](
                        header=types['std_msgs/msg/Header'](
                            stamp=types['builtin_interfaces/msg/Time'](sec=1, nanosec=0),
                            frame_id='module_4'),
                        vector=types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=9.81)),
                        'geometry_msgs/msg/Vector3Stamped')
                writer.write(connections[connection.topic], timestamp, raw)
    outputs = tmp_path / 'outputs'
    outputs.mkdir()
    code, line = _single_line_refusal(capsys, mixed, outputs)
    assert code == 2
    assert '/ufo/module_4/imu message 0' in line and 'sensor_msgs/msg/Imu' in line, line
    with capsys.disabled():
        print(f'\nanother type on an Imu topic: {line}')


def test_a_dead_module_in_a_bag_is_refused_naming_it(capsys, tmp_path, streams):
    dead = [(stamps, np.zeros_like(gyro), np.zeros_like(accel)) if k == 2 else
            (stamps, gyro, accel) for k, (stamps, gyro, accel) in enumerate(streams)]
    bag = imu_bags.write_imu_bag(tmp_path / 'dead', [tuple(part[:1000] for part in stream)
                                                      for stream in dead])
    outputs = tmp_path / 'outputs'
    outputs.mkdir()
    code, line = _single_line_refusal(capsys, bag, outputs)
    assert code == 2 and 'module 2: gyro and accelerometer read exactly zero' in line, line


def test_a_recording_the_model_does_not_fit_is_refused_unless_accepted_loudly(
        capsys, tmp_path, platform):
    recording = synthetic.simulate_recording(platform, np.random.default_rng(24),
                                             duration_s=15.0, errors=HARDWARE_ERRORS,
                                             lever_arm_in_body_frame=True)
    bag = imu_bags.write_imu_bag(tmp_path / 'lever_arm', imu_bags.recording_streams(recording))
    outputs = tmp_path / 'outputs'
    outputs.mkdir()
    code, line = _single_line_refusal(capsys, bag, outputs)
    assert code == 2 and 'poor fit: module' in line and 'x its noise floor' in line, line
    assert '--accept-poor-fit' in line
    code, out, err = run_tool(capsys, bag, '--modules', MODULES_FILE, '--spin', SPIN_5,
                              '--output', outputs / 'out.yaml', '--accept-poor-fit')
    assert code == 0 and read_calibration(outputs / 'out.yaml').metadata['poor_fit_accepted']
    assert err.startswith('calibrate_bag: WARNING: poor fit: module'), err
    with capsys.disabled():
        print(f'\nlever arm in the wrong frame: {line}')
