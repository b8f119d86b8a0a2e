"""What every ufo node's main() does, and the parameter descriptors they share.

A node's parameters come from its config dataclass (ufo_common.core.parameters): declare_config
declares each with its default, description, range and read-only flag and builds the config back
from the node's values; watch_config answers a runtime change (``ros2 param set``): applied, or
refused with the reason, never ignored.

Nodes spin rclpy's EventsExecutor (C++, several times cheaper per message than the
SingleThreadedExecutor at the 150 Hz lockstep) in a spin_once loop: in this rclpy its spin() does
not serve services.
"""

import os
import re
import sys
import tempfile
import threading
import time
from typing import Callable, Iterable, Optional

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterUninitializedException)
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.qos import DurabilityPolicy, QoSHistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from ufo_common.core.parameters import Parameter, config_from_parameters, parameter_table

RELIABILITY = {'best_effort': ReliabilityPolicy.BEST_EFFORT, 'reliable': ReliabilityPolicy.RELIABLE}
DURABILITY = {'volatile': DurabilityPolicy.VOLATILE,
              'transient_local': DurabilityPolicy.TRANSIENT_LOCAL}


def float_range(description: str, low: float, high: float) -> ParameterDescriptor:
    """Descriptor of a float parameter limited to [low, high]."""
    return ParameterDescriptor(description=description, floating_point_range=[
        FloatingPointRange(from_value=low, to_value=high)])


def sensor_qos(reliability: str, depth: int, durability: str = 'volatile') -> QoSProfile:
    """Sensor-data QoS (keep last ``depth``) with the named reliability and durability.
    'best_effort' and 'volatile' match every driver; 'reliable' loses nothing from a reliable
    publisher (the sim), and 'transient_local' also gets what such a publisher sent before this
    subscription matched it (discovery lags a graph's start): a lockstep run needs both to be
    repeatable. ValueError naming the parameter otherwise."""
    if reliability not in RELIABILITY:
        raise ValueError(f"reliability: 'best_effort' or 'reliable', got {reliability!r}")
    if durability not in DURABILITY:
        raise ValueError(f"durability: 'volatile' or 'transient_local', got {durability!r}")
    return QoSProfile(depth=depth, history=QoSHistoryPolicy.KEEP_LAST,
                      reliability=RELIABILITY[reliability], durability=DURABILITY[durability])


def int_range(description: str, low: int, high: int) -> ParameterDescriptor:
    """Descriptor of an integer parameter limited to [low, high]."""
    return ParameterDescriptor(description=description, integer_range=[
        IntegerRange(from_value=low, to_value=high, step=1)])


def parameter_descriptor(row: Parameter) -> ParameterDescriptor:
    """The descriptor of one config parameter: its description (with unit and choices), its
    range as a FloatingPointRange or IntegerRange (by the default's type), read_only."""
    spec = row.spec
    descriptor = ParameterDescriptor(description=spec.text, read_only=spec.read_only)
    if spec.low is not None:
        if isinstance(row.default, int) and not isinstance(row.default, bool):
            descriptor.integer_range = [IntegerRange(from_value=int(spec.low),
                                                     to_value=int(spec.high), step=1)]
        else:
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                                  to_value=float(spec.high))]
    return descriptor


def _ros_value(value):
    """A parameter value as a config field holds it: arrays as lists (rclpy gives array.array)."""
    return list(value) if not isinstance(value, (str, bytes)) and hasattr(value, '__len__') \
        else value


def _ros_default(value):
    """A config default as rclpy declares it (tuples as lists)."""
    return list(value) if isinstance(value, tuple) else value


def declare_config(node, config_class, prefix: str = ''):
    """Declare every parameter of ``config_class`` on ``node`` (its default, a descriptor from
    its spec) and return the config built from the node's values (the defaults overridden by a
    params file or ``-p``). A refused value raises what rclpy or the config raises: run_node
    turns either into one line."""
    for row in parameter_table(config_class, prefix):
        node.declare_parameter(row.name, _ros_default(row.default), parameter_descriptor(row))
    return config_from_node(node, config_class, prefix)


def node_values(node, config_class, prefix: str = '') -> dict:
    """The node's current values of ``config_class``'s parameters, by full name."""
    return {row.name: _ros_value(node.get_parameter(row.name).value)
            for row in parameter_table(config_class, prefix)}


