"""Fault injection for the sim: a fault file, its validation, and the schedule the engine asks.

A fault file (YAML) holds a list ``faults:``; times are seconds of flight (0 = the take-off
command), a fault without ``duration`` is permanent, a fault is active for
``start <= t < start + duration``:

    faults:
      - {type: mocap_dropout, start: 40.0, duration: 2.0}     # no mocap captured
      - {type: mocap_freeze, start: 40.0, duration: 5.0}      # the last delivered pose repeated
      - {type: mocap_outlier, start: 40.0, duration: 1.0, rate: 10.0, offset: [0.5, 0.0, 0.0]}
      - {type: rotor_degradation, start: 60.0, module: 1, factor: 0.7}
      - {type: payload_change, start: 40.0, mass_factor: 1.3}
      - {type: force, start: 40.0, duration: 3.0, force: [2.0, 0.0, 0.0]}
      - {type: torque, start: 40.0, duration: 0.2, torque: [0.5, 0.0, 0.0]}   # a knock
      - {type: imu_stale, start: 40.0, duration: 0.3}         # /ufo/imu stops
      - {type: module_imu, module: 2, mode: zeros}            # the calibration window

Units and frames: offset m, world ENU, added to the mocap position; rate Hz; force N, world ENU,
through the centre of mass; torque N m, body FLU, about the centre of mass (a knock, a snagged
tether: what tips a vehicle over, which a force through the CM cannot); factor: the module's rotor
thrust (and so its drag torque) is multiplied by it, 0..1; mass_factor: the total mass and the
inertia about the CM are multiplied by it (every part's density scaled alike, so the CM stays), > 0
and <= 10. Module indices are those of /ufo/module_<i>/imu: 1..N the propelling modules
(rotor i - 1), 0 the control module (module_imu only). module_imu acts on that module's IMU samples
of the whole calibration window: ``zeros`` (gyro and accel read 0), ``nan`` (both NaN) or
``missing`` (no sample).

:func:`load_faults` refuses a bad file with a :class:`FaultFileError` naming the file, the entry
and the key; :class:`FaultSchedule` answers the engine's questions at a flight time and
:class:`MocapFaults` applies the mocap faults to the delivered samples. Nothing here is random.
"""

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
from ufo_common.core.yaml_files import load_yaml
from ufo_common.topics import MODULE_IMU

from ufo_sim.core.sensors import MocapSample

MODULE_IMU_MODES = ('zeros', 'nan', 'missing')
_TIMED = {'start', 'duration'}
FAULT_KEYS = {   # type -> (required keys, optional keys), 'type' aside
    'mocap_dropout': ({'start'}, {'duration'}),
    'mocap_freeze': ({'start'}, {'duration'}),
    'mocap_outlier': ({'start', 'rate', 'offset'}, {'duration'}),
    'rotor_degradation': ({'start', 'module', 'factor'}, {'duration'}),
    'payload_change': ({'start', 'mass_factor'}, {'duration'}),
    'force': ({'start', 'force'}, {'duration'}),
    'torque': ({'start', 'torque'}, {'duration'}),
    'imu_stale': ({'start'}, {'duration'}),
    'module_imu': ({'module', 'mode'}, set()),
}
_TIME_EPS = 1e-9              # s, tolerance of a time on the sim's step grid


class FaultFileError(ValueError):
    """A fault file is malformed; the message names the file, the entry and the key."""


@dataclass(frozen=True, eq=False)
class Fault:
    """One parsed fault. type: a key of FAULT_KEYS; start_s, s of flight (None: module_imu);
    duration_s, s (None: permanent); module: /ufo/module_<i>/imu index or None; factor (rotor
    thrust, fraction), mass_factor, rate_hz (outliers, Hz); vector: offset (3,) m or force (3,)
    N, world ENU, or torque (3,) N m, body FLU, or None; mode: module_imu's 'zeros' | 'nan' |
    'missing' or None."""
    type: str
    start_s: Optional[float] = None
    duration_s: Optional[float] = None
    module: Optional[int] = None
    factor: Optional[float] = None
    mass_factor: Optional[float] = None
    rate_hz: Optional[float] = None
    vector: Optional[np.ndarray] = None
    mode: Optional[str] = None

    def active(self, t: float) -> bool:
        """Whether the fault acts at flight time ``t`` (s): start <= t < start + duration."""
        if self.start_s is None or t < self.start_s - _TIME_EPS:
            return False
        return self.duration_s is None or t < self.start_s + self.duration_s - _TIME_EPS


