"""The circle flights of the experiments (issue 9): their jobs, their plan inside the arena and
their table; and the model-error table's verdicts."""

import math

from ufo_control.core.trajectory import HelixSegment
from ufo_sim.core.metrics import ARENA_HALF_WIDTH_M
from ufo_sim.experiment_report import (TARGET_CIRCLE_CM, ReportContext, circle_section,
                                       model_error_section)
from ufo_sim.experiments import CIRCLE_PLAN, CIRCLE_START_XY, KINDS, plan


def test_the_circle_is_1_m_at_1_m_s_and_stays_in_the_arena():
    segment = HelixSegment(0.0, CIRCLE_PLAN.duration_s, [*CIRCLE_START_XY, 0.8],
                           CIRCLE_PLAN.radius_m, CIRCLE_PLAN.turns, CIRCLE_PLAN.climb_m, 0.0)
    times = [CIRCLE_PLAN.duration_s * i / 2000 for i in range(2001)]
    samples = [segment.sample(t) for t in times]
    path = sum(math.dist(a.position, b.position) for a, b in zip(samples, samples[1:]))
    assert abs(path / CIRCLE_PLAN.duration_s - 1.0) < 1e-3      # m/s on average
    assert max(abs(v) for s in samples for v in s.position[:2]) <= CIRCLE_PLAN.radius_m + 1e-9
    assert CIRCLE_PLAN.radius_m < ARENA_HALF_WIDTH_M
    assert all(abs(s.position[2] - 0.8) < 1e-12 for s in samples)


def test_the_circle_jobs_are_in_the_plan():
    jobs = [j for j in plan(quick=False) if j.kind == 'circle']
    assert {(j.profile, j.algorithm, j.platform) for j in jobs} == {
        ('hardware', a, p) for a in ('ufo', 'se3') for p in 'AE'}
    assert sum(j.profile == 'hardware' and j.algorithm == 'ufo' for j in jobs) == 10   # 5 seeds
    assert KINDS['circle'].initial_xy_m == CIRCLE_START_XY
    assert KINDS['circle'].flight_config(
        KINDS['helix'].flight_config(_trajectory_config())).helix == CIRCLE_PLAN
    assert any(j.kind == 'circle' for j in plan(quick=True))


def _trajectory_config():
    from ufo_control.core.flight import FlightConfig
    from ufo_sim.experiments import _controller_parameters
    return FlightConfig.from_parameters(_controller_parameters(KINDS['circle']))


def result(platform, algorithm, errors, crashed=False):
    return {'job': {'kind': 'circle', 'platform': platform, 'algorithm': algorithm,
                    'profile': 'hardware'},
            'crashed': crashed,
            'stage_error_cm': None if crashed else {'S3': {'mean_abs': dict(zip('xyz', errors))}}}


def test_the_circle_table_gives_each_platform_and_algorithm_its_verdict():
    results = [result('A', 'ufo', (1.0, 1.2, 0.3)), result('A', 'ufo', (1.4, 1.0, 0.5)),
               result('A', 'se3', (6.0, 7.0, 8.0)), result('E', 'ufo', (1.0, 1.0, 1.0)),
               result('E', 'ufo', None, crashed=True)]
    lines = circle_section(results, ReportContext({}, None, None, 'hardware'))
    rows = {tuple(cell.strip() for cell in line.split('|')[1:3]): line for line in lines
            if line.startswith('| A |') or line.startswith('| E |')}
    assert '1.20 ± 0.20 / 1.10 ± 0.10 / 0.40 ± 0.10' in rows[('A', 'ufo')]
    assert rows[('A', 'ufo')].endswith('| 1.40 cm |')
    assert rows[('A', 'se3')].endswith('| 8.00 cm |')
    assert '| 2 | 1 |' in rows[('E', 'ufo')]
    assert '- A ufo: met (worst flight and axis 1.40' in '\n'.join(lines)
    assert '- A se3: NOT met (worst flight and axis 8.00' in '\n'.join(lines)
    assert '- E ufo: NOT met' in '\n'.join(lines)
    assert f'<= {TARGET_CIRCLE_CM:g} cm' in '\n'.join(lines)


def model_error_result(platform, peak_cm, convergence_s):
    """A model-error flight whose x error peaks at ``peak_cm`` at 2 s and stays 0.2 cm after."""
    trace = [[0.2] * 60, [0.0] * 60, [0.0] * 60]
    trace[0][4] = peak_cm
    trace[0][30] = 1.8                 # a turbulence peak after 10 s (a 0.5 s sample)
    return {'job': {'kind': 'model_error', 'platform': platform, 'algorithm': 'ufo',
                    'profile': 'hardware', 'a_hat_error': 0.2, 'payload_guess_error': -0.4},
            'crashed': False, 'trace': trace, 'convergence_s': convergence_s,
            'hover_error_cm': {'t20_50': dict.fromkeys('xyz', 0.3)}}


def test_the_model_error_verdict_is_the_peak_and_the_convergence_by_10_s():
    results = [model_error_result('A', 8.0, 6.5), model_error_result('A', 9.0, 9.5),
               model_error_result('D', 12.0, 6.0), model_error_result('F', 5.0, 11.0),
               model_error_result('E', 5.0, None)]
    text = '\n'.join(model_error_section(results, ReportContext({}, None, None, 'hardware')))
    assert '- A ufo: met (largest 9.00 cm, converged by 9.5 s, 0 crashed)' in text
    assert '| A | ufo | 2 | 0 | 8.50 / 9.00 | 1.80 / 1.80 |' in text    # the sample, shown
    assert '- D ufo: NOT met (largest 12.00 cm' in text
    assert '- F ufo: NOT met (largest 5.00 cm, converged by 11.0 s' in text
    assert '- E ufo: NOT met (largest 5.00 cm, not converged' in text
