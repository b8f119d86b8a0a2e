"""One default per parameter: the config dataclass is its home.

A deployable params file (ufo_bringup/config/*.yaml) may name only parameters its node declares,
and holds only what differs from the dataclass defaults; a node declares exactly its dataclass's
parameters with their defaults (built by node_support.declare_config, never by hand). Each
checker is shown to fail on a hand-edited copy; the shipped configuration flies what it flew
before the defaults moved into the dataclasses.
"""

import dataclasses
import re
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from ufo_common.core.parameters import config_from_parameters, parameter_table
from ufo_common.core.yaml_files import load_node_parameters
from ufo_common.node_support import parameter_descriptor
from ufo_control.controller_node import ControllerNode, ControllerNodeConfig
from ufo_control.core.flight import FlightConfig
from ufo_control.core.se3_controller import Se3Gains
from ufo_estimation.calibration_node import CalibrationNode, CalibrationNodeConfig
from ufo_estimation.core.aggregator import AlignerConfig
from ufo_estimation.imu_aggregator_node import ImuAggregatorConfig, ImuAggregatorNode
from ufo_hardware.imu_driver_node import ImuDriverConfig
from ufo_hardware.px4_check_node import Px4CheckConfig
from ufo_hardware.mavlink_bridge_node import MavlinkBridgeConfig
from ufo_sim.recorder_node import RecorderConfig
from ufo_sim.sim_node import SimNodeConfig

SRC = Path(__file__).resolve().parents[1] / 'ufo_ws' / 'src'
CONFIG = SRC / 'ufo_bringup' / 'config'
# params file -> (node, its config dataclass, the files loaded before it)
PARAMS_FILES = {
    'controller.yaml': ('controller', ControllerNodeConfig, ()),
    'controller_trajectory.yaml': ('controller', ControllerNodeConfig, ('controller.yaml',)),
    'calibration.yaml': ('calibration', CalibrationNodeConfig, ()),
    'imu_aggregator.yaml': ('imu_aggregator', ImuAggregatorConfig, ()),
    'imu_driver.yaml': ('imu_driver', ImuDriverConfig, ()),
    'mavlink_bridge.yaml': ('mavlink_bridge', MavlinkBridgeConfig, ()),
    'sim.yaml': ('sim', SimNodeConfig, ()),
}
# Every rclpy node has these; no config declares them.
RCLPY_PARAMETERS = {'use_sim_time', 'start_type_description_service'}
# executable -> its config dataclass (the launch files' <param name=...> keys)
NODE_CONFIGS = {'controller': ControllerNodeConfig, 'calibration': CalibrationNodeConfig,
                'imu_aggregator': ImuAggregatorConfig, 'imu_driver': ImuDriverConfig,
                'mavlink_bridge': MavlinkBridgeConfig, 'px4_check': Px4CheckConfig,
                'sim': SimNodeConfig, 'recorder': RecorderConfig}


def same_value(a, b) -> bool:
    """Parameter values equal as ROS sees them: arrays element-wise, a bool never a number."""
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return (isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) and len(a) == len(b)
                and all(same_value(x, y) for x, y in zip(a, b)))
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    return a == b


def params_file_violations(path: Path, node: str, config_class, loaded_after=()) -> list:
    """What is wrong with a params file: a key its node does not declare, a value equal to the
    default it would get without the file (the dataclass's, or a file loaded before it), a
    value the config refuses. One line each; empty when the file keeps the contract."""
    defaults = {row.name: row.default for row in parameter_table(config_class)}
    before = {}
    for earlier in loaded_after:
        before.update(load_node_parameters(path.parent / earlier, node))
    values = load_node_parameters(path, node)
    violations = []
    for key, value in values.items():
        if key not in defaults:
            violations.append(f'{path.name}: {key}: {node} declares no such parameter')
        elif same_value(value, before.get(key, defaults[key])):
            violations.append(f'{path.name}: {key}: {value!r} is the default '
                              f'({config_class.__name__}); the file holds only what differs')
    try:
        config_from_parameters(config_class, {**before, **values})
    except ValueError as err:
        violations.append(f'{path.name}: {err}')
    return violations


def launch_file_violations(path: Path) -> list:
    """<param name=...> keys of a launch file that its node does not declare."""
    violations = []
    for node in ElementTree.parse(path).getroot().iter('node'):
        names = {row.name for row in parameter_table(NODE_CONFIGS[node.get('exec')])}
        violations += [f'{path.name}: {node.get("exec")}: {param.get("name")}: no such parameter'
                       for param in node.iter('param')
                       if param.get('name') and param.get('name') not in names | RCLPY_PARAMETERS]
    return violations