def _number(entry: Mapping, key: str, where: str, low: float = -math.inf,
            high: float = math.inf, low_open: bool = False) -> float:
    value = entry[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FaultFileError(f'{where}.{key}: expected a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise FaultFileError(f'{where}.{key}: must be finite, got {value}')
    if value < low or (low_open and value == low) or value > high:
        bound = f'> {low:g}' if low_open else f'>= {low:g}'
        upper = f' and <= {high:g}' if math.isfinite(high) else ''
        raise FaultFileError(f'{where}.{key}: must be {bound}{upper}, got {value:g}')
    return value


def _vector(entry: Mapping, key: str, where: str) -> np.ndarray:
    value = entry[key]
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise FaultFileError(f'{where}.{key}: expected 3 numbers [x, y, z], got {value!r}')
    parts = [_number({key: v}, key, where) for v in value]
    array = np.array(parts)
    array.setflags(write=False)
    return array


def _module(entry: Mapping, where: str, low: int, num_rotors: int) -> int:
    value = entry['module']
    if isinstance(value, bool) or not isinstance(value, int):
        raise FaultFileError(f'{where}.module: expected an integer module index, got {value!r}')
    if not low <= value <= num_rotors:
        what = ('0 (control module) or 1..' if low == 0 else '1..') + str(num_rotors)
        raise FaultFileError(f'{where}.module: must be {what} (the {MODULE_IMU.name} index on '
                             f'this {num_rotors}-rotor platform), got {value}')
    return value


def parse_fault(entry, where: str, num_rotors: int) -> Fault:
    """One entry of ``faults:`` -> Fault; FaultFileError naming ``where`` (e.g.
    'f.yaml: faults[2]') and the key."""
    if not isinstance(entry, Mapping):
        raise FaultFileError(f'{where}: expected a mapping with a type, got {entry!r}')
    kind = entry.get('type')
    if kind not in FAULT_KEYS:
        raise FaultFileError(f'{where}.type: unknown fault type {kind!r}; use one of '
                             f'{sorted(FAULT_KEYS)}')
    required, optional = FAULT_KEYS[kind]
    unknown = sorted(str(key) for key in set(entry) - required - optional - {'type'})
    if unknown:
        raise FaultFileError(f'{where}: unknown key(s) {unknown} for {kind}; allowed '
                             f'{sorted(required | optional)}')
    for key in sorted(required):
        if key not in entry:
            raise FaultFileError(f'{where}.{key}: missing (required for {kind})')
    fault = Fault(type=kind)
    if 'start' in required:
        fault = replace(fault, start_s=_number(entry, 'start', where, low=0.0))
    if 'duration' in entry:
        fault = replace(fault, duration_s=_number(entry, 'duration', where, low=0.0,
                                                  low_open=True))
    if kind == 'mocap_outlier':
        fault = replace(fault, rate_hz=_number(entry, 'rate', where, low=0.0, low_open=True),
                        vector=_vector(entry, 'offset', where))
    elif kind == 'rotor_degradation':
        fault = replace(fault, module=_module(entry, where, 1, num_rotors),
                        factor=_number(entry, 'factor', where, low=0.0, high=1.0))
    elif kind == 'payload_change':
        fault = replace(fault, mass_factor=_number(entry, 'mass_factor', where, low=0.0,
                                                   low_open=True, high=10.0))
    elif kind == 'force':
        fault = replace(fault, vector=_vector(entry, 'force', where))
    elif kind == 'torque':
        fault = replace(fault, vector=_vector(entry, 'torque', where))
    elif kind == 'module_imu':
        mode = entry['mode']
        if mode not in MODULE_IMU_MODES:
            raise FaultFileError(f'{where}.mode: must be one of {MODULE_IMU_MODES}, got {mode!r}')
        fault = replace(fault, module=_module(entry, where, 0, num_rotors), mode=mode)
    return fault


def load_faults(source: Union[str, Path, Mapping], num_rotors: int) -> 'FaultSchedule':
    """The FaultSchedule of a fault file (path) or its loaded mapping ({'faults': [...]}),
    validated for a platform of ``num_rotors`` propelling modules. FaultFileError naming the
    file, the entry index and the key (``f.yaml: faults[1].factor: must be >= 0 ...``)."""
    if isinstance(source, Mapping):
        name, document = 'faults', source
    else:
        name = str(source)
        document = load_yaml(Path(source), FaultFileError)
    if not isinstance(document, Mapping) or set(document) != {'faults'}:
        keys = sorted(document) if isinstance(document, Mapping) else type(document).__name__
        raise FaultFileError(f'{name}: expected one key faults: (a list of faults), got {keys}')
    entries = document['faults']
    if not isinstance(entries, list):
        raise FaultFileError(f'{name}: faults: expected a list, got {entries!r}')
    faults = tuple(parse_fault(entry, f'{name}: faults[{k}]', num_rotors)
                   for k, entry in enumerate(entries))
    modules = [f.module for f in faults if f.type == 'module_imu']
    if len(modules) != len(set(modules)):
        raise FaultFileError(f'{name}: faults: two module_imu faults on one module')
    return FaultSchedule(faults, num_rotors, tuple(_plain(entry) for entry in entries))


def _plain(entry: Mapping) -> dict:
    """A JSON-ready copy of a file entry (what summary.json's ``faults`` repeats)."""
    return {str(key): (list(value) if isinstance(value, (list, tuple)) else value)
            for key, value in entry.items()}


class FaultSchedule:
    """The faults of one run for a platform of num_rotors propelling modules; ``given``: the
    file's entries as written (JSON-ready dicts). Times are flight times, s."""

    def __init__(self, faults: Sequence[Fault] = (), num_rotors: int = 4,
                 given: Tuple[dict, ...] = ()):
        self.faults = tuple(faults)
        self.num_rotors = int(num_rotors)
        self.given = tuple(given)

    def of_type(self, kind: str) -> tuple:
        return tuple(f for f in self.faults if f.type == kind)

    @property
    def has_flight_faults(self) -> bool:
        return any(f.type != 'module_imu' for f in self.faults)

    def thrust_factors(self, t: float) -> np.ndarray:
        """(N,) factor on each rotor's thrust at flight time ``t`` (1: healthy)."""
        factors = np.ones(self.num_rotors)
        for fault in self.of_type('rotor_degradation'):
            if fault.active(t):
                factors[fault.module - 1] *= fault.factor
        return factors

    def mass_factor(self, t: float) -> float:
        """Factor on the total mass at flight time ``t`` (the product of the active changes)."""
        return float(np.prod([f.mass_factor for f in self.of_type('payload_change')
                              if f.active(t)]))

    def external_force(self, t: float) -> np.ndarray:
        """(3,) N, world ENU, at the CM: the sum of the active force faults at ``t``."""
        force = np.zeros(3)
        for fault in self.of_type('force'):
            if fault.active(t):
                force = force + fault.vector
        return force

    def external_torque(self, t: float) -> np.ndarray:
        """(3,) N m, body FLU, about the CM: the sum of the active torque faults at ``t``."""
        torque = np.zeros(3)
        for fault in self.of_type('torque'):
            if fault.active(t):
                torque = torque + fault.vector
        return torque

    def attitude_missing(self, t: float) -> bool:
        """Whether the /ufo/imu sample of flight time ``t`` is absent (imu_stale)."""
        return any(f.active(t) for f in self.of_type('imu_stale'))

    def module_imu_mode(self, module_id: int) -> Optional[str]:
        """'zeros' | 'nan' | 'missing' for module ``module_id``'s calibration samples, or None."""
        for fault in self.of_type('module_imu'):
            if fault.module == module_id:
                return fault.mode
        return None


class MocapFaults:
    """Applies a schedule's mocap faults to the delivered mocap samples, in delivery (= stamp)
    order; a sample's flight time is its capture stamp minus ``origin_s`` (the take-off command's
    sim time, s). Where faults overlap, a dropout removes the sample, a freeze replaces its pose,
    an outlier's offset is added on top.

    dropout: the sample is not delivered. freeze: the sample carries the position and
    quaternion of the last sample delivered before (bit-identical, the sample's own fresh stamp
    and latency), as a mocap system that lost the rigid body and repeats its last pose. outlier:
    at start, start + 1/rate, ... the first sample captured at or after each instant (and inside
    the window) gets ``offset`` (m, world) added to its position.
    """

    def __init__(self, schedule: FaultSchedule, origin_s: float):
        self._dropouts = schedule.of_type('mocap_dropout')
        self._freezes = schedule.of_type('mocap_freeze')
        self._outliers = schedule.of_type('mocap_outlier')
        self._next_outlier_s = [f.start_s for f in self._outliers]
        self._origin_s = float(origin_s)
        self._last_pose = None           # (position, quaternion) of the last delivered sample

    def apply(self, samples: Iterable[MocapSample]) -> tuple:
        """The samples as the faulty mocap delivers them (stamp order kept)."""
        delivered = []
        for sample in samples:
            t = sample.stamp_s - self._origin_s
            if any(f.active(t) for f in self._dropouts):
                continue
            if self._last_pose is not None and any(f.active(t) for f in self._freezes):
                sample = MocapSample(sample.stamp_s, *self._last_pose)
            for k, fault in enumerate(self._outliers):
                if fault.active(t) and t >= self._next_outlier_s[k] - _TIME_EPS:
                    periods = math.floor((t - fault.start_s) * fault.rate_hz + _TIME_EPS) + 1
                    self._next_outlier_s[k] = fault.start_s + periods / fault.rate_hz
                    sample = MocapSample(sample.stamp_s, sample.position + fault.vector,
                                         sample.quaternion)
            self._last_pose = (sample.position, sample.quaternion)
            delivered.append(sample)
        return tuple(delivered)
