"""The topic contract (ufo_common.topics) against the running nodes, in-process over real DDS:
each node's publishers, subscriptions and services are the contract's, by name and type; a
``__ns:=/uav1`` remap moves a graph (its params files still apply) and leaves nothing under
/ufo; without it the names are exactly those users' tools and recordings know."""

import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from ufo_common.core.yaml_files import load_node_parameters
from ufo_common.topics import (ALL_SERVICES, ALL_TOPICS, DEFAULT_NAMESPACE, MODULE_IMU, absolute,
                               module_imu)
from ufo_control.controller_node import ControllerNode
from ufo_estimation.calibration_node import CalibrationNode
from ufo_estimation.imu_aggregator_node import ImuAggregatorNode
from ufo_sim.sim_node import SimNode

CONFIG = Path(__file__).resolve().parents[1] / 'ufo_ws' / 'src' / 'ufo_bringup' / 'config'
ROS_WIDE = {'/rosout', '/parameter_events'}
PARAMETER_SERVICES = {'describe_parameters', 'get_parameter_types', 'get_parameters',
                      'list_parameters', 'set_parameters', 'set_parameters_atomically',
                      'get_type_description'}
GRAPH_WAIT_S = 10.0      # discovery of the nodes' own endpoints; a failure waits this long

# The names before the contract (issue 11): what users' tools and recordings use.
TODAY = {
    'controller': {
        'publishers': {'/ufo/rotor_thrusts', '/ufo/controller/state', '/ufo/setpoint',
                       '/ufo/flight_events', '/diagnostics'},
        'subscriptions': {'/ufo/imu', '/ufo/mocap/pose', '/ufo/config_matrix'},
        'services': {'/ufo/arm', '/ufo/disarm', '/ufo/takeoff', '/ufo/land'}},
    'imu_aggregator': {
        'publishers': {'/ufo/imu_set', '/diagnostics'},
        'subscriptions': {f'/ufo/module_{i}/imu' for i in range(5)},
        'services': set()},
}


class Graphs:
    """rclpy contexts with a given command line and the nodes made in them, all destroyed and
    shut down after the test (so no endpoint of one test is in the next one's graph)."""

    def __init__(self):
        self.contexts, self.nodes = [], []

    def context(self, args):
        context = rclpy.Context()
        rclpy.init(args=args, context=context)
        self.contexts.append(context)
        return context

    def add(self, *nodes):
        self.nodes += nodes
        return list(nodes)

    def close(self):
        for node in self.nodes:
            node.destroy_node()
        for context in self.contexts:
            context.try_shutdown()


@pytest.fixture
def graphs():
    made = Graphs()
    yield made
    made.close()


def graph_of(observer: Node, node: Node) -> dict:
    """{'publishers' | 'subscriptions': {(name, type)}, 'services': {(name, type)}} of ``node``
    as the graph shows it, without the ROS-wide and parameter endpoints every node has."""
    name, namespace = node.get_name(), node.get_namespace()
    own = f'{node.get_fully_qualified_name()}/'

    def pairs(entries):
        return {(topic, kind) for topic, kinds in entries for kind in kinds}
    services = {(service, kind) for service, kind in pairs(
        observer.get_service_names_and_types_by_node(name, namespace))
        if not (service.startswith(own) and service[len(own):] in PARAMETER_SERVICES)}
    return {'publishers': {pair for pair in pairs(
                observer.get_publisher_names_and_types_by_node(name, namespace))
                if pair[0] not in ROS_WIDE},
            'subscriptions': {pair for pair in pairs(
                observer.get_subscriber_names_and_types_by_node(name, namespace))
                if pair[0] not in ROS_WIDE},
            'services': services}


def contract_of(node_name: str, namespace: str, num_modules: int) -> dict:
    """The same, from the contract: every topic naming the node among its publishers or
    subscribers (the module IMUs 0..num_modules-1), every service it serves."""
    def topics(role):
        found = set()
        for topic in ALL_TOPICS:
            if node_name in getattr(topic, role):
                names = ([module_imu(i).name for i in range(num_modules)]
                         if topic is MODULE_IMU else [topic.name])
                found |= {(absolute(name, namespace), topic.type) for name in names}
        return found
    return {'publishers': topics('publishers'), 'subscriptions': topics('subscribers'),
            'services': {(absolute(service.name, namespace), service.type)
                         for service in ALL_SERVICES if service.server == node_name}}


