"""What every ufo node's main() does, and the parameter descriptors they share.

Nodes spin rclpy's EventsExecutor (C++, several times cheaper per message than the
SingleThreadedExecutor at the 150 Hz lockstep) in a spin_once loop: in this rclpy its spin() does
not serve services.
"""

import sys
from typing import Callable, Optional

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor


def float_range(description: str, low: float, high: float) -> ParameterDescriptor:
    """Descriptor of a float parameter limited to [low, high]."""
    return ParameterDescriptor(description=description, floating_point_range=[
        FloatingPointRange(from_value=low, to_value=high)])


def int_range(description: str, low: int, high: int) -> ParameterDescriptor:
    """Descriptor of an integer parameter limited to [low, high]."""
    return ParameterDescriptor(description=description, integer_range=[
        IntegerRange(from_value=low, to_value=high, step=1)])


def spin_until_shutdown(node, executor) -> None:
    while rclpy.ok():
        executor.spin_once(timeout_sec=0.1)


def run_node(name: str, make_node: Callable, args=None,
             spin: Optional[Callable] = None) -> None:
    """rclpy.init, build the node, spin it (``spin(node, executor)``, default: until shutdown),
    shut down. A ValueError while building (a bad parameter or input file) is the user's
    mistake: one line naming it and exit code 2, no traceback."""
    rclpy.init(args=args)
    try:
        node = make_node()
    except ValueError as err:
        print(f'{name}: {err}', file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        raise SystemExit(2) from None
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        (spin or spin_until_shutdown)(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
