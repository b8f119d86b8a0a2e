"""The demo refuses bad input with one line naming the problem, no traceback, nothing written,
and stops with all its nodes on SIGTERM as on Ctrl-C."""

import json
import os
import signal
import subprocess
from pathlib import Path

import pytest
import yaml
from ufo_sim.demo import _parse_args, _write_json

ROOT = Path(__file__).resolve().parents[1]
PLATFORM_A = ROOT / 'ufo_ws' / 'src' / 'ufo_sim' / 'platforms' / 'A.yaml'


def run_demo(*args):
    return subprocess.run([str(ROOT / 'scripts' / 'run'), 'ufo_sim', 'demo', *args],
                          capture_output=True, text=True, timeout=120)


def broken_platform(tmp_path, edit):
    data = yaml.safe_load(PLATFORM_A.read_text())
    edit(data)
    path = tmp_path / 'broken.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('edit, expected', [
    (lambda d: d.pop('payload'), 'payload'),
    (lambda d: d['propelling_modules'].pop(), '4'),
    (lambda d: d['propelling_modules'][1].pop('spin'), 'propelling_modules[1].spin'),
    (lambda d: [m.__setitem__('position', [0.19 * (k - 1.5), 0.0, 0.0])
                for k, m in enumerate(d['propelling_modules'])], 'torque'),
], ids=['missing payload', 'three modules', 'missing spin', 'collinear rotors'])
def test_a_bad_platform_file_is_refused_in_one_line(tmp_path, edit, expected):
    out = tmp_path / 'out'
    result = run_demo('--platform', str(broken_platform(tmp_path, edit)), '--out', str(out))
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('demo: platform'), result.stderr
    assert expected in lines[0]
    assert 'Traceback' not in result.stderr + result.stdout
    assert not out.exists()


def test_an_unknown_platform_name_is_refused(tmp_path):
    result = run_demo('--platform', 'Q', '--out', str(tmp_path / 'out'))
    assert result.returncode != 0
    assert 'Q' in result.stderr and 'Traceback' not in result.stderr


def test_a_non_empty_output_directory_is_not_reused(tmp_path):
    out = tmp_path / 'out'
    out.mkdir()
    (out / 'summary.json').write_text('{}')
    result = run_demo('--out', str(out))
    assert result.returncode != 0 and 'not empty' in result.stderr
    assert (out / 'summary.json').read_text() == '{}'


def assert_refused_in_one_line(result, *expected):
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('demo: '), result.stderr
    for text in expected:
        assert text in lines[0]
    assert 'Traceback' not in result.stderr + result.stdout


@pytest.mark.parametrize('option, value', [
    ('--flight-seconds', 'nan'), ('--calibration-seconds', 'nan'), ('--seed', '-1')])
def test_a_bad_number_is_refused_before_anything_starts(tmp_path, option, value):
    out = tmp_path / 'out'
    result = run_demo(option, value, '--out', str(out))
    assert_refused_in_one_line(result, option, value)
    assert not out.exists()


@pytest.mark.parametrize('option, value, reason', [
    ('--flight-seconds', 'inf', 'finite'), ('--flight-seconds', '-30', 'must be in (15, 3600]'),
    ('--flight-seconds', '15', 'must be in (15, 3600]'),
    ('--flight-seconds', '1e9', 'must be in (15, 3600]'), ('--flight-seconds', 'long', 'seconds'),
    ('--calibration-seconds', '-inf', 'finite'), ('--calibration-seconds', '9.9', '[10, 3600]'),
    ('--calibration-seconds', '3601', '[10, 3600]'),
    ('--seed', '2147483648', '[0, 2147483647]'), ('--seed', '1.5', 'integer'),
])
def test_every_numeric_option_is_checked(capsys, option, value, reason):
    with pytest.raises(SystemExit) as exit_:
        _parse_args([f'{option}={value}'])
    assert exit_.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith((f'demo: {option}', f'demo: argument {option}')), lines
    assert reason in lines[0]


