"""controller: the adaptive geometric flight controller node (paper Section V).

Thin node around ufo_control.core: converts /ufo/imu, /ufo/mocap/pose and /ufo/config_matrix to
arrays, runs one control step per /ufo/imu sample (150 Hz) and the adaptation every
``control_rate / adaptation_rate`` steps (25 Hz of sample time), and publishes /ufo/rotor_thrusts
stamped with the IMU sample it answers (the sim's lockstep waits for exactly that stamp).

Modes: disarmed -> armed (arm service: needs an A-hat, mocap and IMU) -> takeoff -> hover ->
landing -> disarmed (automatically once landed). Every /ufo/imu sample is answered; the thrusts are
zero unless flying.

Position feedback (``position_source``): ``filter`` (default) fuses the delayed mocap with the
control module's accelerometer and predicts over the latency (core.position_filter). The paper had
no position filter; ``mocap`` is its way (a line fit through the latest mocap samples), kept for
comparison. In our sim the paper's hover gains are unstable with its 100-300 ms of mocap latency
without the filter (the horizontal loop s^3 + 4 s^2 + 16 s + 32 has a damping ratio of 0.21 at
3.6 rad/s; 100 ms of delay takes the rest).

Failsafe (mocap stale for ``mocap_timeout`` s while flying): the vehicle lands where it is. The
filter dead-reckons its position on the IMU alone, the landing segment starts from there, and the
motors stop ``failsafe.disarm_after`` s after the landing segment ends, whatever the mocap does
meanwhile.
"""

import math

import numpy as np
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger
from ufo_estimation.node_support import float_range, int_range, run_node, sensor_qos
from ufo_msgs.msg import (
    ConfigurationMatrix,
    ControllerState,
    FlatSetpoint,
    RotorThrusts,
)

from ufo_control.core.controller import (
    AdaptiveGeometricController,
    ControllerGains,
    ControllerInputError,
    SingularConfigurationError,
    VehicleState,
)
from ufo_control.core.position_filter import InertialMocapFilter, NoMocapError
from ufo_control.core.rotation import quaternion_to_matrix
from ufo_control.core.state_estimation import MocapTracker
from ufo_control.core.trajectory import HoverMission

GAIN_NAMES = ('k_d', 'k_p', 'k', 'k_z', 'k_phi', 'k_theta', 'k_psi',
              'lambda_z', 'lambda_phi', 'lambda_theta', 'lambda_psi')

CONFIG_MATRIX_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL)
# A reliable writer drops what falls out of its history before a slow reader (a recorder on a
# loaded machine) acknowledged it: keep 1.3 s at 150 Hz.
OUTPUT_QOS = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)



