"""Irregular platforms nobody has seen: random but valid platform files.

A user sticks N propelling modules around a payload wherever they fit. :func:`random_platform`
does the same at random: a box or cylinder payload with its own mass and a centre of mass away
from the modules' geometric centre, each module mounted on the payload's rim up to 40 % of the
even angular spacing off it, at its own height, pointing outwards give or take a random yaw,
spins split evenly between cw and ccw in random order. A draw is kept only if
:func:`ufo_sim.core.platform.build_model` accepts it (controllable, hovers with the thrust
margin) and no two rotors' discs overlap; otherwise it is drawn again, so the result is always a
platform the sim and the controller must be able to fly.

Frames and units as the platform file: platform frame z up, metres, radians, kilograms.
"""

from typing import Optional

import numpy as np
from ufo_common.core.modules import ModuleSpec

from .platform import PlatformError, build_model, load_platform

MIN_MODULES, MAX_MODULES = 4, 12
# Between rotor axes, m: 6-inch (0.152 m) propeller discs may overlap by 1.2 cm (platform E's
# closest rotors are 0.152 m apart); platform.py refuses below MIN_ROTOR_SPACING_M.
ROTOR_CLEARANCE_M = 0.14
PAYLOAD_HALF_WIDTH_M = (0.08, 0.30)
PAYLOAD_HEIGHT_M = (0.01, 0.12)
PAYLOAD_MASS_KG = (0.05, 1.5)  # heavy payloads included; draws that cannot hover are redrawn
PAYLOAD_CENTER_SHIFT = 0.25    # payload CM up to this fraction of its half-width off centre
MOUNT_HEIGHT_SPREAD_M = 0.04   # each module's mount up to this above/below the payload's top
MODULE_YAW_SPREAD_RAD = np.deg2rad(35.0)   # off the outward direction
MOUNT_ANGLE_JITTER = 0.4       # fraction of the even spacing 2 pi / N a mount's angle may move
JITTER_FULL_UP_TO = 8          # modules; beyond, the jitter shrinks as 1 / N (a crowded rim)
MAX_DRAWS = 500


class RandomPlatformError(ValueError):
    """Bad arguments, or no valid platform within MAX_DRAWS draws; the message says which."""


def random_platform(rng: np.random.Generator, num_modules: int, modules: ModuleSpec,
                    name: Optional[str] = None) -> dict:
    """A valid platform file (the mapping load_platform reads) with ``num_modules`` (4..12)
    propelling modules of the hardware ``modules`` (MODULES.yaml), drawn with ``rng``.
    RandomPlatformError for a bad count or when MAX_DRAWS draws gave no valid platform."""
    if not isinstance(rng, np.random.Generator):
        raise RandomPlatformError(f'rng: expected a numpy Generator, got {type(rng).__name__}')
    if isinstance(num_modules, bool) or not isinstance(num_modules, (int, np.integer)) \
            or not MIN_MODULES <= num_modules <= MAX_MODULES:
        raise RandomPlatformError(f'num_modules: expected an integer in [{MIN_MODULES}, '
                                  f'{MAX_MODULES}], got {num_modules!r}')
    last_reason = 'none drawn'
    for _ in range(MAX_DRAWS):
        candidate = _draw(rng, int(num_modules), modules, name or f'random-{num_modules}')
        reason = _rejection(candidate, modules)
        if reason is None:
            return candidate
        last_reason = reason
    raise RandomPlatformError(f'no valid platform with {num_modules} modules in {MAX_DRAWS} '
                              f'draws (last rejection: {last_reason})')