@pytest.mark.parametrize('value, reason', [
    ('1uav', 'must not have a token that starts with a number'),
    ('uav-1', 'must not contain characters other than alphanumerics'),
    ('uav1/', "must not end with a '/'"), ('fleet//uav1', "must not contain repeated '/'"),
    ('', 'empty'),
])
def test_a_bad_namespace_is_refused_in_one_line(capsys, value, reason):
    with pytest.raises(SystemExit) as exit_:
        _parse_args(['--namespace', value])
    assert exit_.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('demo: argument --namespace'), lines
    assert reason in lines[0] and repr(value) in lines[0]


def test_a_namespace_is_made_absolute_and_defaults_to_today_s():
    assert _parse_args([]).namespace == '/ufo'
    assert _parse_args(['--namespace', 'uav1']).namespace == '/uav1'
    assert _parse_args(['--namespace=/fleet/uav2']).namespace == '/fleet/uav2'


def test_the_bounds_themselves_are_accepted():
    args = _parse_args(['--flight-seconds', '3600', '--calibration-seconds', '10',
                        '--seed', '2147483647'])
    assert (args.flight_seconds, args.calibration_seconds, args.seed) == (3600.0, 10.0,
                                                                          2**31 - 1)


def test_a_summary_is_strict_json_written_whole(tmp_path):
    path = tmp_path / 'summary.json'
    _write_json(path, {'max_error_cm': float('nan'), 'hover': [1.0, float('inf')], 'n': 3})
    assert json.loads(path.read_text(), parse_constant=pytest.fail) == {
        'max_error_cm': None, 'hover': [1.0, None], 'n': 3}
    assert [p.name for p in tmp_path.iterdir()] == ['summary.json']


def test_an_output_directory_that_cannot_be_made_is_named(tmp_path):
    a_file = tmp_path / 'a_file'
    a_file.write_text('')
    for out, reason in ((a_file / 'out', 'cannot create it'), (a_file, 'not a directory')):
        result = run_demo('--out', str(out))
        assert_refused_in_one_line(result, f'--out {out}', reason)
    assert a_file.read_text() == ''


@pytest.mark.skipif(os.geteuid() == 0, reason='root writes into read-only directories')
def test_a_read_only_output_directory_is_refused(tmp_path):
    parent = tmp_path / 'read_only'
    parent.mkdir()
    parent.chmod(0o555)
    try:
        result = run_demo('--out', str(parent / 'out'))
    finally:
        parent.chmod(0o755)
    assert_refused_in_one_line(result, '--out', 'Permission denied')
    assert not (parent / 'out').exists()


def test_two_modules_at_one_place_are_refused_naming_both(tmp_path):
    def stack_module_1_on_module_0(data):        # A's spins: module 0 cw, module 1 ccw
        data['propelling_modules'][1]['position'] = data['propelling_modules'][0]['position']
    out = tmp_path / 'out'
    result = run_demo('--platform', str(broken_platform(tmp_path, stack_module_1_on_module_0)),
                      '--out', str(out))
    assert_refused_in_one_line(result, 'demo: platform', 'propelling_modules[0] and '
                               'propelling_modules[1]', '0.000 m apart')
    assert not out.exists()


def descendants(pid):
    """PIDs of every live process below ``pid`` (from /proc)."""
    children = {}
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            fields = stat.read_text().rsplit(')', 1)[1].split()
        except OSError:             # exited while listed
            continue
        if fields[0] != 'Z':
            children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def alive(pid):
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


