"""Sim profiles: how far the simulated world departs from the controller's own model.

``ideal`` is the sim as it always was (thrust along body z, one motor lag, no aerodynamics, no
wind): every parameter zero, so the engine takes its original code path bit for bit. ``hardware``
adds what a real modular multirotor has (docs/sim_profiles.md gives each size and its source).
Profiles are YAML files in ``ufo_sim/config/sim_profiles/`` (or any path), every key required,
an unknown or missing key refused naming it.

A profile file has the sections below; units in the names' docstrings (SimProfile).
"""

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Mapping, Union

from ufo_common.core.yaml_files import load_yaml

from ufo_sim.core.platform import shipped_file

PROFILE_NAMES = ('ideal', 'hardware')
DEFAULT_PROFILE = 'hardware'    # the demo's, the sim node's and the experiments' (issue 9)


class SimProfileError(ValueError):
    """A profile file or name is bad; the message names the file and the key."""


@dataclass(frozen=True)
class RotorProfile:
    """drag_coefficient: blade-flapping / induced rotor drag k_H, N per (m/s) per sqrt(N): the
    H-force of rotor i is -k_H sqrt(T_i) v_perp (v_perp: the hub's airspeed across the rotor
    axis, m/s); inflow_sensitivity: kappa, 1: thrust T = T_0 (1 - kappa v_axial / v_h) with v_h
    = sqrt(T_0 / (2 rho A)) the hover induced velocity, m/s; disc_diameter: propeller diameter,
    m; thrust_curve_error: each module's real thrust / the assumed curve's, 1 + U(-e, e);
    axis_tilt_sigma: rotor-axis mounting tilt, rad, per body axis (x, y), Gaussian;
    time_constant_spread: each motor's time constant tau (1 + U(-s, s)), tau = SimConfig's."""
    drag_coefficient: float
    inflow_sensitivity: float
    disc_diameter: float
    thrust_curve_error: float
    axis_tilt_sigma: float
    time_constant_spread: float


@dataclass(frozen=True)
class BodyProfile:
    """drag_coefficient: C_d of the body and payload, 1, on the areas the platform's boxes
    project (payload + modules) per body axis; payload_cm_offset_sigma: the payload's real CM
    from its geometric centre, m, per axis, Gaussian; payload_inertia_spread: its own inertia
    (1 + U(-s, s)) times the uniform solid's; payload_mass_sigma: its mass (1 + N(0, s))."""
    drag_coefficient: float
    payload_cm_offset_sigma: float
    payload_inertia_spread: float
    payload_mass_sigma: float


@dataclass(frozen=True)
class BatteryProfile:
    """Each module has its own pack (the paper's 550 mAh per module). sag_over_pack: fraction of
    thrust at a constant command lost from full to empty; pack_seconds: s, a pack's endurance
    at reference_thrust, N, the charge used growing as (T_i / reference_thrust)^1.5 (rotor
    power, momentum theory); initial_charge_used_max: fraction, each pack starts U(0, max)
    used."""
    sag_over_pack: float
    pack_seconds: float
    reference_thrust: float
    initial_charge_used_max: float


@dataclass(frozen=True)
class WindProfile:
    """steady_speed: m/s, horizontal, direction drawn uniformly; sigma_horizontal and
    sigma_vertical: turbulence 1-sigma, m/s; length_horizontal and length_vertical: Dryden
    length scales L_u = L_v and L_w, m; advection_speed: m/s, the speed at which the frozen
    turbulence passes the vehicle (Taylor's hypothesis; at least the mean wind)."""
    steady_speed: float
    sigma_horizontal: float
    sigma_vertical: float
    length_horizontal: float
    length_vertical: float
    advection_speed: float


@dataclass(frozen=True)
class VibrationProfile:
    """White vibration noise on IMU samples while the rotors spin, 1-sigma per axis, at
    reference_thrust per rotor (scaling with the rotor's thrust: unbalance forces go as
    omega^2): module_accel, m/s^2, and module_gyro, rad/s, for each propelling module's IMU
    (under its rotor; the control module's with the rotors' mean); attitude_accel, m/s^2, and
    attitude_gyro, rad/s, for the flight controller's /ufo/imu (soft-mounted, filtered)."""
    module_accel: float
    module_gyro: float
    attitude_accel: float
    attitude_gyro: float
    reference_thrust: float


@dataclass(frozen=True)
class MocapProfile:
    """The rigid-body fit of the markers: fit_position_noise, m, added in quadrature to
    SimConfig's mocap position noise; fit_orientation_noise, rad, per axis. The radio link
    (sensors.MocapLinkModel; all zero: SimConfig's per-sample latency and independent drops):
    link_latency_min, link_latency_max, s, the range of the latency drawn once per run;
    link_jitter, s, each sample's extra delay U(0, jitter), delivered in order;
    burst_start_probability, per capture, and burst_mean_samples, captures: the loss bursts."""
    fit_position_noise: float
    fit_orientation_noise: float
    link_latency_min: float
    link_latency_max: float
    link_jitter: float
    burst_start_probability: float
    burst_mean_samples: float

    @property
    def has_link(self) -> bool:
        """True when the profile models the radio link (link_latency_max > 0)."""
        return self.link_latency_max > 0.0


