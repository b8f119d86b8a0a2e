"""The closed loop's IMU alignment against calibrate_bag's on the same sim samples: modules
sampling at their own phases, up to 6 ms off the fixed grid k * 10 ms, with stamp jitter."""

import inspect

import numpy as np
from ament_index_python.packages import get_package_share_directory
from ufo_estimation.core.aggregator import ImuAligner
from ufo_common.core.modules import load_modules
from ufo_common.core.stamps import message_time
from ufo_estimation.core.recording import ModuleStream, align_streams

from ufo_sim.core.closed_loop import fly_mission
from ufo_sim.core.engine import SimConfig, SimulationEngine
from ufo_sim.core.platform import build_model, load_platform, paper_platform_path
from ufo_sim.core.sensors import ImuErrorConfig

MODULES = load_modules(f'{get_package_share_directory("ufo_bringup")}/config/'
                       f'modules_paper.yaml')


def test_the_closed_loop_aligner_keeps_every_set_calibrate_bag_keeps():
    model = build_model(load_platform(paper_platform_path('A')), MODULES)
    errors = ImuErrorConfig(sample_phase_max_s=0.006, stamp_jitter_sigma_s=0.0005,
                            read_delay_max_s=0.002)
    config = SimConfig(calibration_seconds=10.0, calibration_still_seconds=1.0,
                       imu_errors=errors)
    # The aligner as fly_mission builds it, fed as it feeds it: each tick's samples in turn.
    settings = {name: inspect.signature(fly_mission).parameters[f'aligner_{name}'].default
                for name in ('period_s', 'tolerance_s', 'max_age_s')}
    aligner = ImuAligner(model.num_rotors + 1, **settings)
    online, samples = [], []
    with SimulationEngine(model, config, np.random.default_rng(4)) as engine:
        out = engine.start()
        while engine.phase == 'calibration':
            for sample in out.module_imu:
                aligner.add(sample.module_id, message_time(sample.stamp_s), sample.gyro,
                            sample.accel)
                samples.append(sample)
            online += aligner.pop_sets()
            out = engine.advance(np.zeros(model.num_rotors))
        phases = np.array([imu.sample_phase_s for imu in engine._imus])
    # The test can fail: a module samples more than 4 ms off the fixed grid, where its 1.5 ms of
    # stamp jitter would cross the middle between two ticks.
    assert phases.max() > 0.0045
    streams = [ModuleStream(str(i), *(np.array([message_time(s.stamp_s) if key == 'stamp_s'
                                                else getattr(s, key)
                                                for s in samples if s.module_id == i])
                                      for key in ('stamp_s', 'gyro', 'accel')))
               for i in range(model.num_rotors + 1)]
    offline = align_streams(streams)
    ticks = min(stream.stamps.size for stream in streams)
    # Every tick but the last, which no module has overtaken when the samples end.
    assert offline.stamps.size == len(online) == ticks - 1
    np.testing.assert_array_equal(np.stack([s.stamps for s in online]), offline.module_stamps)
    np.testing.assert_array_equal(np.stack([s.accel for s in online]), offline.accel)