def hand_declared_parameters(source: Path) -> list:
    """Lines of a node's source that declare a parameter by hand (with a default of their own)
    instead of from its dataclass through declare_config."""
    return [f'{source.name}:{number}: {line.strip()}'
            for number, line in enumerate(source.read_text().splitlines(), 1)
            if re.search(r'\.declare_parameters?\(', line)]


def node_default_violations(node: Node, config_class, overridden=()) -> list:
    """What a running node declares differently from its dataclass: a parameter missing or
    extra, a default (unless ``overridden`` at construction), a description or read-only flag."""
    rows = {row.name: row for row in parameter_table(config_class)}
    declared = set(node._parameters) - RCLPY_PARAMETERS
    violations = [f'{name}: declared, not in {config_class.__name__}'
                  for name in sorted(declared - set(rows))]
    violations += [f'{name}: in {config_class.__name__}, not declared'
                   for name in sorted(set(rows) - declared)]
    for name in sorted(set(rows) & declared):
        row, value = rows[name], node.get_parameter(name).value
        if name not in overridden and not same_value(list(value) if isinstance(
                value, (list, tuple)) or hasattr(value, 'typecode') else value, row.default):
            violations.append(f'{name}: the node defaults to {value!r}, {config_class.__name__} '
                              f'to {row.default!r}')
        descriptor, expected = node.describe_parameter(name), parameter_descriptor(row)
        if (descriptor.description, descriptor.read_only) != (expected.description,
                                                              expected.read_only):
            violations.append(f'{name}: descriptor differs from {config_class.__name__}')
    return violations


@pytest.fixture
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


# --- the shipped files and nodes keep the contract ----------------------------------------------

def test_every_params_file_is_checked():
    shipped = {path.name for path in CONFIG.glob('*.yaml') if 'ros__parameters' in
               path.read_text()}
    assert shipped == set(PARAMS_FILES)


@pytest.mark.parametrize('name', sorted(PARAMS_FILES))
def test_a_params_file_holds_only_declared_keys_that_differ(name):
    node, config_class, loaded_after = PARAMS_FILES[name]
    assert params_file_violations(CONFIG / name, node, config_class, loaded_after) == []


def test_launch_files_set_only_declared_parameters(tmp_path):
    launch_files = sorted((SRC / 'ufo_bringup' / 'launch').glob('*.launch.xml'))
    assert len(launch_files) == 2
    assert [v for path in launch_files for v in launch_file_violations(path)] == []
    edited = tmp_path / 'sim.launch.xml'
    edited.write_text(launch_files[1].read_text().replace('name="seed"', 'name="sed"'))
    assert launch_file_violations(edited) == ['sim.launch.xml: sim: sed: no such parameter']


def test_no_node_declares_a_parameter_by_hand():
    sources = sorted(SRC.glob('*/*/*_node.py'))
    assert len(sources) >= 8
    assert [line for source in sources for line in hand_declared_parameters(source)] == []


def test_running_nodes_declare_their_dataclass(ros, tmp_path):
    nodes = [(ControllerNode(), ControllerNodeConfig, ()),
             (ImuAggregatorNode(), ImuAggregatorConfig, ()),
             (CalibrationNode(parameter_overrides=[
                 Parameter('output_file', value=str(tmp_path / 'calibration.yaml')),
                 Parameter('spin', value=['cw', 'ccw', 'cw', 'ccw'])]),
              CalibrationNodeConfig, ('output_file', 'spin'))]
    try:
        for node, config_class, overridden in nodes:
            assert node_default_violations(node, config_class, overridden) == [], node.get_name()
    finally:
        for node, _, _ in nodes:
            node.destroy_node()


# --- each checker fails on a hand edit -------------------------------------------------------

