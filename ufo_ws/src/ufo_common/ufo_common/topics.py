"""The topic contract of a ufo graph: name, type, QoS and rate of every topic and service.

Nodes, tests, the recorder and docs/topics.md take their names from here. Names are relative
(``imu``, ``rotor_thrusts``): a node resolves them under its namespace, ``/ufo`` unless remapped
(``--ros-args -r __ns:=/uav1`` moves a whole graph). ``/diagnostics`` and ``/clock`` are ROS-wide
and stay absolute. ROS-free: QoS is named here (``qos``) and built by ``ufo_common.qos``.

QoS names: 'sensor' (keep last, reliability a node parameter: best effort on hardware, reliable in
the lockstep sim), 'reliable' (keep last, reliable, volatile), 'latched' (reliable,
transient local: a late subscriber gets the last message(s)).
"""
import dataclasses
import re
from dataclasses import dataclass
from typing import Optional

DEFAULT_NAMESPACE = '/ufo'


@dataclass(frozen=True)
class Topic:
    """name: relative to the graph's namespace; type: 'pkg/msg/Name'; qos: a QoS name (module
    docstring); depth: history depth; rate_hz: nominal rate, Hz (None: on events);
    publishers, subscribers: node names; description: one line."""
    name: str
    type: str
    qos: str
    depth: int
    rate_hz: Optional[float]
    publishers: tuple
    subscribers: tuple
    description: str


@dataclass(frozen=True)
class Service:
    """name: relative to the graph's namespace; type: 'pkg/srv/Name'; server: node name."""
    name: str
    type: str
    server: str
    description: str


def absolute(name: str, namespace: str = DEFAULT_NAMESPACE) -> str:
    """``name`` resolved under ``namespace`` ('/ufo' -> '/ufo/imu'); absolute names pass."""
    if name.startswith('/'):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def module_imu_topic(module_id: int) -> str:
    """Module ``module_id``'s IMU topic, relative: 0 = control module, 1..N propelling."""
    return f'module_{module_id}/imu'


_MODULE_IMU_NAME = re.compile(r'module_(\d+)/imu')


def module_imu_id(name: str, namespace: str = DEFAULT_NAMESPACE) -> Optional[int]:
    """The module index of a module IMU topic, relative or absolute under ``namespace``
    ('/ufo/module_3/imu' -> 3); None for any other name."""
    prefix = namespace.rstrip('/') + '/'
    relative = name[len(prefix):] if name.startswith(prefix) else name
    match = _MODULE_IMU_NAME.fullmatch(relative)
    return int(match.group(1)) if match else None


def module_imu(module_id: int) -> Topic:
    """Module ``module_id``'s IMU topic (MODULE_IMU with its name)."""
    return dataclasses.replace(MODULE_IMU, name=module_imu_topic(module_id))


# --- topics ----------------------------------------------------------------------------------
# depth: the history of the ordinary endpoint; a node whose endpoint deliberately differs (the
# sim's deep publishers, the bridge's best-effort command reader) overrides it where it builds
# the profile (ufo_common.qos.topic_qos) and says why there.
IMU = Topic(
    'imu', 'sensor_msgs/msg/Imu', 'sensor', 10, 150.0, ('sim', 'mavlink_bridge'),
    ('controller',),
    "flight controller's IMU: orientation world ENU from body FLU, rates, accelerations; each "
    'sample clocks one control step')
MOCAP_POSE = Topic(
    'mocap/pose', 'geometry_msgs/msg/PoseStamped', 'sensor', 10, 75.0, ('sim', 'mocap'),
    ('controller', 'mavlink_bridge'),
    'motion-capture pose of the reference point, world ENU, stamped when taken (100-300 ms '
    'late in the sim)')
MODULE_IMU = Topic(
    'module_<i>/imu', 'sensor_msgs/msg/Imu', 'sensor', 10, 100.0,
    ('sim', 'imu_driver'), ('imu_aggregator',),
    'module i\'s IMU in its own frame, no orientation (0 = control module, 1..N propelling)')
IMU_SET = Topic(
    'imu_set', 'ufo_msgs/msg/ImuSet', 'latched', 6000, 100.0, ('imu_aggregator',),
    ('calibration',),
    'the N+1 module samples of one tick, time-aligned; 60 s kept for a late or slow reader')
CALIBRATION_PROGRESS = Topic(
    'calibration/progress', 'ufo_msgs/msg/CalibrationProgress', 'reliable', 100, 100.0,
    ('calibration',), ('demo',),
    'per set taken while calibrating: count, duration, RMS body rate per axis')
CONFIG_MATRIX = Topic(
    'config_matrix', 'ufo_msgs/msg/ConfigurationMatrix', 'latched', 1, None, ('calibration',),
    ('controller', 'recorder', 'demo'),
    'the calibrated A-hat with mass, inertia, module poses, max thrusts (late readers get it)')
ROTOR_THRUSTS = Topic(
    'rotor_thrusts', 'ufo_msgs/msg/RotorThrusts', 'reliable', 200, 150.0, ('controller',),
    ('sim', 'mavlink_bridge', 'recorder'),
    'thrust per propelling module, N, stamped with the imu sample it answers')
CONTROLLER_STATE = Topic(
    'controller/state', 'ufo_msgs/msg/ControllerState', 'reliable', 200, 50.0,
    ('controller',), ('recorder',),
    'mode, sliding variable, tracking errors, A-hat, thrusts, mocap age (every '
    'state_divider-th step)')
SETPOINT = Topic(
    'setpoint', 'ufo_msgs/msg/FlatSetpoint', 'reliable', 200, 50.0, ('controller',),
    ('recorder',), 'flat-output setpoint of the mission, world ENU (with controller/state)')