def stamp_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class ControllerNode(Node):

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        gain_defaults = ControllerGains.hover()
        for name in GAIN_NAMES:
            self.declare_parameter(f'gains.{name}', float(getattr(gain_defaults, name)),
                                   float_range(f'controller gain {name} (paper Table '
                                               f'"Controller gains")', 0.0, 1000.0))
        self.declare_parameter('control_rate', 150.0, float_range(
            'rate of /ufo/imu that clocks the control step, Hz', 10.0, 1000.0))
        self.declare_parameter('adaptation_rate', 25.0, float_range(
            'rate of the A-hat update (eqn.adaptivelaw), Hz; 0 disables adaptation', 0.0, 1000.0))
        self.declare_parameter('mocap_timeout', 0.5, float_range(
            'mocap older than this (s, since capture) triggers the failsafe landing', 0.05, 10.0))
        self.declare_parameter('mocap_velocity_window', 5, int_range(
            'position_source mocap: samples in the velocity line fit', 2, 100))
        self.declare_parameter('mocap_latency_compensation', False, ParameterDescriptor(
            description='position_source mocap: extrapolate the line fit to the IMU time'))
        self.declare_parameter('sensor_reliability', 'best_effort', ParameterDescriptor(
            description='QoS reliability of the /ufo/imu and /ufo/mocap/pose subscriptions: '
                        'best_effort (matches every driver) or reliable (nothing lost from the '
                        'sim: a lockstep run repeats exactly)'))
        self.declare_parameter('position_source', 'filter', ParameterDescriptor(
            description='filter: mocap fused with the IMU over the latency; mocap: the paper '
                        '(line fit through the delayed mocap)'))
        self.declare_parameter('mission.takeoff_duration', 5.0, float_range(
            'take-off segment duration, s', 0.5, 60.0))
        self.declare_parameter('mission.landing_duration', 6.0, float_range(
            'landing segment duration, s', 0.5, 60.0))
        self.declare_parameter('mission.hover_position', [0.0, 0.0, 0.8], ParameterDescriptor(
            description='hover setpoint after take-off, world ENU, m'))
        self.declare_parameter('failsafe.disarm_after', 1.0, float_range(
            'motors stop this long after the failsafe landing segment ends, s', 0.0, 30.0))
        self.declare_parameter('state_divider', 3, int_range(
            'publish /ufo/controller/state and /ufo/setpoint every n-th step', 1, 1000))

        self._gains = ControllerGains.from_mapping(
            {name: self.get_parameter(f'gains.{name}').value for name in GAIN_NAMES})
        control_rate = self.get_parameter('control_rate').value
        adaptation_rate = self.get_parameter('adaptation_rate').value
        self._adapt_every = (max(1, round(control_rate / adaptation_rate))
                             if adaptation_rate > 0 else 0)
        self._adapt_dt = self._adapt_every / control_rate if self._adapt_every else 0.0
        self._mocap_timeout = self.get_parameter('mocap_timeout').value
        self._state_divider = max(1, self.get_parameter('state_divider').value)
        self._disarm_after = self.get_parameter('failsafe.disarm_after').value
        self._position_source = self.get_parameter('position_source').value
        if self._position_source not in ('filter', 'mocap'):
            raise ValueError(f"position_source: 'filter' or 'mocap', got "
                             f"{self._position_source!r}")
        self._filter = InertialMocapFilter()
        self._tracker = MocapTracker(
            window=self.get_parameter('mocap_velocity_window').value,
            max_age_s=self._mocap_timeout,
            latency_compensation=self.get_parameter('mocap_latency_compensation').value)
        self._mission = HoverMission(
            takeoff_duration_s=self.get_parameter('mission.takeoff_duration').value,
            landing_duration_s=self.get_parameter('mission.landing_duration').value,
            hover_position=np.asarray(self.get_parameter('mission.hover_position').value, float))

        self._controller = None          # AdaptiveGeometricController once an A-hat arrived
        self._num_rotors = 0
        self._mode = 'disarmed'
        self._steps = 0
        self._last_imu_time = None
        self._last_command = None        # RotorThrusts answering the newest /ufo/imu sample
        self._failsafe_end = None
        self._last_state = None          # the VehicleState of the newest control step
        self.failsafe_count = 0

        self._thrust_pub = self.create_publisher(RotorThrusts, '/ufo/rotor_thrusts', OUTPUT_QOS)
        self._state_pub = self.create_publisher(ControllerState, '/ufo/controller/state',
                                                 OUTPUT_QOS)
        self._setpoint_pub = self.create_publisher(FlatSetpoint, '/ufo/setpoint', OUTPUT_QOS)
        sensors = sensor_qos(self.get_parameter('sensor_reliability').value, depth=10)
        self.create_subscription(Imu, '/ufo/imu', self._on_imu, sensors)
        self.create_subscription(PoseStamped, '/ufo/mocap/pose', self._on_mocap, sensors)
        self.create_subscription(ConfigurationMatrix, '/ufo/config_matrix', self._on_config,
                                 CONFIG_MATRIX_QOS)
        self.create_service(Trigger, '/ufo/arm', self._on_arm)
        self.create_service(Trigger, '/ufo/disarm', self._on_disarm)
        self.create_service(Trigger, '/ufo/takeoff', self._on_takeoff)
        self.create_service(Trigger, '/ufo/land', self._on_land)

    # --- inputs -------------------------------------------------------------------------------
    def _on_config(self, msg: ConfigurationMatrix) -> None:
        n = msg.num_rotors
        a_hat = np.asarray(msg.matrix, dtype=float)
        max_thrust = np.asarray(msg.max_thrust, dtype=float)
        if n < 4 or a_hat.size != 4 * n or max_thrust.size != n \
                or not np.all(np.isfinite(a_hat)) or not np.all(max_thrust > 0):
            self.get_logger().error(
                f'/ufo/config_matrix rejected: num_rotors={n}, {a_hat.size} matrix elements '
                f'(need 4 x N, finite), {max_thrust.size} max_thrust values (need N, > 0)')
            return
        if self._mode not in ('disarmed', 'armed'):
            self.get_logger().warning('/ufo/config_matrix ignored: a new A-hat is taken only '
                                      'on the ground')
            return
        try:
            self._controller = AdaptiveGeometricController(
                self._gains, a_hat.reshape(4, n), max_thrust)
        except SingularConfigurationError as err:
            self.get_logger().error(f'/ufo/config_matrix rejected: {err}')
            return
        self._num_rotors = n
        self.get_logger().info(f'A-hat received: {n} rotors, mass {msg.mass:.3f} kg')

    def _on_mocap(self, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        stamp, position = stamp_seconds(msg.header.stamp), np.array([p.x, p.y, p.z])
        if self._tracker.add(stamp, position, np.array([q.x, q.y, q.z, q.w])):
            self._filter.add_mocap(stamp, position)

    def _on_imu(self, msg: Imu) -> None:
        t = stamp_seconds(msg.header.stamp)
        if self._last_imu_time is not None and t <= self._last_imu_time:
            # A repeated sample (the sim resends a tick it got no answer for): answer it again.
            if self._last_command is not None and t == self._last_imu_time:
                self._thrust_pub.publish(self._last_command)
            return
        q, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
        try:
            rotation = quaternion_to_matrix(q.x, q.y, q.z, q.w)
        except ValueError:
            rotation = None
        omega = np.array([w.x, w.y, w.z])
        accel = np.array([a.x, a.y, a.z])
        if rotation is None or not np.all(np.isfinite(omega)) or not np.all(np.isfinite(accel)):
            self.get_logger().warning('/ufo/imu sample with a non-finite or invalid value '
                                      'dropped', throttle_duration_sec=1.0)
            return
        self._last_imu_time = t
        self._filter.add_imu(t, rotation, accel)
        thrust = np.zeros(self._num_rotors)
        step = None
        setpoint = None
        if self._mode in ('takeoff', 'hover', 'landing', 'failsafe'):
            setpoint = self._mission.sample(t)
            try:
                step = self._controller.step(self._vehicle_state(t, rotation, omega), setpoint)
            except (ControllerInputError, NoMocapError) as err:
                self.get_logger().error(f'control step impossible ({err}): motors stopped, '
                                        f'disarmed')
                self._mode = 'disarmed'
            else:
                thrust = step.thrust
                self._steps += 1
                if self._adapt_every and self._steps % self._adapt_every == 0 \
                        and self._mode != 'failsafe':
                    self._adapt()
                self._advance_mode(t)
        if not np.all(np.isfinite(thrust)):
            self.get_logger().error('non-finite thrust computed: motors stopped, disarmed')
            self._mode = 'disarmed'
            thrust = np.zeros(self._num_rotors)
        command = RotorThrusts()
        command.header.stamp = msg.header.stamp
        command.header.frame_id = 'base_link'
        command.thrust = thrust.tolist()
        self._thrust_pub.publish(command)
        self._last_command = command
        if step is not None and self._steps % self._state_divider == 0:
            self._publish_state(msg.header.stamp, t, step, setpoint, thrust)

    # --- state and modes ----------------------------------------------------------------------
    def _position_velocity(self, t: float):
        if self._position_source == 'filter' or self._mode == 'failsafe':
            return self._filter.estimate(t)
        position, velocity, _ = self._tracker.estimate(t)
        return position, velocity

    def _vehicle_state(self, t, rotation, omega) -> VehicleState:
        if self._mode != 'failsafe' and self._tracker.is_stale(t, self._mocap_timeout):
            self._enter_failsafe(t)
        position, velocity = self._position_velocity(t)
        self._last_state = VehicleState(position=position, velocity=velocity, rotation=rotation,
                                        angular_velocity=omega)
        return self._last_state

    def _adapt(self) -> None:
        try:
            self._controller.adapt(self._adapt_dt)
        except SingularConfigurationError as err:
            self.get_logger().warning(f'adaptation step skipped, A-hat kept: {err}',
                                      throttle_duration_sec=1.0)

    def _enter_failsafe(self, t: float) -> None:
        self.get_logger().error(f'mocap stale ({self._filter.age(t):.2f} s): failsafe landing '
                                f'by dead reckoning')
        self.failsafe_count += 1
        self._mode = 'failsafe'
        self._mission.land(t, self._filter.estimate(t)[0])
        self._failsafe_end = t + self._mission.landing_duration_s + self._disarm_after

    def _advance_mode(self, t: float) -> None:
        phase = self._mission.phase(t)
        if self._mode == 'failsafe':
            if t >= self._failsafe_end:
                self.get_logger().warning('failsafe landing finished: disarmed')
                self._mode = 'disarmed'
        elif phase == 'landed':
            self.get_logger().info('landed: disarmed')
            self._mode = 'disarmed'
        elif phase in ('takeoff', 'hover', 'landing'):
            self._mode = phase

    def _publish_state(self, stamp, t, step, setpoint, thrust) -> None:
        state = ControllerState()
        state.header.stamp = stamp
        state.header.frame_id = 'world'
        state.mode = self._mode
        state.s = step.s.tolist()
        state.v_s = float(step.v_s)
        age = self._filter.age(t)
        position, velocity = self._last_state.position, self._last_state.velocity
        state.position_error = (position - setpoint.position).tolist()
        state.velocity_error = (velocity - setpoint.velocity).tolist()
        state.yaw_error = float(step.yaw_error)
        state.a_hat = self._controller.a_hat.ravel().tolist()
        state.thrust = thrust.tolist()
        state.mocap_age = float(age)
        self._state_pub.publish(state)
        sp = FlatSetpoint()
        sp.header = state.header
        for field in ('position', 'velocity', 'acceleration', 'jerk', 'snap'):
            vector = getattr(setpoint, field)
            target = getattr(sp, field)
            target.x, target.y, target.z = (float(v) for v in vector)
        sp.yaw = float(setpoint.yaw)
        sp.yaw_rate = float(setpoint.yaw_rate)
        self._setpoint_pub.publish(sp)

    # --- services -----------------------------------------------------------------------------
    def _now(self) -> float:
        return self._last_imu_time if self._last_imu_time is not None else math.nan

    def _on_arm(self, _request, response):
        now = self._now()
        if self._controller is None:
            response.success, response.message = False, (
                'refused: no A-hat on /ufo/config_matrix yet (run the calibration first)')
        elif self._mode != 'disarmed':
            response.success, response.message = False, f'refused: already {self._mode}'
        elif not math.isfinite(now):
            response.success, response.message = False, 'refused: no /ufo/imu sample yet'
        elif self._tracker.is_stale(now, self._mocap_timeout):
            response.success, response.message = False, (
                'refused: no fresh /ufo/mocap/pose (the controller needs position feedback)')
        else:
            self._mode = 'armed'
            self._controller.reset_accumulator()
            response.success, response.message = True, 'armed'
        self.get_logger().info(f'arm: {response.message}')
        return response

    def _on_disarm(self, _request, response):
        self._mode = 'disarmed'
        response.success, response.message = True, 'disarmed: motors stopped'
        self.get_logger().info(response.message)
        return response

    def _on_takeoff(self, _request, response):
        if self._mode != 'armed':
            response.success, response.message = False, f'refused: {self._mode}, not armed'
        else:
            now = self._now()
            position, _ = self._position_velocity(now)
            self._mission.takeoff(now, position, yaw=0.0)
            self._mode = 'takeoff'
            response.success, response.message = True, (
                f'taking off from [{position[0]:.2f}, {position[1]:.2f}, {position[2]:.2f}] m')
        self.get_logger().info(f'takeoff: {response.message}')
        return response

    def _on_land(self, _request, response):
        if self._mode not in ('takeoff', 'hover'):
            response.success, response.message = False, f'refused: {self._mode}, not flying'
        else:
            now = self._now()
            self._mission.land(now, self._position_velocity(now)[0])
            self._mode = 'landing'
            response.success, response.message = True, 'landing'
        self.get_logger().info(f'land: {response.message}')
        return response


def main(args=None):
    run_node('controller', ControllerNode, args)


if __name__ == '__main__':
    main()