def edited_copy(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = (CONFIG / name).read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    for earlier in PARAMS_FILES[name][2]:
        (tmp_path / earlier).write_text((CONFIG / earlier).read_text())
    return path


@pytest.mark.parametrize('old, new, expected', [
    ('gains.k_phi: 10.0', 'gains.k_fi: 10.0', 'gains.k_fi: controller declares no such'),
    ('gains.k_phi: 10.0', 'gains.k_phi: 9.0', 'gains.k_phi: 9.0 is the default'),
    ('mission.trajectory: helix', 'mission.trajectory: hover',
     "mission.trajectory: 'hover' is the default"),
    ('mission.trajectory: helix', 'mission.trajectory: spiral', 'mission.trajectory: one of'),
], ids=['unknown key', 'value equal to the default', 'switch at its default', 'refused value'])
def test_the_params_file_check_fails_on_a_hand_edit(tmp_path, old, new, expected):
    path = edited_copy(tmp_path, 'controller_trajectory.yaml', old, new)
    violations = params_file_violations(path, 'controller', ControllerNodeConfig,
                                        ('controller.yaml',))
    assert len(violations) == 1 and expected in violations[0], violations


def test_a_default_in_a_params_file_fails_the_check(tmp_path):
    path = edited_copy(tmp_path, 'sim.yaml', 'imu.gyro_bias_sigma: 8.7e-3',
                       'imu.gyro_bias_sigma: 8.7e-3\n    seed: 0\n    profile: hardware')
    assert [v.split(':')[1].strip() for v in params_file_violations(
        path, 'sim', SimNodeConfig)] == ['seed', 'profile']


def test_a_default_declared_by_hand_fails_the_source_check(tmp_path):
    source = SRC / 'ufo_estimation' / 'ufo_estimation' / 'imu_aggregator_node.py'
    text = source.read_text()
    old = 'config = declare_config(self, ImuAggregatorConfig)'
    assert old in text
    copy = tmp_path / source.name
    copy.write_text(text.replace(old, f"self.declare_parameter('max_age', 1.0)\n        {old}"))
    assert hand_declared_parameters(source) == []
    assert len(hand_declared_parameters(copy)) == 1


def test_a_node_default_that_differs_fails_the_node_check(ros):
    node = Node('hand_declared')
    try:
        for row in parameter_table(AlignerConfig):
            default = 1.0 if row.name == 'max_age' else row.default
            node.declare_parameter(row.name, default, parameter_descriptor(row))
        assert node_default_violations(node, AlignerConfig) == [
            'max_age: the node defaults to 1.0, AlignerConfig to 10.0']
    finally:
        node.destroy_node()


# --- the shipped configuration flies what it flew -----------------------------------------------

# FlightConfig from controller.yaml before the defaults moved into the dataclasses (computed
# with that code): the values flown and behind every figure.
FLOWN_GAINS = {'k_d': 4.0, 'k_p': 8.0, 'k': 4.0, 'k_z': 2.0, 'k_phi': 9.0, 'k_theta': 9.0,
               'k_psi': 9.0, 'lambda_z': 0.036, 'lambda_phi': 0.105, 'lambda_theta': 0.105,
               'lambda_psi': 0.0105, 'integral_z': 10.0, 'integral_attitude': 25.0,
               'observer_z': 0.0, 'observer_attitude': 0.0, 'disturbance_limit_z': 4.0,
               'integral_xy': 0.0, 'observer_xy': 40.0,
               'disturbance_limit_xy': 4.0}
FLOWN_SUPERVISOR = {
    'mocap_timeout_s': 1.0, 'gate_sigma': 5.0, 'gate_floor_m': 0.05, 'gate_reset_s': 0.5,
    'freeze_detection': True, 'freeze_gyro_rad_s': 0.02, 'freeze_accel_m_s2': 0.3,
    'crash_check': True, 'upset_tilt_deg': 60.0, 'upset_time_s': 0.3, 'upset_window_s': 1.0,
    'crash_angle_deg': 30.0, 'crash_position_m': 0.3, 'crash_height_m': 0.15,
    'crash_time_s': 0.5, 'crash_raw_mocap': True, 'landed_check': True, 'landed_height_m': 0.05,
    'landed_speed_z': 0.25, 'landed_speed_xy': 1.5, 'landed_rotation_deg_s': 20.0,
    'landed_time_s': 1.0, 'imu_watchdog': True, 'imu_stale_s': 0.1, 'imu_timeout_s': 0.5}
FLOWN_HOVER = {
    'gains': FLOWN_GAINS, 'control_rate_hz': 150.0, 'adaptation_rate_hz': 25.0,
    'mocap_velocity_window': 5, 'mocap_latency_compensation': False, 'position_source': 'filter',
    'takeoff_duration_s': 5.0, 'landing_duration_s': 6.0, 'hover_position': (0.0, 0.0, 0.8),
    'helix': None, 'adaptation_bound': 0.5,
    'supervisor': FLOWN_SUPERVISOR}
FLOWN_HELIX = {
    **FLOWN_HOVER,
    'gains': {**FLOWN_GAINS, 'k_phi': 10.0, 'k_theta': 10.0, 'k_psi': 10.0, 'lambda_z': 0.035,
              'lambda_phi': 0.11, 'lambda_theta': 0.13, 'lambda_psi': 0.01,
              'k': 6.0, 'k_d': 6.0, 'k_p': 12.0},     # issue 9: the position loop 1.5x
    'helix': {'start_after_s': 20.0, 'duration_s': 30.0, 'radius_m': 0.5, 'turns': 2.0,
              'climb_m': 0.4}}


def shipped_flight_config(*names) -> FlightConfig:
    values = {}
    for name in names:
        values.update(load_node_parameters(CONFIG / name, 'controller'))
    return FlightConfig.from_parameters(values)


# Settings added since FLOWN_HOVER was recorded, at their shipped values: the first three fly
# the law as it was then; item 6's four switches are on (they change the take-off, not the hover:
# docs/sim_profiles.md) and its normalised rates (23 N^2, A's: A adapts as before;
# docs/platforms.md); the position filter's lateral low-pass is on (1 s: it changes the hover
# under vibration, docs/sim_profiles.md), with its gate (a push passes at 0.02 s), at least 4.5
# RMS of the measured vibration (A's keeps the 0.8 floor).
ADDED_SINCE = {'algorithm': 'ufo', 'se3_gains': dataclasses.asdict(Se3Gains()),
               'allocation': 'ours',
               'lateral_force_time_constant_s': 1.0, 'lateral_force_fast_time_constant_s': 0.02,
               'lateral_force_gate_m_s2': 0.8, 'lateral_force_gate_sigmas': 4.5,
               # the take-off governor (it changes the take-off, not the hover)
               'takeoff_wait_error_m': 0.07, 'takeoff_slow_error_m': 0.03,
               'takeoff_max_delay_s': 2.0,
               # the failsafe's sinking setpoint, and its timer (1.0 then) the ground contact's
               # fallback (only the failsafe landing changes: docs/safety.md)
               'failsafe_sink_speed_m_s': 0.2, 'failsafe_sink_acceleration_m_s2': 0.2,
               'failsafe_disarm_after_s': 4.0}
ADDED_GAINS_SINCE = {'tilt_compensation': True, 'adaptation_from_liftoff': True,
                     'adaptation_ramp_s': 0.0, 'adaptation_reference_thrust_sq': 23.0,
                     'liftoff_thrust_ramp': 1.0, 'liftoff_thrust_start': 0.6,
                     'attitude_integral_from_takeoff': True,
                     'rotor_drag': 0.0, 'rotor_drag_estimation_s': 0.0,    # item 7: off
                     # item 8: the yaw setpoint slips beyond it (no hover of A-F comes near)
                     'yaw_error_limit': 0.5,
                     # the Froude-scaled position loop of a vehicle lighter than A's 0.9775 kg
                     'position_gain_reference_mass': 0.9775,
                     # changed since (40 then): the take-off with a wrong A-hat needs it
                     'disturbance_limit_attitude': 80.0}
# the take-off check (it stops a take-off that cannot hold its attitude; no flight that holds it
# comes near it: docs/safety.md)
ADDED_SUPERVISOR_SINCE = {'takeoff_check': True, 'takeoff_angle_deg': 15.0, 'takeoff_time_s': 0.3,
                          # the failsafe's ground contact (only the failsafe landing changes)
                          'ground_thrust_fraction': 0.6, 'ground_force_tolerance_m_s2': 1.5}


def flown_part(config, settings=None, **shipped_gains) -> dict:
    """asdict(config) without the settings added since, each asserted at its value above (or
    at its value in ``settings``, a dict, and ``shipped_gains``)."""
    values = dataclasses.asdict(config)
    for key, value in {**ADDED_SINCE, **(settings or {})}.items():
        assert values.pop(key) == value, key
    for key, value in {**ADDED_GAINS_SINCE, **shipped_gains}.items():
        assert values['gains'].pop(key) == value, key
    for key, value in ADDED_SUPERVISOR_SINCE.items():
        assert values['supervisor'].pop(key) == value, key
    return values


def test_the_shipped_configuration_flies_what_it_flew():
    assert flown_part(shipped_flight_config('controller.yaml')) == FLOWN_HOVER
    assert flown_part(shipped_flight_config('controller.yaml', 'controller_trajectory.yaml'),
                      {'lateral_force_time_constant_s': 0.0},
                      rotor_drag_estimation_s=3.0) == FLOWN_HELIX
    assert shipped_flight_config('controller.yaml') == FlightConfig()