@pytest.mark.parametrize('stop_signal', [signal.SIGTERM, signal.SIGINT])
def test_a_stop_signal_ends_the_demo_and_every_node(tmp_path, stop_signal):
    """SIGTERM (a CI cancel, `timeout`) stops the demo as Ctrl-C does: every node gone. Through
    demo.sh, whose PID becomes the demo's (exec)."""
    out = tmp_path / 'out'
    demo = subprocess.Popen(
        [str(ROOT / 'scripts' / 'demo.sh'), '--calibration-seconds', '10',
         '--flight-seconds', '60', '--out', str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    nodes = []
    try:
        for line in demo.stdout:          # printed once the sim, the last node, is up
            if line.startswith('[demo] calibrating'):
                break
        nodes = descendants(demo.pid)
        assert len(nodes) >= 6, nodes     # 2 recorders, aggregator, calibration, controller, sim
        demo.send_signal(stop_signal)
        _, stderr = demo.communicate(timeout=60)
    finally:                              # a failing run leaves nothing behind either
        if demo.poll() is None:
            os.killpg(demo.pid, signal.SIGKILL)
            demo.wait()
        left = [pid for pid in nodes if alive(pid)]
        for pid in left:
            os.kill(pid, signal.SIGKILL)
    assert left == []
    assert demo.returncode == 128 + stop_signal, stderr   # exited by itself, not killed
    assert 'Traceback' not in stderr
    assert sorted(p.name for p in (out / 'logs').iterdir()) == [
        'calibration.log', 'calibration_recorder.log', 'controller.log', 'imu_aggregator.log',
        'recorder.log', 'sim.log']


@pytest.mark.parametrize('args, reason', [
    (['--algorithm', 'pid'], "invalid choice: 'pid'"),
    (['--a-hat-error', '0.95'], '--a-hat-error: must be in [0, 0.9], got 0.95'),
    (['--a-hat-error=-0.1'], '--a-hat-error: must be in [0, 0.9], got -0.1'),
    (['--a-hat-error', 'nan'], 'expected a finite number'),
    (['--payload-guess-error=-1'], '--payload-guess-error: must be in (-1, 10), got -1'),
    (['--payload-guess-error', '10'], '--payload-guess-error: must be in (-1, 10), got 10'),
    (['--payload-guess-error', 'low'], "expected a number, got 'low'"),
], ids=['algorithm', 'a-hat high', 'a-hat negative', 'a-hat nan', 'guess -1', 'guess 10',
        'guess text'])
def test_bad_algorithm_and_model_error_flags_are_refused_in_one_line(capsys, args, reason):
    with pytest.raises(SystemExit) as exit_:
        _parse_args(args)
    assert exit_.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('demo: '), lines
    assert reason in lines[0], lines


def test_the_flags_become_the_nodes_parameters():
    """--algorithm and the model errors as the controller's and the calibration node's -p
    arguments: nothing by default; ROS's reading of them gives the closed loop's config."""
    from ufo_control.core.flight import FlightConfig
    from ufo_common.core.yaml_files import load_node_parameters
    from ufo_estimation.core.calibration import CalibrationOptions
    from ufo_sim.core.variants import algorithm_settings
    from ufo_sim.demo import variant_parameters
    assert _parse_args([]).algorithm == 'ufo'
    assert variant_parameters('ufo', 0.0, 0.0, 5, helix=False) == ([], [])
    controller, calibration = variant_parameters('se3', 0.2, -0.4, 5, helix=False)
    assert controller == ['-p', 'algorithm:=se3']
    assert calibration == ['-p', 'a_hat_error:=0.2', '-p', 'a_hat_error_seed:=5',
                           '-p', 'payload_guess_error:=-0.4']
    config = ROOT / 'ufo_ws' / 'src' / 'ufo_bringup' / 'config'
    for helix in (False, True):
        shipped = load_node_parameters(config / 'controller.yaml', 'controller')
        if helix:
            shipped.update(load_node_parameters(config / 'controller_trajectory.yaml',
                                                'controller'))
        controller, calibration = variant_parameters('paper', 0.0, 0.0, 5, helix=helix)
        assert calibration == ['-p', 'estimate_biases:=false', '-p', 'accept_poor_fit:=true']
        # -p NAME:=VALUE values are YAML, as ROS reads them
        given = {name: yaml.safe_load(text)
                 for name, text in (arg.split(':=') for arg in controller[1::2])}
        assert given['allocation'] == 'clip' and given['position_source'] == 'mocap'
        assert FlightConfig.from_parameters({**shipped, **given}) == algorithm_settings(
            'paper', FlightConfig.from_parameters(shipped), CalibrationOptions()).flight_config
