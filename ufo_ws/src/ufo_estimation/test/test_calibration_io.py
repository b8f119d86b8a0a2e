"""Calibration file: exact round trip, no silent overwrite, atomic replacement, validation."""

import os

import numpy as np
import pytest
import yaml

from ufo_estimation.core import calibration_io
from ufo_estimation.core.calibration import CalibrationResult, configuration_matrix
from ufo_estimation.core.calibration_io import (CalibrationFileError,
                                                CalibrationFileExistsError, StoredCalibration,
                                                read_calibration, write_calibration)

from . import synthetic


@pytest.fixture(scope='module')
def result():
    """A CalibrationResult built from a random platform (no solve needed for file tests)."""
    rng = np.random.default_rng(5)
    platform = synthetic.random_platform(rng, 5)
    drag = np.array([0.016, -0.016, 0.016, -0.016, 0.016])
    inertia = np.diag([1.1e-2, 1.0e-2, 1.9e-2]) + 1e-4
    return CalibrationResult(
        positions=platform.positions, rotations=platform.rotations, mass=1.15,
        inertia=inertia,
        config_matrix=configuration_matrix(platform.positions[1:], drag, 1.15, inertia),
        drag_torque_ratios=drag, max_thrust=np.full(5, 6.5),
        excitation_rad_s=np.array([0.9, 1.1, 1.0]), position_sigma=rng.uniform(1e-4, 1e-3, 6),
        accel_biases=rng.normal(0.0, 0.2, (6, 3)), gyro_biases=rng.normal(0.0, 0.01, (6, 3)),
        accel_residual_rms=0.04, gyro_residual_rms=0.002)


def test_round_trip_is_exact(tmp_path, result):
    path = write_calibration(tmp_path / 'calibration.yaml', result,
                             metadata={'platform': 'E', 'duration_s': 90.0})
    stored = read_calibration(path)
    assert isinstance(stored, StoredCalibration)
    for name in ('positions', 'rotations', 'inertia', 'config_matrix', 'drag_torque_ratios',
                 'max_thrust', 'position_sigma', 'excitation_rad_s', 'accel_biases',
                 'gyro_biases'):
        np.testing.assert_array_equal(getattr(stored, name), getattr(result, name), name)
    assert stored.mass == result.mass
    assert stored.metadata == {'platform': 'E', 'duration_s': 90.0}
    # The documented layout: one flow mapping per module, ids in order.
    document = yaml.safe_load(path.read_text())
    assert [module['id'] for module in document['modules']] == list(range(6))
    assert '  - {id: 0, position: [' in path.read_text()
    # A stored calibration can be written again unchanged.
    again = write_calibration(tmp_path / 'again.yaml', stored, metadata=stored.metadata)
    assert again.read_text() == path.read_text()


def test_optional_keys_may_be_absent(tmp_path, result):
    path = write_calibration(tmp_path / 'calibration.yaml', result)
    document = yaml.safe_load(path.read_text())
    for key in ('position_sigma', 'excitation', 'biases'):
        del document[key]
    path.write_text(yaml.safe_dump(document))
    stored = read_calibration(path)
    assert stored.position_sigma is None and stored.accel_biases is None
    assert stored.metadata is None
    np.testing.assert_array_equal(stored.config_matrix, result.config_matrix)


def test_existing_file_is_kept_unless_forced(tmp_path, result):
    path = tmp_path / 'calibration.yaml'
    path.write_text('previous calibration\n')
    with pytest.raises(CalibrationFileExistsError, match='calibration.yaml') as refusal:
        write_calibration(path, result)
    assert refusal.value.filename == str(path)
    assert path.read_text() == 'previous calibration\n'
    write_calibration(path, result, force=True)
    np.testing.assert_array_equal(read_calibration(path).positions, result.positions)


def test_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, result, monkeypatch):
    path = tmp_path / 'calibration.yaml'
    path.write_text('previous calibration\n')
    moves = []

    def failing_replace(source, destination):
        moves.append((os.path.dirname(source), os.fspath(destination)))
        raise OSError('disk full')

    monkeypatch.setattr(calibration_io.os, 'replace', failing_replace)
    with pytest.raises(OSError, match='disk full'):
        write_calibration(path, result, force=True)
    assert moves == [(str(tmp_path), str(path))]
    assert path.read_text() == 'previous calibration\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['calibration.yaml']


def test_unserialisable_metadata_writes_nothing(tmp_path, result):
    with pytest.raises(CalibrationFileError, match='metadata'):
        write_calibration(tmp_path / 'calibration.yaml', result, metadata={'when': object()})
    assert list(tmp_path.iterdir()) == []


def corrupt(document, change):
    changed = yaml.safe_load(yaml.safe_dump(document))
    change(changed)
    return changed


@pytest.mark.parametrize('change, key', [
    (lambda d: d.pop('mass'), 'mass: missing'),
    (lambda d: d.update(mas=1.0), 'mas: unknown key'),
    (lambda d: d.update(mass=-1.0), 'mass: must be positive'),
    (lambda d: d['modules'][2].update(rotation=[[1, 0, 0], [0, 1, 0], [0, 0, -1]]),
     r'modules\[2\].rotation: not a rotation'),
    (lambda d: d['modules'][3].update(position=[0.1, 0.2]), r'modules\[3\].position: expected'),
    (lambda d: d['modules'][1].update(id=4), r'modules\[1\].id'),
    (lambda d: d['inertia'][1].__setitem__(1, float('nan')), 'inertia: non-finite'),
    (lambda d: d['config_matrix'].pop(), 'config_matrix: expected shape'),
    (lambda d: d['drag_torque_ratio'].pop(), 'drag_torque_ratio: expected shape'),
    (lambda d: d['biases'].pop('gyro'), 'biases: expected'),
    (lambda d: d['biases']['accel'].pop(), 'biases.accel: expected shape'),
    (lambda d: d.update(modules=d['modules'][:4]), 'modules: expected a list'),
])
def test_malformed_files_are_refused_naming_the_key(tmp_path, result, change, key):
    path = write_calibration(tmp_path / 'calibration.yaml', result)
    path.write_text(yaml.safe_dump(corrupt(yaml.safe_load(path.read_text()), change)))
    with pytest.raises(CalibrationFileError, match=key):
        read_calibration(path)


def test_unreadable_or_invalid_yaml_is_reported_with_the_path(tmp_path):
    with pytest.raises(CalibrationFileError, match='cannot read'):
        read_calibration(tmp_path / 'missing.yaml')
    broken = tmp_path / 'broken.yaml'
    broken.write_text('modules: [\n')
    with pytest.raises(CalibrationFileError, match='broken.yaml: not valid YAML'):
        read_calibration(broken)


def test_results_hold_read_only_copies_of_their_arrays(tmp_path, result):
    positions = np.array(result.positions)
    copy = CalibrationResult(**{**vars(result), 'positions': positions})
    positions[0, 0] += 1.0
    np.testing.assert_array_equal(copy.positions, result.positions)
    stored = read_calibration(write_calibration(tmp_path / 'calibration.yaml', result))
    for array in (copy.positions, stored.rotations):
        with pytest.raises(ValueError):
            array[0, 0] = 0.5
