"""The demo refuses bad input with one line naming the problem, no traceback, nothing written."""

import subprocess
from pathlib import Path

import pytest
import yaml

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
