"""The sim node in-process over real DDS: lockstep, sensor streams, pause and resume, bad input."""

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger
from ufo_msgs.msg import RotorThrusts

from ufo_sim.core.faults import FaultFileError
from ufo_sim.core.platform import hover_thrust
from ufo_sim.core.profiles import SimProfileError, profile_path
from ufo_sim.sim_node import SimNode


class ControllerStandIn(Node):
    """Answers every /ufo/imu with a fixed thrust, as the controller does in lockstep."""

    def __init__(self, thrust, resume_at=None):
        super().__init__('sim_test_controller')
        self.thrust = list(thrust)
        self.pub = self.create_publisher(RotorThrusts, '/ufo/rotor_thrusts', 10)
        self.counts = {'imu': 0, 'module': 0, 'mocap': 0, 'truth': 0}
        self.clock = 0.0
        self.truth_z = []
        self.mocap_lag = []
        self.resume_at = resume_at
        self.resume_future = None
        self.resume_client = self.create_client(Trigger, '/ufo/sim/resume')
        self.create_subscription(Imu, '/ufo/imu', self._on_imu, 10)
        for i in range(5):
            self.create_subscription(Imu, f'/ufo/module_{i}/imu', self._on_module, 50)
        self.create_subscription(PoseStamped, '/ufo/mocap/pose', self._on_mocap, 10)
        self.create_subscription(Odometry, '/ufo/sim/ground_truth', self._on_truth, 10)
        self.create_subscription(Clock, '/clock', self._on_clock, 10)

    def _on_imu(self, msg):
        self.counts['imu'] += 1
        command = RotorThrusts()
        command.header.stamp = msg.header.stamp
        command.thrust = self.thrust
        self.pub.publish(command)

    def _on_module(self, msg):
        assert msg.orientation_covariance[0] == -1.0
        self.counts['module'] += 1

    def _on_mocap(self, msg):
        self.counts['mocap'] += 1
        self.mocap_lag.append(self.clock - (msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9))

    def _on_truth(self, msg):
        self.counts['truth'] += 1
        self.truth_z.append(msg.pose.pose.position.z)

    def _on_clock(self, msg):
        self.clock = msg.clock.sec + msg.clock.nanosec * 1e-9
        if self.resume_at is not None and self.clock >= self.resume_at - 1e-9 \
                and self.resume_future is None:
            self.resume_future = self.resume_client.call_async(Trigger.Request())


def run_sim(thrust_for, duration=2.0, resume_at=None, **overrides):
    rclpy.init()
    try:
        params = [Parameter('platform', value='A'), Parameter('calibration_seconds', value=0.0),
                  Parameter('duration', value=duration)]
        params += [Parameter(k, value=v) for k, v in overrides.items()]
        sim = SimNode(parameter_overrides=params)
        stand_in = ControllerStandIn(thrust_for(sim.model), resume_at)
        executor = SingleThreadedExecutor()
        executor.add_node(sim)
        executor.add_node(stand_in)
        sim.run(executor)
        for _ in range(20):
            executor.spin_once(timeout_sec=0.01)
        return sim, stand_in
    finally:
        rclpy.shutdown()


def test_lockstep_advances_one_tick_per_command_and_streams_every_sensor():
    sim, stand_in = run_sim(lambda model: np.zeros(4), duration=2.0, module_imus_in_flight=True)
    assert sim.engine.time_s == pytest.approx(2.0, abs=1e-6)
    # 150 Hz for 2 s plus the sample at t = 2 s; every tick sent once and answered once
    assert stand_in.counts['imu'] == 301
    assert sim.commands_received == 301
    assert stand_in.counts['module'] >= 0.95 * 5 * 200  # five IMUs at 100 Hz
    assert 0.8 * 75 * 1.7 < stand_in.counts['mocap'] < 75 * 2.0
    lag = np.array(stand_in.mocap_lag)
    assert np.all(lag > 0.09) and np.all(lag < 0.32)  # the paper's 100-300 ms
    assert stand_in.counts['truth'] >= 95             # 50 Hz
    assert np.ptp(stand_in.truth_z[10:]) < 0.005      # at rest on the ground with no thrust


