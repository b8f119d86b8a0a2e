"""Scaled platforms: a random platform of the paper's modules, scaled to any mass.

:func:`scaled_vehicle` draws a random platform (:func:`ufo_sim.core.random_platform`) of the
paper's modules, then scales it and its modules to a total mass ``mass_kg`` by Froude scaling
(Kumar and Michael, "Opportunities and challenges with autonomous micro aerial vehicles", IJRR
31(11), 2012, sec. 2; Mulgaonkar et al., "Power and weight considerations in small, agile
quadrotors", SPIE 9083, 2014): with one length scale L (every length times L, the air and g
the same), mass and force scale as L^3, inertia as L^5, time as L^0.5 and velocity as L^0.5.
Froude scaling keeps the thrust-to-weight ratio of the paper's modules (max thrust / weight,
both ~L^3) and every acceleration, so a controller whose gains are in acceleration units flies
every size with the same gains; Mach scaling (tip speed kept) would make thrust ~L^2 and
small vehicles more agile than large ones, which is what real micro quads get from their
faster motors but not what a size-independent test of the controller wants.

What follows the law (the docstrings of each function give the exponents):
- the platform file: positions, payload size and CM (L), payload mass (L^3);
- the modules (MODULES.yaml): masses (L^3), inertias (L^5), CM and mount offsets, the drag
  torque ratio c = torque / thrust (L), max thrust (L^3), the payload guess (L^3); the arm
  length (mount to rotor, 0.115 m on the paper's modules) is the mount offset;
- the motor time constant (L^0.5) and each module's contact / drag box (L);
- the hardware profile's sizes that depend on scale (:func:`scaled_profile`).

A draw has 4 modules below HEXACOPTER_MASS_KG and 6 from it: a 0.03 kg vehicle is a
Crazyflie-class micro quad (L ~ 0.3: 4.6 cm propellers, 3.5 cm arms, 27 g Crazyflie 2.1 with
4.5 cm propellers and 4.6 cm arms), a 3 kg one a large hexacopter (L ~ 1.1-1.4: 7-9 inch
propellers). Units SI; frames as the platform file (z up).
"""

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np
from ufo_common.core.modules import ModuleSpec

from .platform import (MIN_ROTOR_SPACING_M, MODULE_BOX_HALF_EXTENTS, RigidBodyModel,
                       build_model, load_platform)
from .engine import SimConfig
from .profiles import SimProfile
from .random_platform import RandomPlatformError, random_platform

MIN_MASS_KG, MAX_MASS_KG = 0.01, 10.0     # the sizes the law is used for here
HEXACOPTER_MASS_KG = 1.0                  # 6 modules from this mass on, 4 below
SCALED_MASSES_KG = (0.03, 0.06, 0.12, 0.25, 0.5, 1.0, 2.0, 3.0)   # the campaign's vehicles


class ScaledPlatformError(ValueError):
    """Bad arguments of a scaled draw; the message names the argument."""


@dataclass(frozen=True, eq=False)
class ScaledVehicle:
    """One scaled vehicle. platform: the platform file mapping (load_platform reads it with
    ``min_rotor_spacing_m``); modules: its scaled ModuleSpec; model: its RigidBodyModel (the
    truth, module boxes scaled); length_scale: L, 1; motor_time_constant_s: s;
    min_rotor_spacing_m: m, the scaled spacing check."""
    platform: dict
    modules: ModuleSpec
    model: RigidBodyModel
    length_scale: float
    motor_time_constant_s: float
    min_rotor_spacing_m: float

    @property
    def mass_kg(self) -> float:
        return self.model.mass


def _checked_scale(length_scale: float) -> float:
    if isinstance(length_scale, bool) or not isinstance(length_scale, (int, float, np.floating)) \
            or not np.isfinite(length_scale) or length_scale <= 0.0:
        raise ScaledPlatformError(f'length_scale: expected a finite number > 0, got '
                                  f'{length_scale!r}')
    return float(length_scale)


def scaled_modules(modules: ModuleSpec, length_scale: float) -> ModuleSpec:
    """``modules`` Froude-scaled by ``length_scale`` L: masses and max thrust L^3, inertias
    L^5, offsets and the drag torque ratio (m) L, the payload guess L^3."""
    scale = _checked_scale(length_scale)
    mass, inertia = scale ** 3, scale ** 5
    control, propelling = modules.control, modules.propelling
    return replace(
        modules,
        control=replace(control, mass=control.mass * mass, inertia=control.inertia * inertia,
                        cm_offset=control.cm_offset * scale),
        propelling=replace(propelling, mass=propelling.mass * mass,
                           inertia=propelling.inertia * inertia,
                           cm_offset=propelling.cm_offset * scale,
                           mount_offset=propelling.mount_offset * scale,
                           drag_torque_ratio=propelling.drag_torque_ratio * scale,
                           max_thrust=propelling.max_thrust * mass),
        payload_mass_guess=(None if modules.payload_mass_guess is None
                            else modules.payload_mass_guess * mass),
        payload_mass_per_module=(None if modules.payload_mass_per_module is None
                                 else modules.payload_mass_per_module * mass))


