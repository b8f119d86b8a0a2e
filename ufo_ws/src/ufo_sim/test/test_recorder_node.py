"""The recorder node in-process over real DDS, and the bag reader's view of what it wrote."""

import shutil
import time

import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ufo_msgs.msg import FlightEvent, RotorThrusts

from ufo_common.bag import BagReadError, read_messages
from ufo_sim.recorder_node import RecorderError, RecorderNode

TOPICS = ['/ufo/mocap/pose geometry_msgs/msg/PoseStamped',
          '/ufo/rotor_thrusts ufo_msgs/msg/RotorThrusts']
RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture()
def ros():
    rclpy.init()
    yield
    rclpy.shutdown()


def record(tmp_path, count):
    bag = tmp_path / 'flight.mcap'
    recorder = RecorderNode(parameter_overrides=[Parameter('output', value=str(bag)),
                                                 Parameter('topics', value=TOPICS)])
    source = Node('recorder_test_source')
    pose_pub = source.create_publisher(PoseStamped, '/ufo/mocap/pose', RELIABLE)
    thrust_pub = source.create_publisher(RotorThrusts, '/ufo/rotor_thrusts', RELIABLE)
    executor = SingleThreadedExecutor()
    executor.add_node(recorder)
    executor.add_node(source)
    deadline = time.monotonic() + 5.0
    while (pose_pub.get_subscription_count() == 0 or thrust_pub.get_subscription_count() == 0) \
            and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    for k in range(count):
        pose = PoseStamped()
        pose.header.stamp.sec = k
        pose.pose.position.x = 0.01 * k
        pose_pub.publish(pose)
        thrust_pub.publish(RotorThrusts(thrust=[1.0, 2.0, 3.0, float(k)]))
        executor.spin_once(timeout_sec=0.01)
    deadline = time.monotonic() + 5.0
    while sum(recorder.bag.counts.values()) < 2 * count and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    executor.remove_node(recorder)
    recorder.destroy_node()        # closes the bag
    source.destroy_node()
    return bag


def test_a_recording_reads_back_complete(ros, tmp_path):
    bag = record(tmp_path, 20)
    messages = read_messages(bag, ['/ufo/mocap/pose', '/ufo/rotor_thrusts', '/ufo/absent'])
    assert [m.header.stamp.sec for _, m in messages['/ufo/mocap/pose']] == list(range(20))
    assert [m.thrust[3] for _, m in messages['/ufo/rotor_thrusts']] == [float(k) for k in range(20)]
    assert messages['/ufo/absent'] == []


def test_a_bag_cut_off_before_it_was_closed_reads_as_truncated(ros, tmp_path):
    bag = record(tmp_path, 5)
    (bag / 'metadata.yaml').unlink()
    with pytest.raises(BagReadError, match='truncated'):
        read_messages(bag, ['/ufo/mocap/pose'])
    shutil.rmtree(bag)
    with pytest.raises(BagReadError, match='not a rosbag2 directory'):
        read_messages(bag, ['/ufo/mocap/pose'])


def test_an_existing_bag_is_never_overwritten(ros, tmp_path):
    bag = record(tmp_path, 3)
    with pytest.raises(RecorderError, match='exists'):
        RecorderNode(parameter_overrides=[Parameter('output', value=str(bag)),
                                          Parameter('topics', value=TOPICS)])
    assert len(read_messages(bag, ['/ufo/mocap/pose'])['/ufo/mocap/pose']) == 3


@pytest.mark.parametrize('topics, expected', [
    (['/ufo/mocap/pose'], "not 'NAME TYPE'"),
    (['mocap/pose geometry_msgs/PoseStamped'], "not 'NAME TYPE'"),
    (['/ufo/x no_such_pkg/msg/Thing'], 'unknown message type'),
    ([''], 'no topic'),
])
def test_bad_topic_lists_are_refused_naming_the_entry(ros, tmp_path, topics, expected):
    with pytest.raises(RecorderError, match=expected):
        RecorderNode(parameter_overrides=[Parameter('output', value=str(tmp_path / 'b')),
                                          Parameter('topics', value=topics)])
    assert not (tmp_path / 'b').exists()


def test_flight_events_published_before_the_recorder_started_are_recorded(ros, tmp_path):
    source = Node('recorder_test_events')
    kept = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)   # as the controller's
    events = source.create_publisher(FlightEvent, '/ufo/flight_events', kept)
    for k, kind in enumerate(('mode', 'failsafe', 'rejection')):
        event = FlightEvent(kind=kind, level='warning', message=f'event {k}')
        event.header.stamp.sec = k
        events.publish(event)
    bag = tmp_path / 'events.mcap'
    recorder = RecorderNode(parameter_overrides=[
        Parameter('output', value=str(bag)),
        Parameter('topics', value=['/ufo/flight_events ufo_msgs/msg/FlightEvent'])])
    executor = SingleThreadedExecutor()
    executor.add_node(recorder)
    executor.add_node(source)
    deadline = time.monotonic() + 5.0
    while sum(recorder.bag.counts.values()) < 3 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    executor.remove_node(recorder)
    recorder.destroy_node()
    source.destroy_node()
    recorded = read_messages(bag, ['/ufo/flight_events'])['/ufo/flight_events']
    assert [(m.header.stamp.sec, m.kind, m.message) for _, m in recorded] == [
        (0, 'mode', 'event 0'), (1, 'failsafe', 'event 1'), (2, 'rejection', 'event 2')]


@pytest.mark.parametrize('namespace', ['/ufo', '/uav1'])
def test_by_default_it_records_the_contract_s_flight_topics_under_its_namespace(ros, tmp_path,
                                                                              namespace):
    recorder = RecorderNode(namespace=namespace,
                            parameter_overrides=[Parameter('output', value=str(tmp_path / 'b'))])
    recorded = set(recorder.bag.counts)
    subscribed = {name for name, _ in recorder.get_subscriber_names_and_types_by_node(
        'recorder', namespace)} - {'/parameter_events'}
    recorder.destroy_node()
    expected = {f'{namespace}/{name}' for name in (
        'sim/ground_truth', 'mocap/pose', 'rotor_thrusts', 'controller/state', 'setpoint',
        'config_matrix', 'flight_events')}
    assert recorded == expected
    assert subscribed == expected
