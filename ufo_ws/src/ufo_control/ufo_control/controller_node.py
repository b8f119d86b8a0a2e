"""controller: the adaptive geometric flight controller node (paper Section V).

Thin node around ufo_control.core.flight.FlightStack (modes, mission, position feedback,
control, adaptation and failsafe; its docstring has the details): converts /ufo/imu,
/ufo/mocap/pose and /ufo/config_matrix to arrays, runs one step per /ufo/imu sample (150 Hz) and
publishes /ufo/rotor_thrusts stamped with the IMU sample it answers (the sim's lockstep waits for
exactly that stamp), /ufo/controller/state and /ufo/setpoint. The services /ufo/arm, /ufo/disarm,
/ufo/takeoff and /ufo/land are the stack's commands.

The supervisor (core.supervisor): every flight event goes to /ufo/flight_events and the log;
/diagnostics (diagnostic_msgs/DiagnosticArray, 1 Hz of the node clock) shows its state (mocap
age and counts, IMU age, tilt, mode, the last decision). A timer on the node clock (sim time
under use_sim_time) calls FlightStack.watchdog and publishes its thrusts while /ufo/imu is stale
in flight: the hover trim held, then zeros. The watchdog's time is the newest IMU stamp plus
the node-clock time since that sample arrived, so an offset between the IMU's clock and the
node's (a driver stamping on its own clock) cannot make a fresh stream look stale.

In our sim the paper's hover gains are unstable with its 100-300 ms of mocap latency without the
position filter (the horizontal loop s^3 + 4 s^2 + 16 s + 32 has a damping ratio of 0.21 at
3.6 rad/s; 100 ms of delay takes the rest): position_source 'filter' is the default, 'mocap' the
paper's way, kept for comparison.
"""

import math
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger
from ufo_common.core.arrays import float64_field
from ufo_common.core.parameters import nested, parameter
from ufo_common.node_support import (RELIABILITY, declare_config, log_at, run_node,
                                     watch_config)
from ufo_common.qos import topic_qos
from ufo_common.topics import (ARM, CONFIG_MATRIX, CONTROLLER_STATE, DEFAULT_NAMESPACE,
                               DIAGNOSTICS, DISARM, FLIGHT_EVENTS, IMU, LAND, MOCAP_POSE,
                               ROTOR_THRUSTS, SETPOINT, TAKEOFF)
from ufo_msgs.msg import (
    ConfigurationMatrix,
    ControllerState,
    FlatSetpoint,
    FlightEvent,
    RotorThrusts,
)

from ufo_control.core.flight import (ConfigMatrixRejected, FlightConfig, FlightEvent as Event,
                                     FlightStack)
from ufo_common.core.rotation import quaternion_to_matrix
from ufo_common.core.stamps import stamp_seconds



# QoS from the contract (ufo_common.topics): the outputs keep 200 (a reliable writer drops what
# falls out of its history before a slow reader, a recorder on a loaded machine, acknowledged
# it: 1.3 s at 150 Hz); the flight events keep their last 100 for a reader that joins late.
WATCHDOG_PERIOD_S = 0.02        # node clock; well below supervisor.imu_stale (0.1 s)
LATE_PERIODS = 3                # IMU periods without a sample before the node sends the trim
DIAGNOSTICS_PERIOD_S = 1.0


@dataclass(frozen=True)
class ControllerNodeConfig:
    """The controller node's parameters: the flight stack's (FlightConfig, same names) and the
    node's own. Runtime changes (``ros2 param set``): the flight stack's while disarmed
    (FlightStack.reconfigure says when not), state_divider at any time; control_rate and
    sensor_reliability are read-only (the IMU rate and the subscriptions' QoS are fixed)."""
    flight: FlightConfig = nested(FlightConfig, prefix='')
    sensor_reliability: str = parameter(
        'best_effort', choices=tuple(RELIABILITY), read_only=True,
        description=f'QoS reliability of the {IMU.name} and {MOCAP_POSE.name} subscriptions: '
                    'best_effort matches every driver; reliable loses nothing from the sim (a '
                    'lockstep run repeats exactly)')
    state_divider: int = parameter(
        3, low=1, high=1000,
        description=f'publish {CONTROLLER_STATE.name} and {SETPOINT.name} every n-th step '
                    f'(3: 50 Hz)')


