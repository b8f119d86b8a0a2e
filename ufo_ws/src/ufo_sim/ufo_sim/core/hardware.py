"""The hardware sim profile's truth: per-module draws, the payload the calibration cannot know,
and a rigid body whose rotors have aerodynamics, their own curves, tilts, lags and batteries.

Everything here is used only when the profile is not ideal (ufo_sim.core.profiles); the ideal
profile runs physics.RigidBodySim unchanged. Units SI; body = control-module axes at the CM.
"""

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np
import pybullet

from ufo_common.core.rigid_body import configuration_matrix, parallel_axis
from ufo_sim.core.aero import (axial_airspeed, box_drag_areas, inflow_factor_unchecked,
                               parasitic_drag_unchecked, rotor_drag_unchecked)
from ufo_sim.core.physics import PhysicsError, RigidBodySim
from ufo_sim.core.platform import RigidBodyModel, payload_inertia
from ufo_sim.core.profiles import SimProfile


@dataclass(frozen=True, eq=False)
class HardwareDraw:
    """One run's hardware, drawn once. thrust_gains: (N,) real thrust / assumed curve, 1;
    rotor_axes: (N,3) unit thrust axes, body; time_constants_s: (N,) motor lags, s;
    initial_charge_used: (N,) fraction of each module's pack used at the start;
    payload_cm_offset: (3,) m, body, the payload's CM from its geometric centre;
    payload_inertia_factor, payload_mass_factor: its own inertia and mass / the uniform solid's."""
    thrust_gains: np.ndarray
    rotor_axes: np.ndarray
    time_constants_s: np.ndarray
    initial_charge_used: np.ndarray
    payload_cm_offset: np.ndarray
    payload_inertia_factor: float
    payload_mass_factor: float


def draw_hardware(profile: SimProfile, num_rotors: int, motor_time_constant_s: float,
                  rng: np.random.Generator) -> HardwareDraw:
    """The per-run draws of ``profile`` for ``num_rotors`` rotors around the nominal motor lag
    ``motor_time_constant_s`` (s), every draw from ``rng`` in a fixed order."""
    rotor, body = profile.rotor, profile.body
    gains = 1.0 + rng.uniform(-rotor.thrust_curve_error, rotor.thrust_curve_error, num_rotors)
    tilt = rng.normal(0.0, rotor.axis_tilt_sigma, (num_rotors, 2))          # rad about x, y
    axes = np.column_stack([np.sin(tilt[:, 1]), -np.sin(tilt[:, 0]), np.ones(num_rotors)])
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    taus = motor_time_constant_s * (1.0 + rng.uniform(-rotor.time_constant_spread,
                                                      rotor.time_constant_spread, num_rotors))
    charge = rng.uniform(0.0, profile.battery.initial_charge_used_max, num_rotors)
    offset = rng.normal(0.0, body.payload_cm_offset_sigma, 3)
    inertia_factor = 1.0 + rng.uniform(-body.payload_inertia_spread, body.payload_inertia_spread)
    # a payload lighter than 30 % of its nominal mass is not this payload any more
    mass_factor = max(0.3, 1.0 + rng.normal(0.0, body.payload_mass_sigma))
    return HardwareDraw(gains, axes, taus, charge, offset, float(inertia_factor),
                        float(mass_factor))


def perturb_payload(model: RigidBodyModel, cm_offset: np.ndarray, inertia_factor: float,
                    mass_factor: float) -> RigidBodyModel:
    """``model`` with its payload's mass scaled by ``mass_factor``, its CM moved by ``cm_offset``
    (3,) m (body) from the geometric centre and its own inertia scaled by ``inertia_factor``
    (a non-uniform payload): the truth's CM, inertia, CM-relative vectors and A follow. The
    geometry (collision shape, payload_center_cm = the geometric centre) stays."""
    cm_offset = np.asarray(cm_offset, dtype=float)
    payload = model.payload
    own = model.body_from_platform @ payload_inertia(payload) @ model.body_from_platform.T
    old_mass, new_mass = payload.mass, payload.mass * mass_factor
    centre = model.payload_center_cm                         # geometric centre from the old CM
    mass = model.mass - old_mass + new_mass
    shift = (new_mass * (centre + cm_offset) - old_mass * centre) / mass   # new CM, old CM frame
    inertia = (model.inertia - parallel_axis(own, old_mass, centre)
               + parallel_axis(own * mass_factor * inertia_factor, new_mass,
                                centre + cm_offset))
    inertia = parallel_axis(inertia, -mass, shift)          # about the new CM
    inertia = (inertia + inertia.T) / 2.0
    rotors = model.rotor_positions_cm - shift
    config_matrix = configuration_matrix(rotors, model.drag_torque_ratios, mass, inertia)
    return replace(
        model, mass=mass, cm_platform=model.cm_platform + model.body_from_platform.T @ shift,
        inertia=inertia, rotor_positions_cm=rotors, gc_from_cm=model.gc_from_cm - shift,
        config_matrix=config_matrix, module_cm_positions=model.module_cm_positions - shift,
        payload=replace(payload, mass=new_mass), payload_center_cm=centre - shift)


