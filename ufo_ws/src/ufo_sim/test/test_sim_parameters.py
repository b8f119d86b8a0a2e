"""Runtime parameter changes on the sim node in-process: its output settings are taken at once,
everything that built the engine is refused with the reason (never silently ignored)."""

import rclpy
from rclpy.parameter import Parameter

from ufo_sim.sim_node import RUNTIME_PARAMETERS, SimNode


def test_output_settings_are_taken_the_engine_s_refused():
    rclpy.init()
    try:
        sim = SimNode(parameter_overrides=[Parameter('platform', value='A'),
                                           Parameter('calibration_seconds', value=0.0)])
        (result,) = sim.set_parameters([Parameter('clock_divider', value=6)])
        assert result.successful, result.reason
        assert sim._clock_divider == 6
        for name, value in (('seed', 7), ('imu.accel_bias_sigma', 0.1),
                            ('mocap.latency_max', 0.5)):
            (result,) = sim.set_parameters([Parameter(name, value=value)])
            assert not result.successful
            assert result.reason == (f'refused: {name}: fixed once the sim runs (restart it); '
                                     f'changeable: {", ".join(RUNTIME_PARAMETERS)}')
        assert sim.get_parameter('seed').value == 0
        assert sim.engine.config.imu_errors.accel_bias_sigma == 0.05
        sim.destroy_node()
    finally:
        rclpy.shutdown()
