"""The calibration file: what solve_calibration estimated, as YAML the controller can load.

Layout (SI units; body axes = module 0's IMU frame; positions relative to the GC of the IMUs):

    modules:       # id 0 = control module, 1..N = propelling modules
      - {id: 0, position: [x, y, z], rotation: [[...], [...], [...]]}   # rotation: module -> body
    mass: 0.97                            # kg
    inertia: [[...], [...], [...]]        # kg m^2 about the CM
    config_matrix: [[...], ...]           # 4 x N
    drag_torque_ratio: [...]              # m, signed by spin
    max_thrust: [...]                     # N

optionally followed by position_sigma (M,) m, excitation (3,) rad/s, biases {accel: (M, 3) m/s^2,
gyro: (M, 3) rad/s} and metadata (a mapping of plain values).
"""

import errno
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Optional, Union

import numpy as np
import yaml

from ufo_common.core.arrays import checked_array, freeze_array_fields
from ufo_common.core.yaml_files import load_yaml

from .calibration import MIN_IMUS

REQUIRED_KEYS = ('modules', 'mass', 'inertia', 'config_matrix', 'drag_torque_ratio', 'max_thrust')
OPTIONAL_KEYS = ('position_sigma', 'excitation', 'biases', 'metadata')
ROTATION_TOLERANCE = 1e-6
KEY_COMMENTS = {'mass': 'kg', 'inertia': 'kg m^2 about the CM, body axes',
                'config_matrix': '4 x N', 'drag_torque_ratio': 'm, signed by spin',
                'max_thrust': 'N', 'position_sigma': 'm, predicted 1-sigma per module',
                'excitation': 'rad/s, RMS body rate about x, y, z'}


class CalibrationFileError(ValueError):
    """A calibration file or the data to write is malformed; the message names the key."""


class CalibrationFileExistsError(FileExistsError):
    """The calibration file exists and ``force`` was not given; ``filename`` is its path."""


@dataclass(frozen=True, eq=False)
class StoredCalibration:
    """A calibration read back from its file; fields as in CalibrationResult (read-only arrays).

    positions (M, 3) m, rotations (M, 3, 3) module -> body, mass kg, inertia (3, 3) kg m^2,
    config_matrix (4, N), drag_torque_ratios (N,) m, max_thrust (N,) N; optional (None when the
    file lacks them): position_sigma (M,) m, excitation_rad_s (3,) rad/s, accel_biases (M, 3)
    m/s^2, gyro_biases (M, 3) rad/s, metadata (dict).
    """
    positions: np.ndarray
    rotations: np.ndarray
    mass: float
    inertia: np.ndarray
    config_matrix: np.ndarray
    drag_torque_ratios: np.ndarray
    max_thrust: np.ndarray
    position_sigma: Optional[np.ndarray] = None
    excitation_rad_s: Optional[np.ndarray] = None
    accel_biases: Optional[np.ndarray] = None
    gyro_biases: Optional[np.ndarray] = None
    metadata: Optional[dict] = None

    def __post_init__(self):
        freeze_array_fields(self)


def _array(value, key: str, shape: tuple) -> np.ndarray:
    array = checked_array(value, key, shape, CalibrationFileError, finite=False)
    # Its own wording, 'KEY: non-finite value' (test_calibration_io checks it), not the shared one.
    if not np.isfinite(array).all():
        raise CalibrationFileError(f'{key}: non-finite value')
    return array


def _rotation(value, key: str) -> np.ndarray:
    rotation = _array(value, key, (3, 3))
    if (not np.allclose(rotation.T @ rotation, np.eye(3), atol=ROTATION_TOLERANCE)
            or np.linalg.det(rotation) < 0.0):
        raise CalibrationFileError(f'{key}: not a rotation matrix (orthonormal, det +1)')
    return rotation


def _parse(document) -> StoredCalibration:
    """Validate a loaded calibration mapping; CalibrationFileError names the offending key."""
    if not isinstance(document, Mapping):
        raise CalibrationFileError('expected a mapping at the top level')
    unknown = sorted(set(document) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS), key=str)
    if unknown:
        raise CalibrationFileError(f'{unknown[0]}: unknown key')
    for key in REQUIRED_KEYS:
        if key not in document:
            raise CalibrationFileError(f'{key}: missing')
    modules = document['modules']
    if not isinstance(modules, list) or len(modules) < MIN_IMUS:
        raise CalibrationFileError(f'modules: expected a list of at least {MIN_IMUS} modules')
    positions, rotations = [], []
    for index, module in enumerate(modules):
        where = f'modules[{index}]'
        if not isinstance(module, Mapping):
            raise CalibrationFileError(f'{where}: expected a mapping with id, position, rotation')
        if module.get('id') != index:
            raise CalibrationFileError(f'{where}.id: expected {index}, got {module.get("id")!r}')
        for key in ('position', 'rotation'):
            if key not in module:
                raise CalibrationFileError(f'{where}.{key}: missing')
        positions.append(_array(module['position'], f'{where}.position', (3,)))
        rotations.append(_rotation(module['rotation'], f'{where}.rotation'))
    num_imus = len(modules)
    num_rotors = num_imus - 1
    mass = _array(document['mass'], 'mass', ())
    if mass <= 0.0:
        raise CalibrationFileError(f'mass: must be positive, got {float(mass)}')
    inertia = _array(document['inertia'], 'inertia', (3, 3))
    if not np.allclose(inertia, inertia.T) or np.any(np.linalg.eigvalsh(inertia) <= 0.0):
        raise CalibrationFileError('inertia: must be symmetric positive definite')
    config_matrix = _array(document['config_matrix'], 'config_matrix', (4, num_rotors))
    drag = _array(document['drag_torque_ratio'], 'drag_torque_ratio', (num_rotors,))
    max_thrust = _array(document['max_thrust'], 'max_thrust', (num_rotors,))
    if np.any(max_thrust <= 0.0):
        raise CalibrationFileError('max_thrust: must be positive')
    optional = {}
    if 'position_sigma' in document:
        optional['position_sigma'] = _array(document['position_sigma'], 'position_sigma',
                                            (num_imus,))
    if 'excitation' in document:
        optional['excitation_rad_s'] = _array(document['excitation'], 'excitation', (3,))
    if 'biases' in document:
        biases = document['biases']
        if not isinstance(biases, Mapping) or set(biases) != {'accel', 'gyro'}:
            raise CalibrationFileError('biases: expected a mapping with accel and gyro')
        optional['accel_biases'] = _array(biases['accel'], 'biases.accel', (num_imus, 3))
        optional['gyro_biases'] = _array(biases['gyro'], 'biases.gyro', (num_imus, 3))
    if 'metadata' in document:
        if not isinstance(document['metadata'], Mapping):
            raise CalibrationFileError('metadata: expected a mapping')
        optional['metadata'] = dict(document['metadata'])
    return StoredCalibration(np.stack(positions), np.stack(rotations), float(mass), inertia,
                             config_matrix, drag, max_thrust, **optional)