def body_drag_areas(model: RigidBodyModel, drag_coefficient: float) -> np.ndarray:
    """(3,) m^2, C_d A per body axis of the payload and the module boxes (an upper bound)."""
    payload = model.payload
    if payload.shape == 'cylinder':
        diameter, height = payload.size
        platform_faces = np.array([diameter * height, diameter * height,
                                   np.pi * diameter ** 2 / 4.0])
    else:
        x, y, z = payload.size
        platform_faces = np.array([y * z, x * z, x * y])
    # payload faces into body axes (a yaw: |R| mixes x and y, an upper bound for a box)
    payload_areas = drag_coefficient * np.abs(model.body_from_platform) @ platform_faces
    modules = np.tile(model.module_box_half_extents, (model.num_rotors + 1, 1))
    return payload_areas + box_drag_areas(modules, drag_coefficient)


def _cross_into(a_x, a_y, a_z, b_x, b_y, b_z, out_x, out_y, out_z) -> None:
    """a x b on columns: each argument a (N,) array or a float, out_* (N,) arrays written in
    place. np.cross's products and differences in its order, so bit for bit the same, without
    its axis handling (it cost a third of a hardware physics step on these small arrays)."""
    np.subtract(a_y * b_z, a_z * b_y, out=out_x)
    np.subtract(a_z * b_x, a_x * b_z, out=out_y)
    np.subtract(a_x * b_y, a_y * b_x, out=out_z)