def config_from_node(node, config_class, prefix: str = ''):
    """``config_class`` from the node's current parameter values (declare_config first)."""
    return config_from_parameters(config_class, node_values(node, config_class, prefix), prefix)


def watch_config(node, config_class, apply: Callable, prefix: str = '') -> None:
    """Answer runtime changes of ``config_class``'s parameters on ``node``: the config the
    change would give is built (a value the config refuses is refused with its error), then
    ``apply(config, names)`` takes it and returns None (applied) or the reason it is refused
    (e.g. 'armed'). read_only parameters rclpy refuses itself, with its reason. Parameters of
    other configs on the node pass through."""
    names = {row.name for row in parameter_table(config_class, prefix)}

    def on_set(parameters: Iterable) -> SetParametersResult:
        changed = {p.name: _ros_value(p.value) for p in parameters if p.name in names}
        if not changed:
            return SetParametersResult(successful=True)
        try:
            config = config_from_parameters(
                config_class, {**node_values(node, config_class, prefix), **changed}, prefix)
        except ValueError as err:
            return SetParametersResult(successful=False, reason=f'refused: {err}')
        refusal = apply(config, tuple(sorted(changed)))
        if refusal:
            return SetParametersResult(successful=False,
                                       reason=f'refused: {", ".join(sorted(changed))}: {refusal}')
        return SetParametersResult(successful=True, reason='applied')

    node.add_on_set_parameters_callback(on_set)


LOG_LEVELS = ('info', 'warning', 'error')


def log_at(logger, level: str, text: str) -> None:
    """Log ``text`` at ``level`` ('info', 'warning' or 'error'). rclpy keys a logging context by
    its call site and raises ValueError when one call site changes severity: each severity has
    its own line here, so a node may log events of any level through this one function."""
    if level == 'info':
        logger.info(text)
    elif level == 'warning':
        logger.warning(text)
    elif level == 'error':
        logger.error(text)
    else:
        raise ValueError(f'level: one of {LOG_LEVELS}, got {level!r}')


def spin_until_shutdown(node, executor) -> None:
    while rclpy.ok():
        executor.spin_once(timeout_sec=0.1)


# The messages of the installed rclpy's parameter exceptions (rclpy/exceptions.py, node.py
# _apply_*_range); a message of another form is printed as rclpy wrote it.
_WRONG_TYPE = re.compile(r"Trying to set parameter '(?P<name>[^']*)' to '(?P<value>.*)' of type "
                         r"'(?P<given>\w+)', expecting type '(?P<expected>\w+)'")
_OUT_OF_RANGE = re.compile(r'Parameter (?P<name>\S+) out of range\.? Min: (?P<low>[^,]+), '
                           r'Max: (?P<high>[^,]+), value: (?P<value>.*?)(: (?P=name))?$')
_NOT_A_STEP = re.compile(r'The parameter value for (?P<name>\S+) is not (a valid step|close '
                         r'enough to a valid step)\. Min: (?P<low>[^,]+), max: (?P<high>[^,]+), '
                         r'value: (?P<value>[^,]+), step: (?P<step>[^:]+)')
_PARAMETER_ERRORS = (InvalidParameterTypeException, InvalidParameterValueException,
                     ParameterUninitializedException)


def parameter_error_text(err: Exception) -> str:
    """One line naming the parameter, its value and what it must be, from an rclpy parameter
    exception (a mistyped or out-of-range ``-p NAME:=VALUE`` or params-file entry)."""
    text = str(err)
    match = _WRONG_TYPE.search(text)
    if match:
        hint = (' (write it with a decimal point)'
                if (match['given'], match['expected']) == ('INTEGER', 'DOUBLE') else '')
        return (f"parameter {match['name']}: {match['value']!r} has type {match['given']}, "
                f"expected {match['expected']}{hint}")
    match = _OUT_OF_RANGE.search(text)
    if match:
        return (f"parameter {match['name']}: {match['value']} is outside the allowed range "
                f"[{match['low']}, {match['high']}]")
    match = _NOT_A_STEP.search(text)
    if match:
        return (f"parameter {match['name']}: {match['value']} is not in [{match['low']}, "
                f"{match['high']}] in steps of {match['step']}")
    return text


