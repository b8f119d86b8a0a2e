"""PyBullet rigid body of one platform: rotor thrusts with first-order motor lag, drag torque and a
ground plane. No GUI; each instance owns its own PyBullet client.

PyBullet's base frame here is the body's principal-axes frame at the CM (PyBullet needs a diagonal
inertia); this module converts to and from the body frame (control-module axes, at the CM) so
callers never see it. Thrust acts along body z at each rotor; the drag torque sum(c_i T_i) about
body z (eqn.stateAprime).
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np
import pybullet
from ufo_common.core.constants import GRAVITY
from ufo_common.core.rotation import matrix_to_quaternion

from ufo_sim.core.platform import RigidBodyModel

DEFAULT_DT = 1.0 / 1200.0                 # s
GROUND_FRICTION = 0.8


class PhysicsError(ValueError):
    """Bad physics arguments; the message names the argument."""


@dataclass(frozen=True, eq=False)
class RigidBodyState:
    """True state. position (3,) CM, m, world ENU; quaternion (4,) xyzw world-from-body; rotation
    (3,3) world-from-body; velocity (3,) CM, m/s, world; angular_velocity (3,) rad/s, body;
    acceleration (3,) CM, m/s^2, world, and angular_acceleration (3,) rad/s^2, body: finite
    differences over the last physics step (they include contact forces)."""
    position: np.ndarray
    quaternion: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    acceleration: np.ndarray
    angular_acceleration: np.ndarray


class RigidBodySim:
    """One platform as a single PyBullet rigid body resting on a ground plane (z = 0).

    model: RigidBodyModel (the truth); dt: fixed physics step, s; motor_time_constant_s:
    first-order lag of each rotor's thrust, s (0: none). Use as a context manager or call close().
    The body starts level at rest on the ground at the world origin.
    """

    def __init__(self, model: RigidBodyModel, dt: float = DEFAULT_DT,
                 motor_time_constant_s: float = 0.03):
        if not isinstance(model, RigidBodyModel):
            raise PhysicsError('model: expected a RigidBodyModel (platform.build_model)')
        if not np.isfinite(dt) or dt <= 0.0:
            raise PhysicsError(f'dt: must be positive, got {dt}')
        if not np.isfinite(motor_time_constant_s) or motor_time_constant_s < 0.0:
            raise PhysicsError(f'motor_time_constant_s: must be >= 0, got {motor_time_constant_s}')
        self.model = model
        self.dt = float(dt)
        # Exact discretisation of dT/dt = (cmd - T) / tau for a command held over one step.
        self._lag_gain = (1.0 - np.exp(-dt / motor_time_constant_s)
                          if motor_time_constant_s > 0.0 else 1.0)
        values, vectors = np.linalg.eigh(model.inertia)
        self._principal_inertia = values
        if np.linalg.det(vectors) < 0.0:
            vectors[:, 0] = -vectors[:, 0]
        self._body_from_principal = vectors               # columns: principal axes, body coords
        q_body_principal = matrix_to_quaternion(vectors)
        self._q_body_principal = q_body_principal.tolist()
        self._q_principal_body = (q_body_principal * [-1.0, -1.0, -1.0, 1.0]).tolist()
        # Thrust direction and the torque per unit rotor thrust (A_u rows 2-4), principal axes.
        rotors = model.rotor_positions_cm
        torque_matrix = np.vstack([rotors[:, 1], -rotors[:, 0], model.drag_torque_ratios])
        self._torque_matrix = vectors.T @ torque_matrix
        self._thrust_axis = vectors.T @ np.array([0.0, 0.0, 1.0])
        self._thrust = np.zeros(model.num_rotors)
        self._max_thrust = np.asarray(model.max_thrust)

        self._client = pybullet.connect(pybullet.DIRECT)
        client = self._client
        pybullet.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=client)
        pybullet.setPhysicsEngineParameter(fixedTimeStep=self.dt, numSubSteps=1,
                                           physicsClientId=client)
        plane = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=client)
        self._ground = pybullet.createMultiBody(0.0, plane, physicsClientId=client)
        pybullet.changeDynamics(self._ground, -1, lateralFriction=GROUND_FRICTION,
                                physicsClientId=client)
        self.resting_cm_height = self._lowest_point_below_cm()
        self._body = pybullet.createMultiBody(
            baseMass=model.mass, baseCollisionShapeIndex=self._collision_shape(),
            basePosition=[0.0, 0.0, self.resting_cm_height],
            baseOrientation=self._q_body_principal, physicsClientId=client)
        # PyBullet's default damping (0.04) would be a drag the model does not have.
        pybullet.changeDynamics(self._body, -1, localInertiaDiagonal=values.tolist(),
                                linearDamping=0.0, angularDamping=0.0,
                                lateralFriction=GROUND_FRICTION, physicsClientId=client)
        self._velocity_before = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self._velocity_after = self._velocity_before

    # --- geometry ---------------------------------------------------------------------------
    def _lowest_point_below_cm(self) -> float:
        """Height of the CM above the ground when level and touching it, m."""
        payload = self.model.payload
        payload_bottom = self.model.payload_center_cm[2] - payload.size[-1] / 2.0
        module_bottoms = (self.model.module_cm_positions[:, 2]
                          - self.model.module_box_half_extents[2])
        return float(-min(payload_bottom, module_bottoms.min()))

    def _collision_shape(self) -> int:
        """Compound shape in the principal frame: the payload plus a small box per module."""
        to_principal = self._body_from_principal.T
        payload = self.model.payload
        payload_rotation = to_principal @ self.model.body_from_platform
        shape_types = [pybullet.GEOM_CYLINDER if payload.shape == 'cylinder' else pybullet.GEOM_BOX]
        radii = [payload.size[0] / 2.0]
        lengths = [payload.size[1] if payload.shape == 'cylinder' else 0.0]
        half_extents = [[0.0] * 3 if payload.shape == 'cylinder' else (payload.size / 2.0).tolist()]
        positions = [(to_principal @ self.model.payload_center_cm).tolist()]
        orientations = [matrix_to_quaternion(payload_rotation).tolist()]
        for cm, rotation in zip(self.model.module_cm_positions, self.model.imu_rotations):
            shape_types.append(pybullet.GEOM_BOX)
            radii.append(0.0)
            lengths.append(0.0)
            half_extents.append(self.model.module_box_half_extents.tolist())
            positions.append((to_principal @ cm).tolist())
            orientations.append(matrix_to_quaternion(to_principal @ rotation).tolist())
        return pybullet.createCollisionShapeArray(
            shapeTypes=shape_types, radii=radii, lengths=lengths, halfExtents=half_extents,
            collisionFramePositions=positions, collisionFrameOrientations=orientations,
            physicsClientId=self._client)

    # --- lifecycle ----------------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if self._client is not None:
            pybullet.disconnect(physicsClientId=self._client)
            self._client = None

    def __enter__(self) -> 'RigidBodySim':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        # A forgotten close() must not leak a PyBullet client (they are limited per process).
        if getattr(self, '_client', None) is not None and pybullet.isConnected(self._client):
            self.close()

    # --- commands -----------------------------------------------------------------------------
    @property
    def applied_thrust(self) -> np.ndarray:
        """(N,) current lagged rotor thrusts, N."""
        return self._thrust.copy()

    def reset_motors(self, thrust: np.ndarray) -> None:
        """Set the lagged rotor thrusts (N,) N directly (clipped to [0, max_thrust])."""
        self._thrust = np.clip(self._checked_thrust(thrust, 'thrust'), 0.0, self._max_thrust)

    def _checked_thrust(self, thrust, name: str) -> np.ndarray:
        thrust = np.asarray(thrust, dtype=float)
        if thrust.shape != self._thrust.shape:
            raise PhysicsError(f'{name}: expected shape {self._thrust.shape}, got {thrust.shape}')
        if not np.all(np.isfinite(thrust)):
            bad = int(np.flatnonzero(~np.isfinite(thrust))[0])
            raise PhysicsError(f'{name}[{bad}]: must be finite, got {thrust[bad]}')
        return thrust

    def set_kinematic(self, position: np.ndarray, quaternion: np.ndarray,
                      velocity: np.ndarray = (0.0, 0.0, 0.0),
                      angular_velocity: np.ndarray = (0.0, 0.0, 0.0)) -> None:
        """Place the body: CM position (3,) m world; quaternion (4,) xyzw world-from-body;
        velocity (3,) m/s world; angular_velocity (3,) rad/s body. The finite-difference
        accelerations restart at zero."""
        values = {}
        for name, value, shape in (('position', position, (3,)), ('quaternion', quaternion, (4,)),
                                   ('velocity', velocity, (3,)),
                                   ('angular_velocity', angular_velocity, (3,))):
            value = np.asarray(value, dtype=float)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise PhysicsError(f'{name}: expected {shape[0]} finite numbers, got {value}')
            values[name] = value
        norm = np.linalg.norm(values['quaternion'])
        if abs(norm - 1.0) > 1e-6:
            raise PhysicsError(f'quaternion: must be unit length, got norm {norm}')
        client = self._client
        _, q_world_principal = pybullet.multiplyTransforms(
            [0.0, 0.0, 0.0], values['quaternion'].tolist(),
            [0.0, 0.0, 0.0], self._q_body_principal, physicsClientId=client)
        rotation = np.array(pybullet.getMatrixFromQuaternion(values['quaternion'].tolist(),
                                                             physicsClientId=client)).reshape(3, 3)
        pybullet.resetBasePositionAndOrientation(self._body, values['position'].tolist(),
                                                 q_world_principal, physicsClientId=client)
        linear = values['velocity'].tolist()
        angular = (rotation @ values['angular_velocity']).tolist()
        pybullet.resetBaseVelocity(self._body, linear, angular, physicsClientId=client)
        self._velocity_before = self._velocity_after = (tuple(linear), tuple(angular))

    def set_mass_factor(self, factor: float) -> None:
        """Total mass and inertia ``factor`` times the model's (a payload change that keeps the
        CM and the mass distribution's shape: every part's density scaled alike)."""
        if not np.isfinite(factor) or factor <= 0.0:
            raise PhysicsError(f'factor: must be positive, got {factor}')
        pybullet.changeDynamics(self._body, -1, mass=self.model.mass * factor,
                                localInertiaDiagonal=(self._principal_inertia * factor).tolist(),
                                physicsClientId=self._client)

    def step(self, thrust_cmd: np.ndarray, num_steps: int = 1,
             world_force: Optional[np.ndarray] = None,
             body_torque: Optional[np.ndarray] = None) -> None:
        """Advance ``num_steps`` physics steps holding the rotor command (N,) N: each step the
        command is clipped to [0, max_thrust], lagged, and applied as thrust along body z at the
        rotors plus the drag torque about body z. ``world_force`` (3,) N, world ENU: an external
        force through the CM during these steps (a gust; None: none). ``body_torque`` (3,) N m,
        body FLU: an external torque about the CM during these steps (a knock; None: none).

        The rotors give the wrench of eqn.stateAprime; PyBullet integrates the full rigid body
        (eqn.positions, eqn.rotationmatrix and the w x I w term that eqn.thrusttorquesimplified
        drops near hover), so the sim holds what the controller's model simplifies."""
        command = np.clip(self._checked_thrust(thrust_cmd, 'thrust_cmd'), 0.0, self._max_thrust)
        if not isinstance(num_steps, (int, np.integer)) or num_steps < 0:
            raise PhysicsError(f'num_steps: expected an integer >= 0, got {num_steps!r}')
        if num_steps == 0:
            return
        # The lag under a held command in closed form: T_k = cmd + (T_0 - cmd) (1 - gain)^k,
        # so the whole run's forces and torques come from two matrix products.
        decay = (1.0 - self._lag_gain) ** np.arange(1, num_steps + 1)
        thrusts = command + np.outer(decay, self._thrust - command)          # (steps, N)
        forces = np.outer(thrusts.sum(axis=1), self._thrust_axis).tolist()
        torques = thrusts @ self._torque_matrix.T
        if body_torque is not None and np.any(body_torque):
            torques = torques + self._body_from_principal.T @ np.asarray(body_torque, float)
        torques = torques.tolist()
        client, body = self._client, self._body
        origin = [0.0, 0.0, 0.0]
        apply_force, apply_torque = pybullet.applyExternalForce, pybullet.applyExternalTorque
        link_frame = pybullet.LINK_FRAME
        gust = None if world_force is None or not np.any(world_force) else \
            [float(v) for v in world_force]
        # the client id positional: pybullet's keyword parsing costs more than these calls
        for k in range(num_steps):
            if gust is not None:
                cm, _ = pybullet.getBasePositionAndOrientation(body, client)
                apply_force(body, -1, gust, cm, pybullet.WORLD_FRAME, client)
            # LINK_FRAME = principal axes at the CM: the force acts through the CM and the
            # rotors' moments go into the torque (verified numerically in test_engine.py).
            apply_force(body, -1, forces[k], origin, link_frame, client)
            apply_torque(body, -1, torques[k], link_frame, client)
            if k == num_steps - 1:
                self._velocity_before = pybullet.getBaseVelocity(body, client)
            pybullet.stepSimulation(client)
        self._thrust = thrusts[-1]
        self._velocity_after = pybullet.getBaseVelocity(body, physicsClientId=client)

    # --- state --------------------------------------------------------------------------------
    def state(self) -> RigidBodyState:
        """The true state now (see :class:`RigidBodyState`)."""
        client = self._client
        # the client id positional, as in step
        position, q_world_principal = pybullet.getBasePositionAndOrientation(self._body, client)
        _, q_world_body = pybullet.multiplyTransforms(
            [0.0, 0.0, 0.0], q_world_principal, [0.0, 0.0, 0.0], self._q_principal_body, client)
        rotation = np.array(pybullet.getMatrixFromQuaternion(q_world_body, client)).reshape(3, 3)
        (v0, w0), (v1, w1) = self._velocity_before, self._velocity_after
        velocity = np.array(v1)
        angular_world = np.array(w1)
        return RigidBodyState(
            position=np.array(position), quaternion=np.array(q_world_body), rotation=rotation,
            velocity=velocity, angular_velocity=rotation.T @ angular_world,
            acceleration=(velocity - v0) / self.dt,
            angular_acceleration=rotation.T @ (angular_world - w0) / self.dt)
