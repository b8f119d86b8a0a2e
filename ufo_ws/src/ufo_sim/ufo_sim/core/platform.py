"""Platform files (where the modules sit on which payload) and the rigid-body truth built from them.

A platform file places the control module and N >= 4 propelling modules on a payload, in the
platform frame (z up, metres, radians). The module hardware (masses, inertias, CM offsets, drag
torque ratio, max thrust) comes only from MODULES.yaml via
:func:`ufo_common.core.modules.load_modules`, so the sim and the calibration share one source.

:func:`build_model` turns both into the simulator's TRUTH (:class:`RigidBodyModel`): mass, CM,
inertia, IMU poses, rotor arms and the configuration matrix A of eqn.dynamicmodel2.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Optional, Union

import numpy as np
from scipy.optimize import linprog
from ufo_common.core.arrays import checked_array, freeze_array_fields
from ufo_common.core.constants import GRAVITY
from ufo_common.core.modules import SPIN_SIGNS, ModuleSpec
from ufo_common.core.rigid_body import configuration_matrix, parallel_axis, thrust_torque_matrix
from ufo_common.core.yaml_files import load_yaml

HOVER_THRUST_MARGIN = 1.3       # total max thrust must reach this multiple of m g
MAX_CONDITION_NUMBER = 1.0e3    # of A; the paper's platforms have 20-70
# Rotor axes closer than this in plan (platform xy) are refused: one radius of the paper's 6-inch
# (0.152 m) propellers, so each blade tip would sweep the other rotor's motor, or (at another
# height) run in its wake, which the sim's independent rotors do not model. Smaller overlaps are
# allowed: platform E's closest rotors are 0.152 m apart in its file and it flew.
MIN_ROTOR_SPACING_M = 0.0762
MODULE_BOX_HALF_EXTENTS = (0.025, 0.025, 0.02)   # m, contact box at each module's CM
PAYLOAD_SHAPES = ('cylinder', 'box')
PAYLOAD_SIZE_LENGTHS = {'cylinder': 2, 'box': 3}   # [diameter, height] / [x, y, z], m
WRENCH_AXES = ('thrust (body z force)', 'roll torque (body x)', 'pitch torque (body y)',
               'yaw torque (body z)')
_TOP_KEYS = {'name', 'description', 'payload', 'control_module', 'propelling_modules'}
_PAYLOAD_KEYS = {'mass', 'shape', 'size', 'center'}
_CONTROL_KEYS = {'position', 'yaw'}
_PROPELLING_KEYS = {'position', 'yaw', 'spin'}


class PlatformError(ValueError):
    """A platform file is malformed or its layout cannot fly; the message names key or reason."""


@dataclass(frozen=True, eq=False)
class PayloadGeometry:
    """Uniform-density payload: mass (kg); shape 'cylinder' (axis = platform z, size [diameter,
    height]) or 'box' (size [x, y, z], platform axes), m; center (3,) platform frame, m."""
    mass: float
    shape: str
    size: np.ndarray
    center: np.ndarray


@dataclass(frozen=True, eq=False)
class ModulePlacement:
    """One module: IMU position (3,) in the platform frame (m), yaw of the module frame about
    platform z (rad), spin 'cw'/'ccw' (propelling modules) or None (control module)."""
    position: np.ndarray
    yaw: float
    spin: Optional[str]


@dataclass(frozen=True, eq=False)
class Platform:
    """A parsed platform file; propelling_modules is a tuple of N >= 4 placements."""
    name: str
    description: str
    payload: PayloadGeometry
    control_module: ModulePlacement
    propelling_modules: tuple

    @property
    def num_rotors(self) -> int:
        return len(self.propelling_modules)

    @property
    def spins(self) -> tuple:
        return tuple(module.spin for module in self.propelling_modules)


@dataclass(frozen=True, eq=False)
class RigidBodyModel:
    """The simulator's truth for one platform. Body axes = control module (IMU 0) axes; vectors in
    body axes unless named otherwise; N rotors, N+1 IMUs (0 = control module).

    mass: kg. cm_platform: (3,) CM in the platform frame, m. inertia: (3,3) kg m^2 about the CM.
    imu_positions_body: (N+1,3) IMU positions relative to the GC of all N+1 IMUs, m (what the
    calibration must recover). imu_rotations: (N+1,3,3) R_i, module frame -> body.
    rotor_positions_cm: (N,3) rotor (= IMU) positions relative to the CM, m. gc_from_cm: (3,) GC
    relative to the CM, m. drag_torque_ratios: (N,) signed c_i, m. max_thrust: (N,) N.
    config_matrix: (4,N) true A of eqn.dynamicmodel2. module_cm_positions: (N+1,3) each module's
    own CM relative to the CM, m. payload_center_cm: (3,) payload centre relative to the CM, m.
    body_from_platform: (3,3) rotation platform axes -> body axes. module_box_half_extents: (3,)
    m, each module's contact and drag box (the paper's modules'; scaled with a scaled vehicle,
    ufo_sim.core.scaled_platform). The arrays are read-only copies.
    """
    name: str
    spins: tuple
    mass: float
    cm_platform: np.ndarray
    inertia: np.ndarray
    imu_positions_body: np.ndarray
    imu_rotations: np.ndarray
    rotor_positions_cm: np.ndarray
    gc_from_cm: np.ndarray
    drag_torque_ratios: np.ndarray
    max_thrust: np.ndarray
    config_matrix: np.ndarray
    module_cm_positions: np.ndarray
    payload: PayloadGeometry
    payload_center_cm: np.ndarray
    body_from_platform: np.ndarray
    module_box_half_extents: np.ndarray = MODULE_BOX_HALF_EXTENTS

    def __post_init__(self):
        object.__setattr__(self, 'module_box_half_extents',
                           np.asarray(self.module_box_half_extents, dtype=float))
        freeze_array_fields(self)

    @property
    def num_rotors(self) -> int:
        return self.rotor_positions_cm.shape[0]


def _mapping(value, key: str) -> Mapping:
    if not isinstance(value, Mapping):
        raise PlatformError(f'{key}: missing or not a mapping')
    return value


def _check_keys(section: Mapping, allowed: set, required: set, where: str) -> None:
    unknown = sorted(set(section) - allowed)
    if unknown:
        raise PlatformError(f'{where}: unknown key(s) {unknown}; allowed {sorted(allowed)}')
    for key in sorted(required):
        if key not in section:
            raise PlatformError(f'{where}.{key}: missing')


def _finite(section: Mapping, key: str, where: str, shape: tuple = (),
            positive: bool = False) -> np.ndarray:
    """Read-only float copy of section[key] with ``shape``, finite; PlatformError naming it."""
    return checked_array(section[key], f'{where}.{key}', shape, PlatformError,
                         positive=positive, read_only=True)


def _parse_payload(section: Mapping) -> PayloadGeometry:
    _check_keys(section, _PAYLOAD_KEYS, _PAYLOAD_KEYS, 'payload')
    shape = section['shape']
    if shape not in PAYLOAD_SHAPES:
        raise PlatformError(f'payload.shape: unknown shape {shape!r}; use one of {PAYLOAD_SHAPES}')
    mass = float(_finite(section, 'mass', 'payload', positive=True))
    size = _finite(section, 'size', 'payload', (PAYLOAD_SIZE_LENGTHS[shape],), positive=True)
    return PayloadGeometry(mass, shape, size, _finite(section, 'center', 'payload', (3,)))


def _parse_module(section, where: str, propelling: bool) -> ModulePlacement:
    section = _mapping(section, where)
    keys = _PROPELLING_KEYS if propelling else _CONTROL_KEYS
    _check_keys(section, keys, keys, where)
    spin = None
    if propelling:
        spin = str(section['spin']).lower()
        if spin not in SPIN_SIGNS:
            raise PlatformError(f"{where}.spin: must be 'cw' or 'ccw', got {section['spin']!r}")
    return ModulePlacement(_finite(section, 'position', where, (3,)),
                           float(_finite(section, 'yaw', where)), spin)


def load_platform(source: Union[str, Path, Mapping],
                  min_rotor_spacing_m: float = MIN_ROTOR_SPACING_M) -> Platform:
    """Parse a platform file (path) or its loaded mapping into a :class:`Platform`; rotor axes
    must be ``min_rotor_spacing_m`` apart in plan (one propeller radius: smaller for a scaled
    vehicle's propellers, ufo_sim.core.scaled_platform).

    Raises PlatformError naming the missing/bad key (e.g. ``propelling_modules[2].spin: ...``).
    """
    if isinstance(source, Mapping):
        data = source
    else:
        path = Path(source)
        data = _mapping(load_yaml(path, PlatformError), str(path))
    _check_keys(data, _TOP_KEYS, _TOP_KEYS - {'description'}, 'platform')
    name = data['name']
    if not isinstance(name, str) or not name:
        raise PlatformError(f'name: expected a non-empty string, got {name!r}')
    modules = data['propelling_modules']
    if not isinstance(modules, (list, tuple)):
        raise PlatformError('propelling_modules: expected a list of modules')
    if len(modules) < 4:
        raise PlatformError(f'propelling_modules: at least 4 propelling modules are needed to '
                            f'control thrust and three torques, got {len(modules)}')
    propelling = tuple(_parse_module(m, f'propelling_modules[{k}]', True)
                       for k, m in enumerate(modules))
    _check_rotor_spacing(propelling, min_rotor_spacing_m)
    return Platform(
        name=name,
        description=str(data.get('description', '')),
        payload=_parse_payload(_mapping(data['payload'], 'payload')),
        control_module=_parse_module(data['control_module'], 'control_module', False),
        propelling_modules=propelling)


def _check_rotor_spacing(propelling: tuple, min_spacing_m: float) -> None:
    """PlatformError naming the closest pair of propelling modules whose rotor axes (through
    the IMUs, the rotors being above them) are under ``min_spacing_m`` apart in plan: two
    modules at one place leave A well conditioned, so build_model alone would fly them."""
    plan = np.array([module.position[:2] for module in propelling])
    spacing = np.linalg.norm(plan[:, None] - plan[None], axis=2)
    spacing[np.tril_indices(len(plan))] = np.inf
    first, second = np.unravel_index(np.argmin(spacing), spacing.shape)
    if spacing[first, second] < min_spacing_m:
        raise PlatformError(
            f'propelling_modules[{first}] and propelling_modules[{second}]: rotor axes '
            f'{spacing[first, second]:.3f} m apart in plan (< {min_spacing_m:.4g} m, a '
            f'propeller\'s radius): the rotors would hit each other or one would fly '
            f'in the other\'s wake')


def rotation_z(yaw: float) -> np.ndarray:
    """(3,3) rotation about z by ``yaw`` rad."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def payload_inertia(payload: PayloadGeometry) -> np.ndarray:
    """(3,3) kg m^2 inertia of the uniform payload about its own centre, platform axes."""
    m = payload.mass
    if payload.shape == 'cylinder':
        radius, height = payload.size[0] / 2.0, payload.size[1]
        radial = m * (3.0 * radius ** 2 + height ** 2) / 12.0
        return np.diag([radial, radial, m * radius ** 2 / 2.0])
    x, y, z = payload.size
    return m / 12.0 * np.diag([y ** 2 + z ** 2, x ** 2 + z ** 2, x ** 2 + y ** 2])


def build_model(platform: Platform, modules: ModuleSpec) -> RigidBodyModel:
    """The rigid-body truth of ``platform`` built from ``modules`` (MODULES.yaml hardware).

    Each module contributes its mass at IMU + R_i cm_offset and its inertia R_i I_own R_i^T
    (parallel-axis theorem, as eqn.inertia_estimation0); the payload is a uniform solid. Raises
    PlatformError when A is rank deficient or badly conditioned (no independent torque about all
    three axes) or when the modules cannot hover with zero torque with a thrust margin.
    """
    body_from_platform = rotation_z(-platform.control_module.yaw)
    placements = (platform.control_module,) + platform.propelling_modules
    imu_rotations = np.array([rotation_z(p.yaw - platform.control_module.yaw) for p in placements])
    imu_body = np.array([p.position for p in placements]) @ body_from_platform.T
    specs = [modules.control] + [modules.propelling] * platform.num_rotors
    module_cms = np.array([imu + rot @ spec.cm_offset
                           for imu, rot, spec in zip(imu_body, imu_rotations, specs)])
    masses = np.array([spec.mass for spec in specs] + [platform.payload.mass])
    payload_center = body_from_platform @ platform.payload.center
    points = np.vstack([module_cms, payload_center])
    mass = float(masses.sum())
    cm = masses @ points / mass
    inertia = parallel_axis(body_from_platform @ payload_inertia(platform.payload)
                             @ body_from_platform.T, platform.payload.mass, payload_center - cm)
    for cm_i, rot, spec in zip(module_cms, imu_rotations, specs):
        inertia = inertia + parallel_axis(rot @ spec.inertia @ rot.T, spec.mass, cm_i - cm)
    inertia = (inertia + inertia.T) / 2.0
    gc = imu_body.mean(axis=0)
    rotors = imu_body[1:] - cm
    drag = modules.drag_torque_ratios(platform.spins)
    # eqn.stateAprime: A_u; eqn.dynamicmodel2: A = diag(m, I)^-1 A_u.
    wrench_matrix = thrust_torque_matrix(rotors, drag)
    config_matrix = configuration_matrix(rotors, drag, mass, inertia)
    max_thrust = np.full(platform.num_rotors, modules.propelling.max_thrust)
    _check_controllable(platform.name, config_matrix)
    _check_hover(platform.name, wrench_matrix, mass, max_thrust)
    return RigidBodyModel(
        name=platform.name, spins=platform.spins, mass=mass,
        cm_platform=body_from_platform.T @ cm, inertia=inertia,
        imu_positions_body=imu_body - gc, imu_rotations=imu_rotations,
        rotor_positions_cm=rotors, gc_from_cm=gc - cm,
        drag_torque_ratios=drag, max_thrust=max_thrust,
        config_matrix=config_matrix, module_cm_positions=module_cms - cm,
        payload=platform.payload, payload_center_cm=payload_center - cm,
        body_from_platform=body_from_platform)


def _check_controllable(name: str, config_matrix: np.ndarray) -> None:
    left, singular_values, _ = np.linalg.svd(config_matrix)
    condition = singular_values[0] / singular_values[-1] if singular_values[-1] > 0 else np.inf
    if condition > MAX_CONDITION_NUMBER:
        weakest = WRENCH_AXES[int(np.argmax(np.abs(left[:, -1])))]
        raise PlatformError(
            f'platform {name}: the layout cannot make thrust and torque about all three axes '
            f'independently (weakest: {weakest}): singular values of A '
            f'{np.array2string(singular_values, precision=4)}, condition number {condition:.3g} '
            f'> {MAX_CONDITION_NUMBER:g}')


def _check_hover(name: str, wrench_matrix: np.ndarray, mass: float,
                 max_thrust: np.ndarray) -> None:
    weight = mass * GRAVITY
    if max_thrust.sum() < HOVER_THRUST_MARGIN * weight:
        raise PlatformError(
            f'platform {name}: too heavy to hover: total max thrust {max_thrust.sum():.2f} N < '
            f'{HOVER_THRUST_MARGIN} m g = {HOVER_THRUST_MARGIN * weight:.2f} N (m = {mass:.4f} kg)')
    split = _min_peak_split(wrench_matrix, np.array([weight, 0.0, 0.0, 0.0]))
    if split is None or split.max() > max_thrust.max():
        needed = 'no split exists' if split is None else f'the best split needs {split.max():.2f} N'
        raise PlatformError(
            f'platform {name}: cannot hover with zero torque within 0..{max_thrust.max():g} N per '
            f'rotor ({needed}): the CM is too far off the rotors\' centre or the spins are '
            f'unbalanced')


def _min_peak_split(matrix: np.ndarray, target: np.ndarray) -> Optional[np.ndarray]:
    """(N,) thrusts u >= 0 with matrix u = target that minimise max(u), or None if none exist.

    matrix: (4,N) A_u or A; target: (4,) the wrench or acceleration to produce.
    """
    num_rotors = matrix.shape[1]
    # Variables [u (N), t]: minimise t subject to matrix u = target, 0 <= u <= t.
    cost = np.r_[np.zeros(num_rotors), 1.0]
    equality = np.hstack([matrix, np.zeros((4, 1))])
    upper = np.hstack([np.eye(num_rotors), -np.ones((num_rotors, 1))])
    result = linprog(cost, A_ub=upper, b_ub=np.zeros(num_rotors), A_eq=equality, b_eq=target,
                     bounds=[(0.0, None)] * (num_rotors + 1), method='highs')
    return result.x[:num_rotors] if result.status == 0 else None


def hover_thrust(model: RigidBodyModel) -> np.ndarray:
    """(N,) rotor thrusts in N that hover ``model`` with zero torque: A u = [g, 0, 0, 0].

    The minimum-norm solution A^T (A A^T)^-1 g_v (eqn.controlinput with s = 0); when that leaves
    [0, max_thrust] (lopsided layouts) the split with the smallest peak thrust instead.
    """
    hover_accel = np.array([GRAVITY, 0.0, 0.0, 0.0])
    thrust = model.config_matrix.T @ np.linalg.solve(
        model.config_matrix @ model.config_matrix.T, hover_accel)
    if np.all(thrust >= 0.0) and np.all(thrust <= model.max_thrust):
        return thrust
    return _min_peak_split(model.config_matrix, hover_accel)


def shipped_file(folder: tuple, filename: str):
    """(path, folders searched) of a file ufo_sim ships in ``folder`` (path parts below the
    package root, e.g. ('config', 'sim_profiles')): the installed share dir of ufo_sim when
    ament_index_python is importable and the package is installed, else the source tree next
    to this package; path None when no folder holds it."""
    candidates = []
    try:
        from ament_index_python.packages import (PackageNotFoundError,
                                                 get_package_share_directory)
    except ImportError:
        pass
    else:
        try:
            candidates.append(Path(get_package_share_directory('ufo_sim')).joinpath(*folder))
        except PackageNotFoundError:
            pass
    candidates.append(Path(__file__).resolve().parents[2].joinpath(*folder))
    for candidate in candidates:
        if (candidate / filename).is_file():
            return candidate / filename, candidates
    return None, candidates


def paper_platform_path(name: str) -> Path:
    """Path of the paper's platform file ``platforms/<name>.yaml`` (A-F).

    Looks in the installed share dir of ufo_sim when ament_index_python is importable and the
    package is installed, else in the source tree next to this package. PlatformError if absent.
    """
    if not isinstance(name, str) or not name or Path(name).name != name:
        raise PlatformError(f'name: expected a bare platform name like "A", got {name!r}')
    path, candidates = shipped_file(('platforms',), f'{name}.yaml')
    if path is not None:
        return path
    raise PlatformError(f'platform {name!r}: no {name}.yaml in {[str(c) for c in candidates]}')
