"""Random platforms: valid, irregular, reproducible, and bad arguments named."""

from pathlib import Path

import numpy as np
import pytest
import yaml
from ufo_common.core.modules import load_modules

from ufo_sim.core.platform import build_model, load_platform
from ufo_sim.core.random_platform import ROTOR_CLEARANCE_M, RandomPlatformError, random_platform
from ufo_sim.experiments import Job, fly
from ufo_sim.random_platform import main

MODULES = load_modules(Path(__file__).resolve().parents[2] / 'ufo_bringup' / 'config'
                       / 'modules_paper.yaml')


@pytest.mark.parametrize('num_modules', [4, 5, 6, 7, 8, 10, 12])
def test_every_draw_builds_a_model_that_hovers(num_modules):
    for seed in range(4):
        platform = random_platform(np.random.default_rng(seed), num_modules, MODULES)
        model = build_model(load_platform(platform), MODULES)    # raises if it cannot hover
        assert model.config_matrix.shape == (4, num_modules)
        spins = [m['spin'] for m in platform['propelling_modules']]
        assert abs(spins.count('cw') - spins.count('ccw')) <= 1
        rotors = np.array([m['position'][:2] for m in platform['propelling_modules']])
        gaps = np.linalg.norm(rotors[:, None] - rotors[None], axis=2)
        assert gaps[~np.eye(num_modules, dtype=bool)].min() >= ROTOR_CLEARANCE_M


def test_platforms_are_irregular():
    heights, cm_offsets = [], []
    for seed in range(10):
        platform = random_platform(np.random.default_rng(seed), 6, MODULES)
        z = [m['position'][2] for m in platform['propelling_modules']]
        heights.append(max(z) - min(z))
        model = build_model(load_platform(platform), MODULES)
        cm_offsets.append(np.linalg.norm(model.gc_from_cm[:2]))
    assert np.median(heights) > 0.02          # modules at different heights
    assert np.median(cm_offsets) > 0.005      # CM away from the geometric centre


def test_same_seed_same_platform_and_bad_counts_are_named():
    first = random_platform(np.random.default_rng(3), 5, MODULES)
    assert random_platform(np.random.default_rng(3), 5, MODULES) == first
    assert random_platform(np.random.default_rng(4), 5, MODULES) != first
    for bad in (3, 13, 4.5, True):
        with pytest.raises(RandomPlatformError, match='num_modules'):
            random_platform(np.random.default_rng(0), bad, MODULES)


def test_cli_writes_a_loadable_file_and_never_overwrites(tmp_path, capsys):
    out = tmp_path / 'p.yaml'
    assert main(['--seed', '7', '--modules', '6', '--output', str(out)]) == 0
    platform = load_platform(yaml.safe_load(out.read_text()))
    assert platform.num_rotors == 6
    before = out.read_text()
    assert main(['--seed', '8', '--modules', '6', '--output', str(out)]) == 2
    assert 'exists' in capsys.readouterr().err and out.read_text() == before
    assert main(['--seed', '8', '--modules', '13']) == 2
    assert 'num_modules' in capsys.readouterr().err


@pytest.mark.parametrize('seed', ['-1', 'x'])
def test_cli_refuses_a_seed_numpy_cannot_take_in_one_line(capsys, seed):
    with pytest.raises(SystemExit) as exit_:
        main([f'--seed={seed}', '--modules', '4'])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f'random_platform: argument --seed: expected an integer >= 0, got '
        f'{int(seed) if seed != "x" else repr(seed)}']


def test_cli_names_an_output_it_cannot_write_and_leaves_nothing(tmp_path, capsys):
    a_file = tmp_path / 'a_file'
    a_file.write_text('')
    out = a_file / 'p.yaml'
    assert main(['--seed', '7', '--modules', '4', '--output', str(out)]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f'random_platform: --output {out}: cannot write it: Not a directory']
    assert main(['--seed', '7', '--modules', '4', '--output', str(tmp_path), '--force']) == 2
    assert 'is a directory' in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ['a_file']


def test_a_heavy_lopsided_platform_keeps_flying_when_its_rotors_saturate():
    """Random platform 46 (5 modules, 2.0 kg for a 1.15 kg guess, 2 of its rotors spinning one
    way): the weight search drives a rotor to full thrust and the yaw the vehicle needs is not
    there. The allocation gives way yaw first, then the collective, roll and pitch last, and the
    attitude integral keeps running while its rows are met: it climbs and hovers (yawing); with
    a least squares that traded the collective for the yaw it tipped over 7 s after the
    take-off command. Hardware profile, a short calibration (closed loop, ~30 s of wall time)."""
    result = fly(Job('random', None, 46, calibration_s=10.0, flight_s=20.0, num_modules=5))
    assert result['crashed'] is False, result['crash_reason']