_SECTIONS = {'rotor': RotorProfile, 'body': BodyProfile, 'battery': BatteryProfile,
             'wind': WindProfile, 'imu_vibration': VibrationProfile, 'mocap': MocapProfile}
# Keys that must be > 0 whenever the profile is not ideal (they divide).
_POSITIVE_WHEN_USED = {'rotor': ('disc_diameter',),
                       'battery': ('pack_seconds', 'reference_thrust'),
                       'wind': ('length_horizontal', 'length_vertical', 'advection_speed'),
                       'imu_vibration': ('reference_thrust',)}
_FRACTIONS = {'rotor': ('thrust_curve_error', 'time_constant_spread'),
              'body': ('payload_inertia_spread',),
              'battery': ('sag_over_pack', 'initial_charge_used_max'),
              'mocap': ('burst_start_probability',)}


@dataclass(frozen=True)
class SimProfile:
    """A whole profile: name and one dataclass per section (see the section classes)."""
    name: str
    rotor: RotorProfile
    body: BodyProfile
    battery: BatteryProfile
    wind: WindProfile
    imu_vibration: VibrationProfile
    mocap: MocapProfile

    @property
    def is_ideal(self) -> bool:
        """True when no effect is on (every value zero): the engine's original path."""
        return all(getattr(getattr(self, section), field.name) == 0.0
                   for section, cls in _SECTIONS.items() for field in fields(cls))


def profile_from_mapping(data, where: str) -> SimProfile:
    """SimProfile from a parsed profile document; SimProfileError naming ``where`` and the key."""
    if not isinstance(data, Mapping):
        raise SimProfileError(f'{where}: expected a mapping with keys name, '
                              f'{", ".join(_SECTIONS)}')
    allowed = {'name', *_SECTIONS}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise SimProfileError(f'{where}: unknown key(s) {unknown}; allowed {sorted(allowed)}')
    for key in ('name', *_SECTIONS):
        if key not in data:
            raise SimProfileError(f'{where}: {key}: missing')
    name = data['name']
    if not isinstance(name, str) or not name:
        raise SimProfileError(f'{where}: name: expected a non-empty string, got {name!r}')
    sections = {}
    for section, cls in _SECTIONS.items():
        values = data[section]
        if not isinstance(values, Mapping):
            raise SimProfileError(f'{where}: {section}: expected a mapping')
        names = [field.name for field in fields(cls)]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise SimProfileError(f'{where}: {section}: unknown key(s) {unknown}; allowed '
                                  f'{names}')
        parsed = {}
        for key in names:
            if key not in values:
                raise SimProfileError(f'{where}: {section}.{key}: missing')
            value = values[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0:
                raise SimProfileError(f'{where}: {section}.{key}: must be a finite number '
                                      f'>= 0, got {value!r}')
            parsed[key] = float(value)
        for key in _FRACTIONS.get(section, ()):
            if parsed[key] >= 1.0:
                raise SimProfileError(f'{where}: {section}.{key}: must be below 1, got '
                                      f'{parsed[key]}')
        sections[section] = cls(**parsed)
    profile = SimProfile(name=name, **sections)
    if not profile.is_ideal:
        for section, keys in _POSITIVE_WHEN_USED.items():
            for key in keys:
                if getattr(sections[section], key) <= 0.0:
                    raise SimProfileError(f'{where}: {section}.{key}: must be > 0')
        mocap = profile.mocap
        if mocap.has_link and mocap.link_latency_min > mocap.link_latency_max:
            raise SimProfileError(f'{where}: mocap.link_latency_min: must not exceed '
                                  f'mocap.link_latency_max ({mocap.link_latency_max}), got '
                                  f'{mocap.link_latency_min}')
        if mocap.has_link and mocap.burst_mean_samples < 1.0:
            raise SimProfileError(f'{where}: mocap.burst_mean_samples: must be >= 1 with a '
                                  f'link, got {mocap.burst_mean_samples}')
        if profile.wind.advection_speed < profile.wind.steady_speed:
            raise SimProfileError(f'{where}: wind.advection_speed: must be at least '
                                  f'wind.steady_speed ({profile.wind.steady_speed}), got '
                                  f'{profile.wind.advection_speed}')
    return profile


def profile_path(name: str) -> Path:
    """Path of the shipped profile ``name`` (ideal, hardware): the installed share dir of ufo_sim,
    else the source tree. SimProfileError for another name."""
    if name not in PROFILE_NAMES:
        raise SimProfileError(f'unknown sim profile {name!r}; use one of {PROFILE_NAMES} '
                              f'or a profile file path')
    path, candidates = shipped_file(('config', 'sim_profiles'), f'{name}.yaml')
    if path is not None:
        return path
    raise SimProfileError(f'profile {name!r}: no {name}.yaml in {[str(c) for c in candidates]}')


def load_sim_profile(source: Union[str, Path]) -> SimProfile:
    """The profile named ``source`` ('ideal', 'hardware') or in the YAML file at that path."""
    if isinstance(source, str) and source in PROFILE_NAMES:
        path = profile_path(source)
    else:
        path = Path(source)
        if not path.suffix:
            raise SimProfileError(f'unknown sim profile {str(source)!r}; use one of '
                                  f'{PROFILE_NAMES} or a profile file path')
    return profile_from_mapping(load_yaml(path, SimProfileError), str(path))
