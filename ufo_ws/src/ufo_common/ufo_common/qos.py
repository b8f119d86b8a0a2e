"""The rclpy QoS profile of a contract topic (ufo_common.topics): the one place profiles are built.

'sensor': keep last ``depth``, the reliability the node's parameter gives, volatile;
'reliable': keep last, reliable, volatile; 'latched': keep last, reliable, transient local.
"""

from typing import Optional

from rclpy.qos import QoSProfile

from ufo_common.node_support import sensor_qos
from ufo_common.topics import Topic

# reliability, durability of each QoS name (None: the node's parameter)
QOS_POLICIES = {'sensor': (None, 'volatile'), 'reliable': ('reliable', 'volatile'),
                'latched': ('reliable', 'transient_local')}


def topic_qos(topic: Topic, reliability: Optional[str] = None, depth: Optional[int] = None,
              durability: Optional[str] = None) -> QoSProfile:
    """``topic``'s profile (keep last ``topic.depth``). A 'sensor' topic needs ``reliability``
    ('best_effort' or 'reliable', a node parameter). ``reliability``, ``depth`` and
    ``durability`` override the contract for an endpoint that deliberately differs (its node
    says why). ValueError naming the topic otherwise."""
    if topic.qos not in QOS_POLICIES:
        raise ValueError(f'{topic.name}: unknown QoS {topic.qos!r} (one of {list(QOS_POLICIES)})')
    default_reliability, default_durability = QOS_POLICIES[topic.qos]
    reliability = reliability or default_reliability
    if reliability is None:
        raise ValueError(f'{topic.name}: a sensor topic needs the reliability (a node parameter)')
    return sensor_qos(reliability, depth if depth is not None else topic.depth,
                      durability or default_durability)