class ControllerNode(Node):

    def __init__(self, **kwargs):
        super().__init__('controller', namespace=kwargs.pop('namespace', DEFAULT_NAMESPACE),
                         **kwargs)
        config = declare_config(self, ControllerNodeConfig)
        self._state_divider = config.state_divider
        self._flight = FlightStack(config.flight)
        watch_config(self, ControllerNodeConfig, self._reconfigure)
        self._last_command = None        # RotorThrusts answering the newest /ufo/imu sample
        self._command_msg = RotorThrusts()
        self._command_msg.header.frame_id = 'base_link'
        self._state_msg, self._setpoint_msg = ControllerState(), FlatSetpoint()
        self._state_msg.header.frame_id = self._setpoint_msg.header.frame_id = 'world'
        self._imu_arrival_ns = None      # node clock when the newest /ufo/imu sample was taken
        self._command_listeners = []     # in-process readers handed every command (hand_off)

        self._thrust_pub = self.create_publisher(RotorThrusts, ROTOR_THRUSTS.name,
                                                 topic_qos(ROTOR_THRUSTS))
        self._state_pub = self.create_publisher(ControllerState, CONTROLLER_STATE.name,
                                                topic_qos(CONTROLLER_STATE))
        self._setpoint_pub = self.create_publisher(FlatSetpoint, SETPOINT.name,
                                                   topic_qos(SETPOINT))
        self._event_pub = self.create_publisher(FlightEvent, FLIGHT_EVENTS.name,
                                                topic_qos(FLIGHT_EVENTS))
        reliability = config.sensor_reliability
        self._imu_sub = self.create_subscription(Imu, IMU.name, self._on_imu,
                                                 topic_qos(IMU, reliability))
        self._mocap_sub = self.create_subscription(PoseStamped, MOCAP_POSE.name, self._on_mocap,
                                                   topic_qos(MOCAP_POSE, reliability))
        self._config_sub = self.create_subscription(ConfigurationMatrix, CONFIG_MATRIX.name,
                                                    self._on_config, topic_qos(CONFIG_MATRIX))
        for service, command in ((ARM, self._flight.arm), (DISARM, self._flight.disarm),
                                 (TAKEOFF, self._flight.takeoff), (LAND, self._flight.land)):
            self.create_service(Trigger, service.name, self._command(service.name, command))
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS.name,
                                               topic_qos(DIAGNOSTICS))
        self.create_timer(WATCHDOG_PERIOD_S, self._watch_imu)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)

    def _reconfigure(self, config: ControllerNodeConfig, names: tuple):
        """A runtime parameter change: None when applied, else the reason it is refused."""
        if config.flight != self._flight.config:
            refusal = self._flight.reconfigure(config.flight)
            if refusal:
                return refusal
        self._state_divider = config.state_divider
        self.get_logger().info(f'parameters changed: {", ".join(names)}')
        return None

    @property
    def failsafe_count(self) -> int:
        return self._flight.failsafe_count

    @property
    def hand_off_topics(self) -> tuple:
        """The resolved /ufo/imu, /ufo/mocap/pose and /ufo/rotor_thrusts names the node reads
        and writes (the in-process hand-off connects it to a sim with the same three)."""
        return (self._imu_sub.topic_name, self._mocap_sub.topic_name,
                self._thrust_pub.topic_name)

    def hand_off_sensors(self):
        """In-process hand-off (sim_graph): drops the /ufo/imu and /ufo/mocap/pose
        subscriptions and returns (on_mocap, on_imu), the callbacks the in-process sim calls
        with each message it publishes instead (the topics stay on DDS for every other
        reader)."""
        self.destroy_subscription(self._imu_sub)
        self.destroy_subscription(self._mocap_sub)
        return self._on_mocap, self._on_imu

    def add_command_listener(self, listener) -> None:
        """``listener(msg)`` is called with every /ufo/rotor_thrusts message right after its
        publication (sim_graph's in-process hand-off to the sim)."""
        self._command_listeners.append(listener)

    def _send_command(self, msg: RotorThrusts) -> None:
        self._thrust_pub.publish(msg)
        for listener in self._command_listeners:
            listener(msg)

    # --- inputs -------------------------------------------------------------------------------
    def _on_config(self, msg: ConfigurationMatrix) -> None:
        n = msg.num_rotors
        try:
            if len(msg.matrix) != 4 * n:
                raise ConfigMatrixRejected(f'num_rotors={n} with {len(msg.matrix)} matrix '
                                           f'elements (need 4 x N)')
            self._flight.set_config_matrix(np.reshape(msg.matrix, (4, n)), msg.max_thrust)
        except ConfigMatrixRejected as err:
            self.get_logger().error(f'{self._config_sub.topic_name} rejected: {err}')
            return
        self.get_logger().info(f'A-hat received: {n} rotors, mass {msg.mass:.3f} kg')

    def _on_mocap(self, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        self._flight.add_mocap(stamp_seconds(msg.header.stamp), np.array([p.x, p.y, p.z]),
                               np.array([q.x, q.y, q.z, q.w]))

    def _on_imu(self, msg: Imu) -> None:
        t = stamp_seconds(msg.header.stamp)
        last = self._flight.last_imu_time
        if last is not None and t <= last:
            # A repeated sample (the sim resends a tick it got no answer for): answer it again.
            if self._last_command is not None and t == last:
                self._send_command(self._last_command)
            return
        q, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
        try:
            rotation = quaternion_to_matrix(q.x, q.y, q.z, q.w)
        except ValueError:
            rotation = None
        omega = np.array([w.x, w.y, w.z])
        accel = np.array([a.x, a.y, a.z])
        if rotation is None or not all(map(math.isfinite, (*omega, *accel))):
            self.get_logger().warning(f'{self._imu_sub.topic_name} sample with a non-finite or '
                                      f'invalid value dropped', throttle_duration_sec=1.0)
            return
        out = self._flight.step(t, rotation, omega, accel)
        self._imu_arrival_ns = self.get_clock().now().nanoseconds
        for event in out.events:
            self._report(event, msg.header.stamp)
        command = self._command_msg     # publish serialises it: one object, refilled
        # copied, not shared: a sample handed over in process (hand_off) is refilled by the sim
        command.header.stamp.sec = msg.header.stamp.sec
        command.header.stamp.nanosec = msg.header.stamp.nanosec
        command.thrust = float64_field(out.thrust)
        self._send_command(command)
        self._last_command = command
        if out.step is not None and self._flight.steps % self._state_divider == 0:
            self._publish_state(msg.header.stamp, t, out)

    def _watch_imu(self) -> None:
        """Answer a stale /ufo/imu in flight (FlightStack.watchdog): hold, then zeros."""
        if self._imu_arrival_ns is None:
            return
        now = self.get_clock().now()
        since_imu = (now.nanoseconds - self._imu_arrival_ns) * 1e-9
        out = self._flight.watchdog(self._flight.last_imu_time + since_imu)
        stamp = now.to_msg()
        for event in out.events:
            self._report(event, stamp)
        # The trim replaces the last command as soon as a sample is clearly late (each IMU
        # period the last command is held costs 1-2 cm); a timer tick between two on-time
        # samples sees up to one period, so "late" here is LATE_PERIODS of them.
        late = since_imu > LATE_PERIODS / self._flight.config.control_rate_hz
        if self._flight.imu_watchdog_active or (late and self._flight.holding_trim):
            command = RotorThrusts()
            command.header.stamp = stamp
            command.header.frame_id = 'base_link'
            command.thrust = out.thrust.tolist()
            self._send_command(command)

    def _publish_diagnostics(self) -> None:
        now = self.get_clock().now()
        since_imu = (math.nan if self._imu_arrival_ns is None
                     else (now.nanoseconds - self._imu_arrival_ns) * 1e-9)
        health = self._flight.health(self._flight.last_imu_time + since_imu
                                     if self._imu_arrival_ns is not None else math.nan)
        diag = DiagnosticStatus()
        diag.name = 'controller: flight supervisor'
        diag.hardware_id = 'ufo'
        mode = health['mode']
        if mode == 'failsafe' or self._flight.imu_watchdog_active:
            diag.level = DiagnosticStatus.ERROR
            diag.message = f'{mode}: {health["last_decision"]}'
        elif mode != 'disarmed' and not health['mocap_age_s'] < \
                self._flight.config.supervisor.mocap_timeout_s:
            diag.level = DiagnosticStatus.WARN
            diag.message = f'{mode}: no fresh mocap'
        else:
            diag.level = DiagnosticStatus.OK
            diag.message = mode
        diag.values = [KeyValue(key=key, value=(f'{value:.3f}' if isinstance(value, float)
                                                and not math.isnan(value) else str(value)))
                       for key, value in health.items()]
        array = DiagnosticArray()
        array.header.stamp = now.to_msg()
        array.status = [diag]
        self._diag_pub.publish(array)

    def _publish_state(self, stamp, t, out) -> None:
        step, setpoint = out.step, out.setpoint
        state = self._state_msg         # refilled, as the command: publish serialises at once
        state.header.stamp = stamp
        state.mode = self._flight.mode
        # fixed-size fields take float64 ndarrays as they are (lists: a check per element)
        state.s = np.asarray(step.s, dtype=float)
        state.v_s = float(step.v_s)
        state.position_error = out.state.position - setpoint.position
        state.velocity_error = out.state.velocity - setpoint.velocity
        state.yaw_error = float(step.yaw_error)
        state.a_hat = float64_field(self._flight.controller.a_hat)
        state.thrust = float64_field(out.thrust)
        state.mocap_age = float(self._flight.mocap_age(t))
        self._state_pub.publish(state)
        sp = self._setpoint_msg
        sp.header.stamp = stamp
        for name in ('position', 'velocity', 'acceleration', 'jerk', 'snap'):
            vector = getattr(setpoint, name)
            target = getattr(sp, name)
            target.x, target.y, target.z = (float(v) for v in vector)
        sp.yaw = float(setpoint.yaw)
        sp.yaw_rate = float(setpoint.yaw_rate)
        self._setpoint_pub.publish(sp)

    def _report(self, event: Event, stamp) -> None:
        """Log a flight event and publish it on /ufo/flight_events."""
        log_at(self.get_logger(), event.level, event.message)
        msg = FlightEvent()
        msg.header.stamp = stamp
        msg.header.frame_id = 'base_link'
        msg.kind, msg.level, msg.message = event.kind, event.level, event.message
        self._event_pub.publish(msg)

    # --- services -----------------------------------------------------------------------------
    def _command(self, name: str, command):
        def handle(_request, response):
            response.success, response.message = command()
            event = (Event('command', 'info', f'{name}: {response.message}') if response.success
                     else Event('refusal', 'warning', f'{name}: {response.message}'))
            self._report(event, self._last_command.header.stamp if self._last_command
                         else self.get_clock().now().to_msg())
            return response
        return handle


def main(args=None):
    run_node('controller', ControllerNode, args)


if __name__ == '__main__':
    main()
