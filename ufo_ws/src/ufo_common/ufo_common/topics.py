"""The topic contract of a ufo graph: name, type, QoS and rate of every topic and service.

Nodes, tests, the recorder and docs/topics.md take their names from here. Names are relative
(``imu``, ``rotor_thrusts``): a node resolves them under its namespace, ``/ufo`` unless remapped
(``--ros-args -r __ns:=/uav1`` moves a whole graph). ``/diagnostics`` and ``/clock`` are ROS-wide
and stay absolute. ROS-free: QoS is named here (``qos``) and built by ``ufo_common.qos``.

QoS names: 'sensor' (keep last, reliability a node parameter: best effort on hardware, reliable in
the lockstep sim), 'reliable' (keep last, reliable, volatile), 'latched' (reliable,
transient local: a late subscriber gets the last message(s)).
"""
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