def _draw(rng: np.random.Generator, n: int, modules: ModuleSpec, name: str) -> dict:
    shape = 'box' if rng.random() < 0.5 else 'cylinder'
    half_x, half_y = rng.uniform(_min_half_width(n, modules), PAYLOAD_HALF_WIDTH_M[1], size=2)
    if shape == 'cylinder':
        half_y = half_x
    height = rng.uniform(*PAYLOAD_HEIGHT_M)
    size = [2 * half_x, 2 * half_y, height] if shape == 'box' else [2 * half_x, height]
    center = [rng.uniform(-1, 1) * PAYLOAD_CENTER_SHIFT * half_x,
              rng.uniform(-1, 1) * PAYLOAD_CENTER_SHIFT * half_y, 0.0]
    # Mount points on the rim at random angles; the module's x axis points outwards from the
    # mount to the rotor, its IMU sits at mount - mount_offset in module axes.
    spacing = 2 * np.pi / n
    jitter = MOUNT_ANGLE_JITTER * min(1.0, JITTER_FULL_UP_TO / n)
    angles = (rng.uniform(-np.pi, np.pi) + spacing * np.arange(n)
              + rng.uniform(-1, 1, size=n) * jitter * spacing)
    spins = ['cw'] * (n // 2) + ['ccw'] * (n - n // 2)
    rng.shuffle(spins)
    mount_offset = modules.propelling.mount_offset
    propelling = []
    for angle, spin in zip(angles, spins):
        rim = _rim_point(shape, half_x, half_y, angle)
        yaw = float(angle + rng.uniform(-1, 1) * MODULE_YAW_SPREAD_RAD)
        mount = np.array([rim[0], rim[1],
                          height / 2 + rng.uniform(-1, 1) * MOUNT_HEIGHT_SPREAD_M])
        cos_yaw, sin_yaw = np.cos(yaw), np.sin(yaw)
        offset_world = np.array([cos_yaw * mount_offset[0] - sin_yaw * mount_offset[1],
                                 sin_yaw * mount_offset[0] + cos_yaw * mount_offset[1],
                                 mount_offset[2]])
        imu = mount - offset_world
        propelling.append({'position': _rounded(imu), 'yaw': round(yaw, 4), 'spin': spin})
    control = {'position': _rounded([rng.uniform(-0.3, 0.3) * half_x,
                                     rng.uniform(-0.3, 0.3) * half_y, height / 2 + 0.015]),
               'yaw': round(float(rng.uniform(-np.pi, np.pi)), 4)}
    return {
        'name': name,
        'description': f'random platform: {n} propelling modules on a {shape} payload',
        'payload': {'mass': round(float(rng.uniform(*PAYLOAD_MASS_KG)), 3), 'shape': shape,
                    'size': _rounded(size), 'center': _rounded(center)},
        'control_module': control,
        'propelling_modules': propelling,
    }


def _min_half_width(n: int, modules: ModuleSpec) -> float:
    """Smallest payload half-width, m, whose rim takes ``n`` modules evenly spaced with their
    rotors ROTOR_CLEARANCE_M apart (the rotors sit the mount offset outside the rim): a user
    does not crowd 12 modules around a small payload. PAYLOAD_HALF_WIDTH_M[0] up to 8 modules."""
    rotor_radius = ROTOR_CLEARANCE_M / (2.0 * np.sin(np.pi / n))
    return float(np.clip(rotor_radius - abs(modules.propelling.mount_offset[0]),
                         *PAYLOAD_HALF_WIDTH_M))


def _rim_point(shape: str, half_x: float, half_y: float, angle: float) -> np.ndarray:
    """Where the ray from the payload's centre at ``angle`` (rad) leaves its outline, (2,) m."""
    direction = np.array([np.cos(angle), np.sin(angle)])
    if shape == 'cylinder':
        return half_x * direction
    scale = min(half_x / max(abs(direction[0]), 1e-9), half_y / max(abs(direction[1]), 1e-9))
    return scale * direction


def _rejection(candidate: dict, modules: ModuleSpec) -> Optional[str]:
    """Why ``candidate`` is not a flyable platform, or None."""
    rotors = np.array([m['position'][:2] for m in candidate['propelling_modules']])
    gaps = np.linalg.norm(rotors[:, None] - rotors[None], axis=2)
    np.fill_diagonal(gaps, np.inf)
    if gaps.min() < ROTOR_CLEARANCE_M:
        return f'rotors {gaps.min():.3f} m apart (< {ROTOR_CLEARANCE_M} m)'
    try:
        build_model(load_platform(candidate), modules)
    except PlatformError as err:
        return str(err)
    return None


def _rounded(values) -> list:
    return [round(float(v), 4) for v in values]
