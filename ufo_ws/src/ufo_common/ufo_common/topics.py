"""The topic contract of a ufo graph: the names every node, test and tool uses."""


def module_imu_topic(module_id: int) -> str:
    """Module ``module_id``'s IMU (sensor_msgs/Imu): 0 = control module, 1..N propelling."""
    return f'/ufo/module_{module_id}/imu'