def test_module_imus_stream_only_during_calibration_by_default():
    sim, stand_in = run_sim(lambda model: np.zeros(4), duration=2.0, calibration_seconds=1.0,
                            still_seconds=0.5)
    assert 0.9 * 5 * 100 <= stand_in.counts['module'] <= 5 * 101   # 1 s of the 2 s


def test_hover_thrust_lifts_off_the_ground():
    sim, stand_in = run_sim(lambda model: 1.3 * hover_thrust(model), duration=1.5)
    assert stand_in.truth_z[-1] > stand_in.truth_z[0] + 0.1


def test_pause_holds_time_until_resume():
    sim, stand_in = run_sim(lambda model: np.zeros(4), duration=1.0, resume_at=0.5,
                            pause_times=[0.5])
    assert stand_in.resume_future is not None and stand_in.resume_future.done()
    assert sim.engine.time_s == pytest.approx(1.0, abs=1e-6)


def test_a_thrust_array_of_the_wrong_length_is_not_applied():
    sim, stand_in = run_sim(lambda model: [6.5, 6.5, 6.5], duration=1.0)
    assert sim.engine.time_s == pytest.approx(1.0, abs=1e-6)
    assert np.ptp(stand_in.truth_z[5:]) < 0.005       # motors stayed off


def test_a_fault_file_withholds_imu_ticks_and_the_newest_command_keeps_flying(tmp_path):
    path = tmp_path / 'faults.yaml'
    path.write_text('faults:\n  - {type: imu_stale, start: 0.5, duration: 0.5}\n')
    sim, stand_in = run_sim(lambda model: 1.3 * hover_thrust(model), duration=1.5,
                            faults_file=str(path), takeoff_time=0.0)
    assert sim.engine.time_s == pytest.approx(1.5, abs=1e-6)
    # 226 ticks, 75 of them without /ufo/imu: no answer awaited, none sent
    assert stand_in.counts['imu'] == 226 - 75
    assert sim.commands_received == 226 - 75
    assert stand_in.truth_z[-1] > stand_in.truth_z[0] + 0.1     # the held command lifted it


def test_a_bad_fault_file_is_refused_naming_the_key(tmp_path):
    path = tmp_path / 'faults.yaml'
    path.write_text('faults:\n  - {type: force, start: 0.5, force: [1.0, 2.0]}\n')
    rclpy.init()
    try:
        with pytest.raises(FaultFileError, match=r'faults\[0\]\.force: expected 3 numbers'):
            SimNode(parameter_overrides=[Parameter('platform', value='A'),
                                         Parameter('faults_file', value=str(path))])
    finally:
        rclpy.shutdown()


def test_the_profile_parameter_picks_the_sim_profile_and_a_bad_file_is_refused(tmp_path):
    path = tmp_path / 'windy.yaml'
    path.write_text(profile_path('hardware').read_text().replace('steady_speed', 'steady'))
    rclpy.init()
    try:
        default = SimNode(parameter_overrides=[Parameter('platform', value='A')])
        ideal = SimNode(parameter_overrides=[Parameter('platform', value='A'),
                                             Parameter('profile', value='ideal')])
        assert default.engine.config.profile.name == 'hardware'
        assert default.engine.config.hardware and default.engine.hardware_draw is not None
        assert ideal.engine.config.profile.name == 'ideal' and not ideal.engine.config.hardware
        assert ideal.engine.hardware_draw is None
        with pytest.raises(SimProfileError,
                           match=r"windy.yaml: wind: unknown key\(s\) \['steady'\]"):
            SimNode(parameter_overrides=[Parameter('platform', value='A'),
                                         Parameter('profile', value=str(path))])
    finally:
        rclpy.shutdown()
