"""sim_graph: every node of the sim graph in one process, on one executor.

    ./scripts/run ufo_sim sim_graph \
        --node recorder --ros-args -p output:=flight.mcap -p topics:="[...]" \
        --node imu_aggregator --ros-args --params-file imu_aggregator.yaml -p ... \
        --node calibration --ros-args ... --node controller --ros-args ... \
        --node sim --ros-args --params-file sim.yaml -p ...

ROS arguments before the first ``--node`` are the process's (``--log-level``). Each
``--node EXECUTABLE`` is followed by the ROS arguments that executable's process would get
(params files, ``-p`` overrides, ``-r __node:=NAME`` remaps): the node is built from them alone,
so a graph given the demo's arguments is the demo's graph. The nodes talk over DDS as between
processes (same topics, QoS and messages); one EventsExecutor runs every callback, driven by the
sim's lockstep loop (SimNode.run: its waits spin the executor). The sim is the one node that
drives the graph: it comes last, and there is exactly one. The sim and the controller hand
/ufo/imu, /ufo/mocap/pose and /ufo/rotor_thrusts to each other directly (hand_off; still
published for the recorders and any other reader), in the order of events of the DDS path, so
the results are the same, and the sim hands the module IMUs to the aggregator the same way
(still published for the calibration recorder); ``--no-hand-off`` before the first ``--node``
keeps all of them on DDS.
"""

import importlib
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.time_source import TimeSource
from rosgraph_msgs.msg import Clock
from ufo_common.node_support import (command_line_error_text, init_or_exit,
                                     make_node_or_exit)

# The executables of the sim graph that sim_graph can host, by their console-script names:
# (module, node class). Imported when a node is built, so the demo imports this module's
# command-line helpers without PyBullet (which prints to stderr when imported).
NODE_CLASSES = {
    'recorder': ('ufo_sim.recorder_node', 'RecorderNode'),
    'imu_aggregator': ('ufo_estimation.imu_aggregator_node', 'ImuAggregatorNode'),
    'calibration': ('ufo_estimation.calibration_node', 'CalibrationNode'),
    'controller': ('ufo_control.controller_node', 'ControllerNode'),
    'sim': ('ufo_sim.sim_node', 'SimNode'),
}


class GraphArgumentError(ValueError):
    """The command line does not describe a graph sim_graph can run; the message says why."""


def parse_graph_arguments(argv):
    """``[PROCESS ROS ARGS...] --node EXECUTABLE [ROS ARGS...] ...`` -> (the process's ROS
    arguments, [(EXECUTABLE, [ROS ARGS...]), ...] in order); GraphArgumentError naming the
    offending entry."""
    if '--node' not in argv:
        raise GraphArgumentError('expected --node EXECUTABLE [--ros-args ...] ..., got '
                                 f'{" ".join(argv) or "nothing"}')
    first = argv.index('--node')
    process_args = argv[:first]
    if process_args and process_args[0] != '--ros-args':
        raise GraphArgumentError(f'expected --ros-args or --node, got {process_args[0]!r}')
    nodes = []
    for token in argv[first:]:
        if token == '--node':
            nodes.append([])
        else:
            nodes[-1].append(token)
    specs = []
    for entry in nodes:
        if not entry:
            raise GraphArgumentError('--node: no executable given')
        executable, ros_args = entry[0], entry[1:]
        if executable not in NODE_CLASSES:
            raise GraphArgumentError(f'--node {executable}: not a node of the sim graph '
                                     f'({", ".join(NODE_CLASSES)})')
        if ros_args and ros_args[0] != '--ros-args':
            raise GraphArgumentError(f'--node {executable}: expected --ros-args after it, got '
                                     f'{ros_args[0]!r}')
        specs.append((executable, ros_args))
    sims = [executable for executable, _ in specs if executable == 'sim']
    if sims != ['sim'] or specs[-1][0] != 'sim':
        raise GraphArgumentError('exactly one --node sim, the last one: it drives the graph')
    return process_args, specs


def graph_arguments(nodes) -> list:
    """sim_graph's command line for ``nodes``, [(EXECUTABLE, [ROS ARGS after --ros-args]), ...]
    in start order (the sim last)."""
    return [token for executable, ros_args in nodes
            for token in ('--node', executable, '--ros-args', *ros_args)]