FLIGHT_EVENTS = Topic(
    'flight_events', 'ufo_msgs/msg/FlightEvent', 'latched', 100, None, ('controller',),
    ('recorder',),
    "the supervisor's events: commands, refusals, failsafe, watchdog (the last 100 kept)")
GROUND_TRUTH = Topic(
    'sim/ground_truth', 'nav_msgs/msg/Odometry', 'reliable', 1000, 50.0, ('sim',),
    ('recorder', 'demo'),
    "the sim's true state of the reference point: pose world ENU, twist body FLU")
DIAGNOSTICS = Topic(
    '/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', 'reliable', 10, 1.0,
    ('controller', 'imu_aggregator', 'mavlink_bridge', 'imu_driver'), ('calibration',),
    'ROS-wide node health, once a second per node; the calibration reads the '
    "aggregator's per-module counts")
CLOCK = Topic(
    '/clock', 'rosgraph_msgs/msg/Clock', 'reliable', 10, 50.0, ('sim',),
    ('every node under use_sim_time',),
    'sim time, every clock_divider-th tick (rate in sim time)')

ALL_TOPICS = (IMU, MOCAP_POSE, MODULE_IMU, IMU_SET, CALIBRATION_PROGRESS, CONFIG_MATRIX,
              ROTOR_THRUSTS, CONTROLLER_STATE, SETPOINT, FLIGHT_EVENTS, GROUND_TRUTH,
              DIAGNOSTICS, CLOCK)
# What a flight recording holds (the recorder's default topics).
FLIGHT_RECORDING = (GROUND_TRUTH, MOCAP_POSE, ROTOR_THRUSTS, CONTROLLER_STATE, SETPOINT,
                    CONFIG_MATRIX, FLIGHT_EVENTS)

# --- services (all std_srvs/srv/Trigger) ----------------------------------------------------
TRIGGER = 'std_srvs/srv/Trigger'
CALIBRATION_START = Service('calibration/start', TRIGGER, 'calibration',
                            'start collecting imu_set: turn the vehicle by hand')
CALIBRATION_FINISH = Service('calibration/finish', TRIGGER, 'calibration',
                             'solve, publish config_matrix and write output_file')
ARM = Service('arm', TRIGGER, 'controller', 'arm (refused without A-hat, imu or mocap)')
DISARM = Service('disarm', TRIGGER, 'controller', 'stop the motors')
TAKEOFF = Service('takeoff', TRIGGER, 'controller', 'take off and fly the mission')
LAND = Service('land', TRIGGER, 'controller', 'land and disarm')
SIM_RESUME = Service('sim/resume', TRIGGER, 'sim', 'go on from a pause_times pause')
FC_OFFBOARD = Service('fc/offboard', TRIGGER, 'mavlink_bridge',
                      'PX4 to offboard mode (needs rotor_thrusts streaming)')
FC_ARM = Service('fc/arm', TRIGGER, 'mavlink_bridge', 'arm PX4')
FC_DISARM = Service('fc/disarm', TRIGGER, 'mavlink_bridge',
                    'disarm PX4 (PX4 refuses it in the air)')
FC_FORCE_DISARM = Service('fc/force_disarm', TRIGGER, 'mavlink_bridge',
                          'disarm PX4 at once, in the air too')
# By request name of ufo_hardware.core.fc_commands.REQUESTS.
FC_REQUEST_SERVICES = {'offboard': FC_OFFBOARD, 'arm': FC_ARM, 'disarm': FC_DISARM,
                       'force_disarm': FC_FORCE_DISARM}

ALL_SERVICES = (CALIBRATION_START, CALIBRATION_FINISH, ARM, DISARM, TAKEOFF, LAND, SIM_RESUME,
                FC_OFFBOARD, FC_ARM, FC_DISARM, FC_FORCE_DISARM)


def _rate(topic: Topic) -> str:
    return 'on events' if topic.rate_hz is None else f'{topic.rate_hz:g} Hz'


def markdown_table(namespace: str = DEFAULT_NAMESPACE) -> str:
    """docs/topics.md: the topics and services of the contract, names resolved under
    ``namespace``, as Markdown (``python -m ufo_common.topics`` prints it)."""
    lines = ['# Topics and services', '',
             'Generated from `ufo_common/topics.py` by `python -m ufo_common.topics > '
             'docs/topics.md` (a test fails when the two differ). Names are relative to the '
             f"graph's namespace, here the default `{namespace}`: `--ros-args -r __ns:=/uav1` "
             'moves every node of a graph (`demo.sh --namespace uav1`); `/diagnostics` and '
             '`/clock` are ROS-wide. QoS: *sensor* keep last, reliability a node parameter '
             '(best effort on hardware, reliable in the lockstep sim), volatile; *reliable* '
             'keep last, reliable, volatile; *latched* reliable, transient local (a late '
             'reader gets the last `depth` messages). Rates are nominal (the paper platform '
             'in the sim); the sim publishes its sensor topics reliable with a depth of 1000.',
             '', '## Topics', '',
             '| topic | type | QoS | depth | rate | publishers | subscribers | description |',
             '|---|---|---|---|---|---|---|---|']
    for topic in ALL_TOPICS:
        lines.append(f'| `{absolute(topic.name, namespace)}` | `{topic.type}` | {topic.qos} | '
                     f'{topic.depth} | {_rate(topic)} | {", ".join(topic.publishers)} | '
                     f'{", ".join(topic.subscribers)} | {topic.description} |')
    lines += ['', '## Services', '', '| service | type | server | description |',
              '|---|---|---|---|']
    for service in ALL_SERVICES:
        lines.append(f'| `{absolute(service.name, namespace)}` | `{service.type}` | '
                     f'{service.server} | {service.description} |')
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    print(markdown_table(), end='')