def discovered(context, nodes, expected_of) -> tuple:
    """Spin an observer until every node's graph equals ``expected_of(node)`` (or
    GRAPH_WAIT_S passed); the observer and the graphs last seen."""
    observer = Node('contract_observer', context=context)
    executor = SingleThreadedExecutor(context=context)
    for node in (observer, *nodes):
        executor.add_node(node)
    deadline = time.monotonic() + GRAPH_WAIT_S
    while True:
        seen = {node.get_name(): graph_of(observer, node) for node in nodes}
        if all(seen[node.get_name()] == expected_of(node) for node in nodes) or \
                time.monotonic() > deadline:
            executor.shutdown()
            return observer, seen
        executor.spin_once(timeout_sec=0.1)


def test_the_nodes_publish_subscribe_and_serve_what_the_contract_says(graphs):
    context = graphs.context([])
    spin = Parameter('spin', value=['cw', 'ccw', 'cw', 'ccw'])
    nodes = graphs.add(ControllerNode(context=context),
                       CalibrationNode(context=context, parameter_overrides=[spin]),
                       ImuAggregatorNode(context=context), SimNode(context=context))
    num_modules = nodes[2].get_parameter('num_propelling_modules').value + 1
    assert nodes[3].model.num_rotors + 1 == num_modules      # one platform for both

    def expected(node):
        return contract_of(node.get_name(), DEFAULT_NAMESPACE, num_modules)
    observer, seen = discovered(context, nodes, expected)
    graphs.add(observer)
    for node in nodes:
        assert seen[node.get_name()] == expected(node), node.get_name()
    assert all(seen[node.get_name()]['publishers'] for node in nodes)


def names_only(graph: dict) -> dict:
    return {role: {name for name, _ in pairs} for role, pairs in graph.items()}


def test_without_a_remap_the_names_are_today_s(graphs):
    context = graphs.context([])
    nodes = graphs.add(ControllerNode(context=context), ImuAggregatorNode(context=context))
    observer, seen = discovered(context, nodes,
                                lambda node: contract_of(node.get_name(), DEFAULT_NAMESPACE, 5))
    graphs.add(observer)
    for node in nodes:
        assert node.get_namespace() == '/ufo'
        assert names_only(seen[node.get_name()]) == TODAY[node.get_name()], node.get_name()


def test_a_namespace_remap_moves_the_graph_and_its_params_files_still_apply(graphs):
    context = graphs.context(['--ros-args', '-r', '__ns:=/uav1',
                              '--params-file', str(CONFIG / 'controller_trajectory.yaml')])
    nodes = graphs.add(ControllerNode(context=context), ImuAggregatorNode(context=context))
    observer, seen = discovered(context, nodes,
                                lambda node: contract_of(node.get_name(), '/uav1', 5))
    graphs.add(observer)
    for node in nodes:
        assert node.get_namespace() == '/uav1'
        assert seen[node.get_name()] == contract_of(node.get_name(), '/uav1', 5)
    # Nothing of the moved graph under /ufo (other tests of this process may have /ufo nodes).
    under_ufo = [name for name, _ in observer.get_topic_names_and_types()
                 if name.startswith('/ufo/')]
    assert not [(name, info.node_name) for name in under_ufo
                for info in (observer.get_publishers_info_by_topic(name)
                             + observer.get_subscriptions_info_by_topic(name))
                if info.node_namespace == '/uav1']
    # The params file is keyed /**/controller: it reaches the moved node (it holds only values
    # that differ from the dataclass defaults, so a file that did not apply shows here).
    values = {name: value for name, value in
              load_node_parameters(CONFIG / 'controller_trajectory.yaml', 'controller').items()
              if isinstance(value, (bool, int, float, str))}
    assert {name: nodes[0].get_parameter(name).value for name in values} == values
    defaults, = graphs.add(ControllerNode(context=graphs.context([])))
    assert any(defaults.get_parameter(name).value != value for name, value in values.items())
