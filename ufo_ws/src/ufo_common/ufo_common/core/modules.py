"""What the user knows about the modules before calibrating: the MODULES.yaml format.

The calibration (ufo_estimation) and the simulation (ufo_sim) both read module hardware through
:func:`load_modules`, so the two can never disagree on a mass or an inertia.

Frames: a module's frame is its IMU frame. Offsets are from the IMU, in the module frame, metres.

The payload section is the user's guess of the payload mass: ``mass_guess`` (kg, weighed or
estimated) or ``mass_per_module`` (kg, m_n of eqn.mass_estimation: m_p = m_n N, the paper's
rule). The key is not ``mass``: in a platform file (ufo_sim/platforms) ``payload.mass`` is the
truth the sim flies; the calibration only ever sees the guess.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Optional, Sequence, Union

import numpy as np

from .arrays import checked_array
from .yaml_files import load_yaml

SPIN_SIGNS = {'cw': 1.0, 'ccw': -1.0}


class ModuleSpecError(ValueError):
    """A MODULES.yaml file or mapping is malformed; the message names the key."""


@dataclass(frozen=True)
class ControlModuleSpec:
    mass: float               # kg
    inertia: np.ndarray       # (3, 3) kg m^2 about the module's own CM, module frame
    cm_offset: np.ndarray     # (3,) m, module CM from its IMU, module frame


@dataclass(frozen=True)
class PropellingModuleSpec:
    mass: float               # kg
    inertia: np.ndarray       # (3, 3) kg m^2 about the module's own CM, module frame
    cm_offset: np.ndarray     # (3,) m, module CM from its IMU (= rotor axis), module frame
    mount_offset: np.ndarray  # (3,) m, the mounting point on the payload, from the IMU
    drag_torque_ratio: float  # m, |c_i| > 0
    max_thrust: float         # N


@dataclass(frozen=True)
class ModuleSpec:
    control: ControlModuleSpec
    propelling: PropellingModuleSpec
    payload_mass_guess: Optional[float]       # kg, payload.mass_guess (e.g. weighed)
    payload_mass_per_module: Optional[float]  # kg, m_n of eqn.mass_estimation otherwise
    spin: Optional[tuple]                     # ('cw' | 'ccw', ...) per propelling module, or None

    def estimated_payload_mass(self, num_rotors: int) -> float:
        """Payload mass m_p in kg: the guess, or m_n N (eqn.mass_estimation)."""
        if self.payload_mass_guess is not None:
            return self.payload_mass_guess
        return self.payload_mass_per_module * num_rotors

    def drag_torque_ratios(self, spin: Optional[Sequence[str]] = None) -> np.ndarray:
        """Signed c_i (N,), m: +|c| for cw, -|c| for ccw. Uses ``spin`` or the file's list."""
        spins = self.spin if spin is None else tuple(spin)
        if spins is None:
            raise ModuleSpecError('spin: no spin list given (one of cw/ccw per propelling module)')
        return np.array([parse_spin(s, f'spin[{k}]') for k, s in enumerate(spins)]) \
            * self.propelling.drag_torque_ratio


def parse_spin(value, key: str) -> float:
    """+1.0 for 'cw', -1.0 for 'ccw'; ModuleSpecError naming ``key`` otherwise."""
    try:
        return SPIN_SIGNS[str(value).lower()]
    except KeyError:
        raise ModuleSpecError(f"{key}: spin must be 'cw' or 'ccw', got {value!r}") from None


def _section(data: Mapping, key: str) -> Mapping:
    value = data.get(key)
    if not isinstance(value, Mapping):
        raise ModuleSpecError(f'{key}: missing or not a mapping')
    return value


def _array(section: Mapping, key: str, where: str, shape: tuple,
           positive: bool = False) -> np.ndarray:
    if key not in section:
        raise ModuleSpecError(f'{where}.{key}: missing')
    return checked_array(section[key], f'{where}.{key}', shape, ModuleSpecError,
                         positive=positive)


def _positive(section: Mapping, key: str, where: str) -> float:
    return float(_array(section, key, where, (), positive=True))


def _inertia(section: Mapping, where: str) -> np.ndarray:
    inertia = _array(section, 'inertia', where, (3, 3))
    if not np.allclose(inertia, inertia.T, atol=1e-12) or np.any(np.linalg.eigvalsh(inertia) <= 0):
        raise ModuleSpecError(f'{where}.inertia: must be symmetric positive definite')
    return inertia


def load_modules(source: Union[str, Path, Mapping]) -> ModuleSpec:
    """Parse a MODULES.yaml file (path) or its already-loaded mapping into a :class:`ModuleSpec`.

    Raises ModuleSpecError (a ValueError) naming the offending key.
    """
    if isinstance(source, Mapping):
        data = source
    else:
        path = Path(source)
        data = load_yaml(path, ModuleSpecError)
        if not isinstance(data, Mapping):
            raise ModuleSpecError(f'{path}: expected a mapping at the top level')
    ctrl = _section(data, 'control_module')
    prop = _section(data, 'propelling_module')
    payload = _section(data, 'payload')
    control = ControlModuleSpec(
        mass=_positive(ctrl, 'mass', 'control_module'),
        inertia=_inertia(ctrl, 'control_module'),
        cm_offset=_array(ctrl, 'cm_offset', 'control_module', (3,)))
    propelling = PropellingModuleSpec(
        mass=_positive(prop, 'mass', 'propelling_module'),
        inertia=_inertia(prop, 'propelling_module'),
        cm_offset=_array(prop, 'cm_offset', 'propelling_module', (3,)),
        mount_offset=_array(prop, 'mount_offset', 'propelling_module', (3,)),
        drag_torque_ratio=_positive(prop, 'drag_torque_ratio', 'propelling_module'),
        max_thrust=_positive(prop, 'max_thrust', 'propelling_module'))
    if 'mass' in payload:
        raise ModuleSpecError('payload.mass: renamed payload.mass_guess in MODULES.yaml (the '
                              "user's guess; payload.mass is a platform file's true mass)")
    if ('mass_guess' in payload) == ('mass_per_module' in payload):
        raise ModuleSpecError('payload: give exactly one of mass_guess or mass_per_module')
    payload_mass = (_positive(payload, 'mass_guess', 'payload') if 'mass_guess' in payload
                    else None)
    per_module = (_positive(payload, 'mass_per_module', 'payload')
                  if 'mass_per_module' in payload else None)
    spin = data.get('spin')
    if spin is not None:
        if not isinstance(spin, (list, tuple)) or not spin:
            raise ModuleSpecError('spin: expected a list of cw/ccw, one per propelling module')
        for k, value in enumerate(spin):
            parse_spin(value, f'spin[{k}]')
        spin = tuple(str(s).lower() for s in spin)
    return ModuleSpec(control, propelling, payload_mass, per_module, spin)
