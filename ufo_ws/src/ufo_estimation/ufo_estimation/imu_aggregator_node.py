"""imu_aggregator: time-aligns the N+1 module IMUs into one /ufo/imu_set per tick.

Thin node around ufo_estimation.core.aggregator.ImuAligner, whose tick grid follows the modules'
sampling phases (calibrate_bag aligns a bag with the same class, so it gets the node's sets):
stale, duplicate and non-finite samples are dropped and counted; the counts go to /diagnostics
once a second, in total and per module (module_<i>_accepted, module_<i>_dropped_<reason>,
module_<i>_newest_stamp: the calibration node reads them to name a module that stops the sets).
"""

from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import Imu
from ufo_msgs.msg import ImuSet

from ufo_estimation.core.aggregator import (AGGREGATOR_STATUS_NAME, AlignerConfig, ImuAligner,
                                           module_counts_to_pairs)
from ufo_common.core.arrays import float64_field
from ufo_common.core.parameters import nested, parameter
from ufo_common.core.stamps import stamp_seconds
from ufo_common.node_support import DURABILITY, RELIABILITY, declare_config, run_node
from ufo_common.qos import topic_qos
from ufo_common.stamps import time_msg
from ufo_common.topics import DEFAULT_NAMESPACE, DIAGNOSTICS, IMU_SET, module_imu

# IMU_SET is latched with 60 s of history (ufo_common.topics): a calibration node matched late
# (discovery takes a moment when a graph starts) still gets every set, and so does one that a
# loaded CPU leaves seconds behind (a reliable writer drops what falls out of its history
# unacknowledged: with 5 s, a demo beside a CPU-bound job lost a fifth of its sets).
MODULE_IMU_DEPTH = 1000   # 10 s of samples per module: the aggregator may fall behind as long


@dataclass(frozen=True)
class ImuAggregatorConfig:
    """The imu_aggregator node's parameters, all read-only (the subscriptions, their QoS and the
    aligner's tick grid are made once; a runtime change is refused by name)."""
    num_propelling_modules: int = parameter(4, low=4, high=32, read_only=True,
                                            description='N: propelling modules (module IMUs are '
                                                        '0..N)')
    aligner: AlignerConfig = nested(AlignerConfig, prefix='')
    reliability: str = parameter(
        'best_effort', choices=tuple(RELIABILITY), read_only=True,
        description='QoS reliability of the module IMU subscriptions: best_effort matches every '
                    'driver; reliable: no loss from a reliable publisher')
    durability: str = parameter(
        'volatile', choices=tuple(DURABILITY), read_only=True,
        description='QoS durability of the module IMU subscriptions: volatile matches every '
                    'driver; transient_local also gets the samples a transient-local publisher '
                    '(the sim) sent before the subscription matched (the demo)')


class ImuAggregatorNode(Node):

    def __init__(self, **kwargs):
        super().__init__('imu_aggregator', namespace=kwargs.pop('namespace', DEFAULT_NAMESPACE),
                         **kwargs)
        config = declare_config(self, ImuAggregatorConfig)
        # N+1 streams arrive in bursts when the CPU is busy, and a sample lost from one module
        # costs the whole set of its tick: a deep queue.
        module_qos = topic_qos(module_imu(0), config.reliability, depth=MODULE_IMU_DEPTH,
                               durability=config.durability)
        self._num_modules = config.num_propelling_modules + 1
        aligner = config.aligner
        self._aligner = ImuAligner(self._num_modules, period_s=aligner.period_s,
                                   tolerance_s=aligner.tolerance_s, max_age_s=aligner.max_age_s)
        self._set_pub = self.create_publisher(ImuSet, IMU_SET.name, topic_qos(IMU_SET))
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS.name,
                                               topic_qos(DIAGNOSTICS))
        self._module_subs = [
            self.create_subscription(Imu, module_imu(module_id).name, self._on_sample(module_id),
                                     module_qos)
            for module_id in range(self._num_modules)]
        self._module_topics = [subscription.topic_name for subscription in self._module_subs]
        self.create_timer(1.0, self._publish_diagnostics)

    @property
    def hand_off_topics(self) -> tuple:
        """The resolved module IMU topics the node reads, module 0 first (the in-process
        hand-off connects it to a sim that writes the same)."""
        return tuple(self._module_topics)

    def hand_off_samples(self) -> list:
        """In-process hand-off (sim_graph): drops the module IMU subscriptions and returns the
        callbacks, module 0 first, that the in-process sim calls with each sample it publishes
        instead (the topics stay on DDS for every other reader, the calibration recorder's)."""
        for subscription in self._module_subs:
            self.destroy_subscription(subscription)
        self._module_subs = []
        return [self._on_sample(module_id) for module_id in range(self._num_modules)]

    def _on_sample(self, module_id: int):
        def on_sample(msg: Imu) -> None:
            stamp = stamp_seconds(msg.header.stamp)
            w, a = msg.angular_velocity, msg.linear_acceleration
            # tuples: the aligner makes its own arrays of them (one copy, not two)
            verdict = self._aligner.add(module_id, stamp, (w.x, w.y, w.z), (a.x, a.y, a.z))
            if verdict != 'accepted':
                self.get_logger().warning(
                    f'{self._module_topics[module_id]}: sample dropped ({verdict})',
                    throttle_duration_sec=2.0)
                return
            for imu_set in self._aligner.pop_sets():
                self._set_pub.publish(self._to_msg(imu_set))
        return on_sample

    def _to_msg(self, imu_set) -> ImuSet:
        msg = ImuSet()
        msg.header.stamp = time_msg(imu_set.stamp_s)
        msg.header.frame_id = 'base_link'
        msg.stamps = float64_field(imu_set.stamps)
        msg.angular_velocity = float64_field(imu_set.gyro)
        msg.linear_acceleration = float64_field(imu_set.accel)
        return msg

    def _publish_diagnostics(self) -> None:
        counts = self._aligner.drop_counts
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK if not any(counts.values()) else DiagnosticStatus.WARN,
            name=AGGREGATOR_STATUS_NAME, hardware_id='module_imus',
            message=f'{self._aligner.emitted} sets, {sum(counts.values())} samples dropped')
        status.values = [KeyValue(key='sets_emitted', value=str(self._aligner.emitted))] + [
            KeyValue(key=f'dropped_{reason}', value=str(count)) for reason, count in counts.items()
        ] + [KeyValue(key=key, value=value)
             for key, value in module_counts_to_pairs(self._aligner.module_counts())]
        diag = DiagnosticArray()
        diag.header.stamp = self.get_clock().now().to_msg()
        diag.status = [status]
        self._diag_pub.publish(diag)


def main(args=None):
    run_node('imu_aggregator', ImuAggregatorNode, args)


if __name__ == '__main__':
    main()