class HardwareRigidBodySim(RigidBodySim):
    """RigidBodySim whose rotors are hardware-like (docs/sim_profiles.md): per rotor i, each
    physics step, the motor state m_i lags the command with its own tau_i; the thrust is
    T_i = g_i * b_i * m_i * inflow_i (g_i: curve gain, b_i = 1 - sag * charge used: its pack,
    inflow_i: aero.inflow_thrust_factor of the hub's axial airspeed) along its tilted axis n_i,
    plus the rotor drag H_i at the hub and the drag torque c_i T_i n_i; the body has parasitic
    drag through the CM. Airspeeds are relative to the wind set by :meth:`set_wind`.

    model, dt: as RigidBodySim; profile: the (non-ideal) SimProfile; draw: its HardwareDraw.
    """

    def __init__(self, model: RigidBodyModel, dt: float, profile: SimProfile,
                 draw: HardwareDraw):
        super().__init__(model, dt, float(np.mean(draw.time_constants_s)))
        taus = np.asarray(draw.time_constants_s, dtype=float)
        if taus.shape != (model.num_rotors,) or not np.all(np.isfinite(taus)) \
                or np.any(taus < 0.0):
            raise PhysicsError(f'draw.time_constants_s: expected {model.num_rotors} numbers '
                               f'>= 0, got {taus}')
        self._lag_gains = np.where(taus > 0.0, 1.0 - np.exp(-self.dt / np.maximum(taus, 1e-12)),
                                   1.0)
        principal_from_body = self._body_from_principal.T
        self._rotors_p = model.rotor_positions_cm @ principal_from_body.T    # (N,3) principal
        self._rotor_columns = tuple(self._rotors_p.T.copy())                 # x, y, z: (N,) each
        self._axes_p = np.asarray(draw.rotor_axes) @ principal_from_body.T
        self._gains = np.asarray(draw.thrust_gains, dtype=float)
        self._drag_ratios = np.asarray(model.drag_torque_ratios, dtype=float)
        self._drag_areas_body = body_drag_areas(model, profile.body.drag_coefficient)
        self._disc_area = np.pi * profile.rotor.disc_diameter ** 2 / 4.0
        self._rotor = profile.rotor
        self._battery = profile.battery
        self._charge_used = np.asarray(draw.initial_charge_used, dtype=float).copy()
        self._wind = np.zeros(3)
        self._real_thrust = np.zeros(model.num_rotors)

    @property
    def applied_thrust(self) -> np.ndarray:
        """(N,) N, the rotors' real thrusts after the last step (curve, battery, inflow)."""
        return self._real_thrust.copy()

    @property
    def battery_factors(self) -> np.ndarray:
        """(N,) thrust at a constant command / thrust with full packs, now."""
        return 1.0 - self._battery.sag_over_pack * self._charge_used

    def set_wind(self, velocity: np.ndarray) -> None:
        """The wind (3,) m/s, world ENU, for the following steps."""
        velocity = np.asarray(velocity, dtype=float)
        if velocity.shape != (3,) or not np.all(np.isfinite(velocity)):
            raise PhysicsError(f'wind: expected 3 finite numbers, got {velocity}')
        self._wind = velocity

    def step(self, thrust_cmd: np.ndarray, num_steps: int = 1,
             world_force: Optional[np.ndarray] = None,
             body_torque: Optional[np.ndarray] = None) -> None:
        """As RigidBodySim.step (same arguments), with the hardware rotors and body drag."""
        command = np.clip(self._checked_thrust(thrust_cmd, 'thrust_cmd'), 0.0, self._max_thrust)
        if not isinstance(num_steps, (int, np.integer)) or num_steps < 0:
            raise PhysicsError(f'num_steps: expected an integer >= 0, got {num_steps!r}')
        client, body = self._client, self._body
        gust = None if world_force is None or not np.any(world_force) else \
            [float(v) for v in world_force]
        body_from_principal = self._body_from_principal
        knock = (np.zeros(3) if body_torque is None
                 else body_from_principal.T @ np.asarray(body_torque, float))
        rotor, battery = self._rotor, self._battery
        discharge = self.dt / battery.pack_seconds
        # The loop's constants and bound methods once: it runs physics_rate_hz times a second
        # of sim on 3-vectors and (N,) arrays, where each lookup and wrapper costs as much as
        # the arithmetic. The arithmetic itself is the formulas' (same operations, same order).
        principal_from_body = body_from_principal.T
        rotors_p, axes_p, lag_gains, gains = self._rotors_p, self._axes_p, self._lag_gains, \
            self._gains
        rotors_x, rotors_y, rotors_z = self._rotor_columns
        drag_ratios, drag_areas, wind = self._drag_ratios, self._drag_areas_body, self._wind
        sag, reference_thrust = battery.sag_over_pack, battery.reference_thrust
        disc_area, inflow_sensitivity = self._disc_area, rotor.inflow_sensitivity
        rotor_drag_coefficient = rotor.drag_coefficient
        motor, charge_used, thrust = self._thrust, self._charge_used, self._real_thrust
        base_pose, base_velocity = pybullet.getBasePositionAndOrientation, \
            pybullet.getBaseVelocity
        matrix_from_quaternion = pybullet.getMatrixFromQuaternion
        apply_force, apply_torque = pybullet.applyExternalForce, pybullet.applyExternalTorque
        step_simulation, link_frame = pybullet.stepSimulation, pybullet.LINK_FRAME
        origin = [0.0, 0.0, 0.0]
        array = np.array
        # scratch (N,3) arrays for the cross products, their columns as views: each step's
        # hub and moments are new arrays computed from them at once
        cross, moments = np.empty(rotors_p.shape), np.empty(rotors_p.shape)
        cross_x, cross_y, cross_z = cross.T
        moment_x, moment_y, moment_z = moments.T
        for k in range(num_steps):
            # the client id positional: pybullet's keyword parsing costs more than these calls
            position, q_world_principal = base_pose(body, client)
            linear, angular = base_velocity(body, client)
            principal_from_world = array(matrix_from_quaternion(
                q_world_principal, client)).reshape(3, 3).T
            airspeed = principal_from_world @ (array(linear) - wind)
            rates = principal_from_world @ array(angular)
            motor = motor + lag_gains * (command - motor)
            static = gains * (1.0 - sag * charge_used) * motor     # battery_factors
            # hub = airspeed + rates x rotors_p, on the columns
            _cross_into(*rates.tolist(), rotors_x, rotors_y, rotors_z, cross_x, cross_y,
                        cross_z)
            hub = airspeed + cross                                                  # (N,3)
            axial = axial_airspeed(hub, axes_p)
            # the aero formulas unchecked: their arrays are this loop's own
            thrust = static * inflow_factor_unchecked(axial, static, disc_area,
                                                      inflow_sensitivity)
            rotor_forces = (thrust[:, None] * axes_p
                            + rotor_drag_unchecked(hub, thrust, axes_p, rotor_drag_coefficient,
                                                   axial))
            drag = principal_from_body @ parasitic_drag_unchecked(
                body_from_principal @ airspeed, drag_areas)
            force = rotor_forces.sum(axis=0) + drag
            # rotors_p x rotor_forces, on the columns
            _cross_into(rotors_x, rotors_y, rotors_z, *rotor_forces.T, moment_x, moment_y,
                        moment_z)
            torque = moments.sum(axis=0) + (drag_ratios * thrust) @ axes_p + knock
            # power ~ T^1.5 (momentum theory): a pack lasts pack_seconds at reference_thrust
            charge_used = np.minimum(
                1.0, charge_used + (thrust / reference_thrust) ** 1.5 * discharge)
            if gust is not None:
                apply_force(body, -1, gust, position, pybullet.WORLD_FRAME, client)
            apply_force(body, -1, force.tolist(), origin, link_frame, client)
            apply_torque(body, -1, torque.tolist(), link_frame, client)
            if k == num_steps - 1:
                self._velocity_before = (linear, angular)
            step_simulation(client)
        self._thrust, self._charge_used, self._real_thrust = motor, charge_used, thrust
        if num_steps:
            self._velocity_after = pybullet.getBaseVelocity(body, physicsClientId=client)