def build_node(executable: str, ros_args: list):
    """The node of ``executable`` built from its ROS arguments alone (not the process's);
    GraphArgumentError when rcl cannot parse them."""
    module, class_name = NODE_CLASSES[executable]
    node_class = getattr(importlib.import_module(module), class_name)
    try:
        return node_class(cli_args=ros_args, use_global_arguments=False)
    except rclpy_implementation.RCLError as err:
        raise GraphArgumentError(command_line_error_text(err)) from None


def share_clock(nodes):
    """One /clock subscription for every sim-time node of ``nodes`` instead of one each: each
    node's TimeSource subscribes to /clock, and every delivery costs a take, a message and a
    callback, five of them per /clock message in the demo's graph. The copies of a message
    reached the nodes one after the other in one executor's queue; the one subscription sets
    every node's clock at the first of those places, before any other event, so the nodes see
    the same times. The first sim-time node holds it (the demo's remaps of /clock are every
    node's)."""
    sim_time_nodes = [node for node in nodes if node.get_parameter('use_sim_time').value]
    if len(sim_time_nodes) < 2:
        return None
    for node in sim_time_nodes:
        for subscription in list(node.subscriptions):
            if subscription.msg_type is Clock:
                node.destroy_subscription(subscription)
    shared = TimeSource(node=sim_time_nodes[0])
    for node in sim_time_nodes:
        shared.attach_clock(node.get_clock())
    return shared


def _the_one(specs, nodes, executable: str):
    """The node of ``nodes`` (built from ``specs``) run from ``executable``, or None unless
    there is exactly one."""
    matching = [node for (name, _), node in zip(specs, nodes) if name == executable]
    return matching[0] if len(matching) == 1 else None


def hand_off(specs, nodes) -> bool:
    """Connects the sim and the controller of ``nodes`` (built from ``specs``) directly
    (SimNode.hand_off, ControllerNode.hand_off_sensors): each tick's /ufo/imu and mocap reach
    the controller, and its command the sim, without a DDS take (about 2.5 of a lockstep tick's
    7.6 executor events). False, nothing changed, unless there is exactly one controller and
    it reads and writes the sim's three topics (a remap may have moved them)."""
    controller, sim = _the_one(specs, nodes, 'controller'), nodes[-1]
    if controller is None or controller.hand_off_topics != sim.hand_off_topics:
        return False
    controller.add_command_listener(sim.hand_off(*controller.hand_off_sensors()))
    return True


def hand_off_module_imus(specs, nodes) -> bool:
    """Connects the sim and the imu_aggregator of ``nodes`` (built from ``specs``) directly
    (SimNode.hand_off_module_imus, ImuAggregatorNode.hand_off_samples): each module IMU sample
    reaches the aggregator without a DDS take and the message it built (3.3 per calibration
    tick; still published for the calibration recorder). False, nothing changed, unless there
    is exactly one aggregator and it reads the module IMU topics the sim writes."""
    aggregator, sim = _the_one(specs, nodes, 'imu_aggregator'), nodes[-1]
    if aggregator is None or aggregator.hand_off_topics != sim.module_imu_topics:
        return False
    sim.hand_off_module_imus(aggregator.hand_off_samples())
    return True


def split_process_options(argv) -> tuple:
    """(whether to hand off, ``argv`` without sim_graph's own option): ``--no-hand-off``
    before the first ``--node`` keeps /ufo/imu, mocap, the commands and the module IMUs on DDS
    (the layout the hand-off is compared with)."""
    first = argv.index('--node') if '--node' in argv else len(argv)
    head = [token for token in argv[:first] if token != '--no-hand-off']
    return len(head) == first, [*head, *argv[first:]]


def main(args=None):
    argv = sys.argv[1:] if args is None else args
    direct, argv = split_process_options(argv)
    try:
        process_args, specs = parse_graph_arguments(argv)
    except GraphArgumentError as err:
        print(f'sim_graph: {err}', file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    # The process's ROS arguments (a log level) go to rcl; each node takes only its own.
    init_or_exit('sim_graph', ['sim_graph', *process_args])
    nodes = []
    try:
        for executable, ros_args in specs:
            nodes.append(make_node_or_exit(executable, lambda: build_node(executable, ros_args)))
        time_source = share_clock(nodes)     # noqa: F841 (held for the run)
        if direct:
            hand_off(specs, nodes)
            hand_off_module_imus(specs, nodes)
        executor = EventsExecutor()
        for node in nodes:
            executor.add_node(node)
        nodes[-1].run(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