def scaled_platform_file(platform: dict, length_scale: float) -> dict:
    """A platform file mapping with every position and size times L and the payload mass
    times L^3 (yaws and spins kept)."""
    scale = _checked_scale(length_scale)
    payload = platform['payload']

    def scaled(values):
        return [round(float(v) * scale, 6) for v in values]

    return {
        **platform,
        'payload': {**payload, 'mass': round(float(payload['mass']) * scale ** 3, 6),
                    'size': scaled(payload['size']), 'center': scaled(payload['center'])},
        'control_module': {**platform['control_module'],
                           'position': scaled(platform['control_module']['position'])},
        'propelling_modules': [{**module, 'position': scaled(module['position'])}
                               for module in platform['propelling_modules']],
    }


def scaled_profile(profile: SimProfile, length_scale: float) -> SimProfile:
    """The hardware profile's scale-dependent sizes for a vehicle Froude-scaled by L: rotor
    drag k_H times L (H = k_H sqrt(T) v: L^3 = k_H L^1.5 L^0.5), the propeller disc L, the
    payload's CM offset L, the thrust that the vibration and the battery drain are referred
    to L^3 (the same vibration in m/s^2 and the same drain at hover), the pack's endurance
    L^-0.5 (energy L^3 over hover power T v_h ~ L^3.5, momentum theory). The world (wind,
    mocap) and the fractions (curve errors, tilts, spreads, sag) are the same at every size;
    the body's drag areas follow from the scaled payload and module boxes (hardware.py)."""
    scale = _checked_scale(length_scale)
    rotor, battery, vibration = profile.rotor, profile.battery, profile.imu_vibration
    return replace(
        profile, name=f'{profile.name} x{scale:.3g}',
        rotor=replace(rotor, drag_coefficient=rotor.drag_coefficient * scale,
                      disc_diameter=rotor.disc_diameter * scale),
        body=replace(profile.body,
                     payload_cm_offset_sigma=profile.body.payload_cm_offset_sigma * scale),
        battery=replace(battery, reference_thrust=battery.reference_thrust * scale ** 3,
                        pack_seconds=battery.pack_seconds * scale ** -0.5),
        imu_vibration=replace(vibration, reference_thrust=vibration.reference_thrust
                              * scale ** 3))


def scaled_vehicle(rng: np.random.Generator, mass_kg: float, modules: ModuleSpec,
                   motor_time_constant_s: float, name: Optional[str] = None) -> ScaledVehicle:
    """A random platform of ``modules`` (the paper's) drawn with ``rng`` and Froude-scaled to
    the total mass ``mass_kg`` (MIN_MASS_KG..MAX_MASS_KG): 4 modules below HEXACOPTER_MASS_KG,
    6 from it. ``motor_time_constant_s``: the reference modules' motor lag, s (scaled L^0.5).
    ScaledPlatformError for a bad mass or time constant."""
    if isinstance(mass_kg, bool) or not isinstance(mass_kg, (int, float, np.floating)) \
            or not MIN_MASS_KG <= mass_kg <= MAX_MASS_KG:
        raise ScaledPlatformError(f'mass_kg: expected a number in [{MIN_MASS_KG}, '
                                  f'{MAX_MASS_KG}] kg, got {mass_kg!r}')
    if not np.isfinite(motor_time_constant_s) or motor_time_constant_s < 0.0:
        raise ScaledPlatformError(f'motor_time_constant_s: expected a finite number >= 0, got '
                                  f'{motor_time_constant_s!r}')
    num_modules = 4 if mass_kg < HEXACOPTER_MASS_KG else 6
    try:
        reference = random_platform(rng, num_modules, modules,
                                    name=name or f'scaled-{mass_kg:g}kg')
    except RandomPlatformError as err:
        raise ScaledPlatformError(str(err)) from None
    reference_mass = build_model(load_platform(reference), modules).mass
    scale = float((mass_kg / reference_mass) ** (1.0 / 3.0))
    platform = scaled_platform_file(reference, scale)
    platform['description'] = (f'{reference["description"]}, Froude-scaled by L = {scale:.3f} '
                               f'to {mass_kg:g} kg')
    small_modules = scaled_modules(modules, scale)
    spacing = MIN_ROTOR_SPACING_M * scale
    model = build_model(load_platform(platform, spacing), small_modules)
    model = replace(model, module_box_half_extents=np.asarray(MODULE_BOX_HALF_EXTENTS) * scale)
    return ScaledVehicle(platform, small_modules, model, scale,
                         motor_time_constant_s * scale ** 0.5, spacing)


def scaled_setup(seed: int, mass_kg: float, modules: ModuleSpec, sim_config: SimConfig):
    """(modules, model, sim_config) of the scaled vehicle of ``mass_kg`` drawn from ``seed``,
    with ``sim_config``'s motor lag and (non-ideal) profile scaled to it (scaled_profile)."""
    vehicle = scaled_vehicle(np.random.default_rng(seed), mass_kg, modules,
                             sim_config.motor_time_constant_s)
    profile = sim_config.profile
    if sim_config.hardware:
        profile = scaled_profile(profile, vehicle.length_scale)
    return vehicle.modules, vehicle.model, replace(
        sim_config, motor_time_constant_s=vehicle.motor_time_constant_s, profile=profile)
