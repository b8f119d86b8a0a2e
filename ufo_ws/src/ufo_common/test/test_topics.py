"""The topic contract's ROS-free part and its QoS profiles: docs/topics.md is the generated
table, names resolve as rcl does, and every profile is the one the nodes used before the
contract (written out here by hand, as they were)."""

from pathlib import Path

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ufo_common.qos import topic_qos
from ufo_common.topics import (ALL_SERVICES, ALL_TOPICS, CALIBRATION_PROGRESS, CLOCK,
                               CONFIG_MATRIX, CONTROLLER_STATE, DIAGNOSTICS, FLIGHT_EVENTS,
                               GROUND_TRUTH, IMU, IMU_SET, MODULE_IMU, ROTOR_THRUSTS, SETPOINT,
                               absolute, markdown_table, module_imu, module_imu_id)

DOCS = Path(__file__).resolve().parents[4] / 'docs' / 'topics.md'
RELIABLE, BEST_EFFORT = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
TRANSIENT_LOCAL = DurabilityPolicy.TRANSIENT_LOCAL


def test_docs_topics_md_is_the_generated_table():
    assert DOCS.read_text() == markdown_table(), (
        'docs/topics.md differs from ufo_common.topics: regenerate it with '
        '`python -m ufo_common.topics > docs/topics.md`')


def test_names_and_types_are_unique_and_well_formed():
    names = [t.name for t in ALL_TOPICS] + [s.name for s in ALL_SERVICES]
    assert len(set(names)) == len(names)
    assert all(t.type.count('/msg/') == 1 for t in ALL_TOPICS)
    assert all(s.type.count('/srv/') == 1 for s in ALL_SERVICES)
    assert [t.name for t in ALL_TOPICS if t.name.startswith('/')] == ['/diagnostics', '/clock']


def test_names_resolve_under_a_namespace():
    assert absolute(IMU.name) == '/ufo/imu'
    assert absolute(ROTOR_THRUSTS.name, '/uav1') == '/uav1/rotor_thrusts'
    assert absolute(IMU.name, '/') == '/imu'
    assert absolute(DIAGNOSTICS.name, '/uav1') == '/diagnostics'
    assert module_imu(3).name == 'module_3/imu' and module_imu(3).type == MODULE_IMU.type
    assert module_imu_id('/ufo/module_12/imu') == 12 and module_imu_id('module_0/imu') == 0
    assert module_imu_id('/uav1/module_2/imu', '/uav1') == 2
    assert module_imu_id('/uav1/module_2/imu') is None and module_imu_id('/ufo/imu') is None


# The profiles as the nodes wrote them before the contract.
@pytest.mark.parametrize('topic, before', [
    (CONFIG_MATRIX, QoSProfile(depth=1, reliability=RELIABLE, durability=TRANSIENT_LOCAL)),
    (IMU_SET, QoSProfile(depth=6000, reliability=RELIABLE, durability=TRANSIENT_LOCAL)),
    (FLIGHT_EVENTS, QoSProfile(depth=100, reliability=RELIABLE, durability=TRANSIENT_LOCAL)),
    (ROTOR_THRUSTS, QoSProfile(depth=200, reliability=RELIABLE)),
    (CONTROLLER_STATE, QoSProfile(depth=200, reliability=RELIABLE)),
    (SETPOINT, QoSProfile(depth=200, reliability=RELIABLE)),
    (CALIBRATION_PROGRESS, QoSProfile(depth=100, reliability=RELIABLE)),
    (GROUND_TRUTH, QoSProfile(depth=1000, reliability=RELIABLE)),
    (DIAGNOSTICS, QoSProfile(depth=10, reliability=RELIABLE)),
    (CLOCK, QoSProfile(depth=10)),
], ids=lambda value: getattr(value, 'name', ''))
def test_each_profile_is_the_one_the_nodes_used(topic, before):
    assert topic_qos(topic) == before


def test_overrides_and_the_sensor_reliability():
    # the bridge's command reader, the sim's module IMU publishers, the controller's sensors
    assert topic_qos(ROTOR_THRUSTS, 'best_effort', 50) == QoSProfile(depth=50,
                                                                    reliability=BEST_EFFORT)
    assert topic_qos(module_imu(2), 'reliable', 1000, 'transient_local') == QoSProfile(
        depth=1000, reliability=RELIABLE, durability=TRANSIENT_LOCAL)
    assert topic_qos(IMU, 'best_effort') == QoSProfile(depth=10, reliability=BEST_EFFORT)
    with pytest.raises(ValueError, match='imu: a sensor topic needs the reliability'):
        topic_qos(IMU)
    with pytest.raises(ValueError, match="reliability: 'best_effort' or 'reliable'"):
        topic_qos(IMU, 'sometimes')
