"""The experiment pipeline: one short flight through fly() and the report it feeds."""

import numpy as np

from ufo_sim.experiment_report import write_report
from ufo_sim.experiments import Job, fly, plan


def test_a_short_hover_flight_reports_its_figures(tmp_path):
    result = fly(Job('hover', 'A', 1, calibration_s=12.0, flight_s=40.0))
    assert result['crashed'] is False, result['crash_reason']
    errors = result['hover_error_cm']['t20_50']
    assert errors is not None and max(errors.values()) < 3.0
    assert result['calibration']['position_rmse_cm'] < 1.0
    assert len(result['trace']) == 3 and len(result['trace'][0]) == len(result['lyapunov'])
    random_result = fly(Job('random', None, 2, 12.0, 25.0, num_modules=6))
    path = write_report([result, random_result], tmp_path, wall_s=12.0, workers=1, quick=True)
    text = path.read_text()
    assert '| A | 1 | 0 |' in text
    assert 'paper, all 30' in text and '9.8 / 7.0 / 2.5' in text
    assert 'random platforms' in text
    for name in ('hover_errors.png', 'hover_lyapunov.png'):
        assert (tmp_path / 'figures' / name).stat().st_size > 0


def test_the_full_plan_is_the_issue_s():
    jobs = plan(quick=False)
    hover = [j for j in jobs if j.kind == 'hover']
    assert sorted({j.platform for j in hover}) == list('ABCDEF') and len(hover) == 30
    assert all(j.flight_s == 120.0 for j in hover)
    assert len([j for j in jobs if j.kind == 'paper']) == 30
    assert {j.platform for j in jobs if j.kind == 'ablation'} == {'A', 'D'}
    random = [j for j in jobs if j.kind == 'random']
    assert len(random) == 100 and set(np.unique([j.num_modules for j in random])) == set(
        range(4, 9))