def _flow(value) -> str:
    """One YAML value in flow style on one line (floats round-trip exactly)."""
    text = yaml.safe_dump([value], default_flow_style=True, sort_keys=False, width=2 ** 31)
    return text.strip()[1:-1]


def _document(result, metadata: Optional[Mapping]) -> dict:
    """The plain-Python mapping of a CalibrationResult / StoredCalibration (lists of floats)."""
    document = {
        'modules': [{'id': i, 'position': np.asarray(p, dtype=float).tolist(),
                     'rotation': np.asarray(r, dtype=float).tolist()}
                    for i, (p, r) in enumerate(zip(result.positions, result.rotations))],
        'mass': float(result.mass),
        'inertia': np.asarray(result.inertia, dtype=float).tolist(),
        'config_matrix': np.asarray(result.config_matrix, dtype=float).tolist(),
        'drag_torque_ratio': np.asarray(result.drag_torque_ratios, dtype=float).tolist(),
        'max_thrust': np.asarray(result.max_thrust, dtype=float).tolist(),
    }
    if getattr(result, 'position_sigma', None) is not None:
        document['position_sigma'] = np.asarray(result.position_sigma, dtype=float).tolist()
    if getattr(result, 'excitation_rad_s', None) is not None:
        document['excitation'] = np.asarray(result.excitation_rad_s, dtype=float).tolist()
    accel_biases = getattr(result, 'accel_biases', None)
    gyro_biases = getattr(result, 'gyro_biases', None)
    if accel_biases is not None and gyro_biases is not None:
        document['biases'] = {'accel': np.asarray(accel_biases, dtype=float).tolist(),
                              'gyro': np.asarray(gyro_biases, dtype=float).tolist()}
    if metadata is not None:
        if not isinstance(metadata, Mapping):
            raise CalibrationFileError(f'metadata: expected a mapping, got {type(metadata)}')
        document['metadata'] = dict(metadata)
    return document


def _render(document: dict) -> str:
    lines = ['# ufo platform calibration (ufo_estimation). SI units; body axes = the control '
             "module's IMU frame;",
             '# positions relative to the GC of all IMUs; rotation: module frame -> body frame.',
             'modules:       # id 0 = control module, 1..N = propelling modules']
    lines += [f'  - {_flow(module)}' for module in document['modules']]
    lines += [f'{key}: {_flow(document[key])}  # {comment}'
              for key, comment in KEY_COMMENTS.items() if key in document]
    if 'biases' in document:
        lines += ['biases:', f'  accel: {_flow(document["biases"]["accel"])}',
                  f'  gyro: {_flow(document["biases"]["gyro"])}']
    text = '\n'.join(lines) + '\n'
    if 'metadata' in document:
        try:
            text += yaml.safe_dump({'metadata': document['metadata']},
                                   default_flow_style=False, sort_keys=False)
        except yaml.representer.RepresenterError as err:
            raise CalibrationFileError(f'metadata: not plain YAML data: {err}') from None
    return text


def write_calibration(path: Union[str, Path], result, *, force: bool = False,
                      metadata: Optional[Mapping] = None) -> Path:
    """Write ``result`` (a CalibrationResult or StoredCalibration) to ``path`` as YAML.

    Refuses to replace an existing file unless ``force`` (CalibrationFileExistsError). The text
    is validated by the reader's rules first, written to a temporary file in the same directory
    and moved into place with os.replace, so readers see the old file or the new one, never a
    part. (The existence check and the move are two steps: two writers racing without force can
    still both succeed.) Returns the path written.
    """
    path = Path(path)
    if path.exists() and not force:
        raise CalibrationFileExistsError(errno.EEXIST, 'calibration file exists; pass force to '
                                         'overwrite it', str(path))
    document = _document(result, metadata)
    _parse(document)
    text = _render(document)
    handle, temporary = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        with os.fdopen(handle, 'w') as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)
    return path


def read_calibration(path: Union[str, Path]) -> StoredCalibration:
    """Load and validate a calibration file; CalibrationFileError names the offending key."""
    path = Path(path)
    document = load_yaml(path, CalibrationFileError)
    try:
        return _parse(document)
    except CalibrationFileError as err:
        raise CalibrationFileError(f'{path}: {err}') from None