def command_line_error_text(err: Exception) -> str:
    """One line from rcl's refusal of the command line (a malformed ``--ros-args``), without
    rcl's source location; an empty value (``-p NAME:=``) gets the spelling rcl accepts."""
    text = re.sub(r'^failed to initialize rcl: ', '', str(err))
    text = re.sub(r'(\. Error: error not set)?, at \S+:\d+$', '', text)
    hint = (" (an empty string is written NAME:=\"''\")"
            if re.search(r"rule: '-p [^']*:='", text) else '')
    return f'bad command line: {text}{hint}'


def init_or_exit(name: str, args) -> None:
    """rclpy.init; one line and exit code 2 if rcl refuses the command line. rcl logs its own
    'Failed to parse global arguments' to stderr first: stderr (fd 2, written by C) is held in a
    file during the init and passed on only when the init succeeds."""
    sys.stderr.flush()
    saved_stderr = os.dup(2)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            rclpy.init(args=args)
        except rclpy_implementation.RCLError as err:
            failure = err
        else:
            failure = None
        finally:
            os.dup2(saved_stderr, 2)
            os.close(saved_stderr)
        if failure is not None:
            print(f'{name}: {command_line_error_text(failure)}', file=sys.stderr, flush=True)
            raise SystemExit(2) from None
        held.seek(0)
        os.write(2, held.read())


def make_node_or_exit(name: str, make_node: Callable):
    """``make_node()``; a ValueError (a bad parameter or input file) or a parameter that rclpy
    refuses (wrong type, outside its descriptor's range, not set) is the user's mistake: one line
    naming ``name`` and the problem, rclpy shut down, exit code 2, no traceback."""
    try:
        return make_node()
    except _PARAMETER_ERRORS as err:
        print(f'{name}: {parameter_error_text(err)}', file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        raise SystemExit(2) from None
    except ValueError as err:
        print(f'{name}: {err}', file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        raise SystemExit(2) from None


def run_node(name: str, make_node: Callable, args=None,
             spin: Optional[Callable] = None) -> None:
    """rclpy.init, build the node, spin it (``spin(node, executor)``, default: until shutdown),
    shut down. A ValueError while building (a bad parameter or input file) or a parameter that
    rclpy refuses (wrong type, outside its descriptor's range, not set) is the user's mistake:
    one line naming the node and the problem, exit code 2, no traceback. So is a command line
    rcl cannot parse."""
    init_or_exit(name, args)
    node = make_node_or_exit(name, make_node)
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        (spin or spin_until_shutdown)(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


# A Trigger request left unanswered this long (s) is sent again, then after twice as long, and
# so on within the caller's timeout. Fast DDS drops a response when the server's reply writer has
# not matched the client's reader within 100 ms of the request ("failed to send response
# (timeout): client will not receive response" in the server's log), which discovery on a loaded
# machine can take; the request was carried out, and every Trigger service of the graph answers
# a repeat of what it has just done as a success (arm when armed, finish after finish, ...).
FIRST_REPEAT_S = 1.0


def call_trigger(client, service: str, timeout_s: float, error: type,
                 unavailable_hint: str = '') -> str:
    """Call a std_srvs/Trigger ``client`` (its server ``service``, the name in messages) from a
    thread that does not spin its node (an executor spins it elsewhere) and wait for the answer,
    asking again after FIRST_REPEAT_S, 2 FIRST_REPEAT_S, ... s (the servers are idempotent); its
    message on success, else ``error`` (an Exception class) naming the service: not available
    (with ``unavailable_hint``) within ``timeout_s`` s, or no answer within ``timeout_s`` s
    more, or the refusal."""
    if not client.wait_for_service(timeout_sec=timeout_s):
        raise error(f'service {service} not available after {timeout_s:.0f} s{unavailable_hint}')
    deadline = time.monotonic() + timeout_s
    answered = threading.Event()
    requests, repeat_s = [], FIRST_REPEAT_S
    try:
        while True:
            requests.append(client.call_async(Trigger.Request()))
            requests[-1].add_done_callback(lambda _: answered.set())
            if answered.wait(max(0.0, min(repeat_s, deadline - time.monotonic()))):
                break
            if time.monotonic() >= deadline:
                raise error(f'service {service} did not answer within {timeout_s:.0f} s '
                            f'({len(requests)} requests)')
            repeat_s *= 2.0
    finally:
        for request in requests:
            if not request.done():
                client.remove_pending_request(request)
    # the oldest request answered: a repeat's answer only stands in for a lost one
    response = next(request for request in requests if request.done()).result()
    if not response.success:
        raise error(f'{service}: {response.message}')
    return response.message
