"""The campaign runner: a real LocalCluster, the results table, failure rows and --resume."""

import json

import pytest
from ufo_sim.campaign import (FAILED, OK, CampaignError, ResultsTable, failure_row, flight_row,
                              job_key, latest_rows, read_table, run_campaign)
from ufo_sim.experiments import Job, fly, main

SHORT = Job('hover', 'A', 1, calibration_s=5.0, flight_s=10.5)      # 17.5 s of sim


def test_a_campaign_on_a_local_cluster_records_flights_and_failures_and_resumes(tmp_path,
                                                                                capsys):
    """Two flights on a real LocalCluster: the one whose profile file does not exist raises in
    its worker and becomes a failure row; --resume flies only that one again."""
    table = tmp_path / 'results.jsonl'
    broken = Job('hover', 'A', 2, 5.0, 10.5, profile=str(tmp_path / 'missing.yaml'))
    rows = run_campaign([SHORT, broken], fly, table=table, workers=2)
    assert [row['status'] for row in rows] == [OK, FAILED]
    assert rows[0]['crashed'] is False and rows[0]['cpu_s'] > 0.0
    assert rows[1]['job'] == {**broken.__dict__}
    assert rows[1]['error_type'] == 'SimProfileError' and 'missing.yaml' in rows[1]['error']
    written = read_table(table)
    assert [row['key'] for row in written] == [job_key(SHORT), job_key(broken)] or \
        [row['key'] for row in written] == [job_key(broken), job_key(SHORT)]
    assert '   2/2  1 failed' in capsys.readouterr().out

    again = run_campaign([SHORT, broken], fly, table=table, workers=1, resume=True)
    assert again[0] == {key: value for key, value in rows[0].items()}    # from the table
    assert again[1]['status'] == FAILED
    written = read_table(table)
    assert len(written) == 3 and written[-1]['key'] == job_key(broken)
    assert '1 already in the table, 1 to fly' in capsys.readouterr().out


def test_resume_skips_the_jobs_the_table_holds_and_starts_no_cluster(tmp_path, capsys):
    table = tmp_path / 'results.jsonl'
    done = [Job('hover', p, 1, 5.0, 10.5) for p in 'AB']
    writer = ResultsTable(table)
    for job in done:
        writer.append(flight_row(job, {'crashed': False, 'marker': job.platform}))
    rows = run_campaign(done, fly, table=table, resume=True)
    assert [row['marker'] for row in rows] == ['A', 'B']
    assert '2 already in the table, 0 to fly' in capsys.readouterr().out
    assert len(read_table(table)) == 2


def test_the_table_keeps_the_last_row_of_a_job_and_drops_a_half_written_line(tmp_path):
    table = tmp_path / 'results.jsonl'
    writer = ResultsTable(table)
    writer.append(failure_row(SHORT, RuntimeError('boom')))
    writer.append(flight_row(SHORT, {'crashed': False}))
    with table.open('a') as file:
        file.write('{"key": "half a ro')              # a campaign killed mid-write
    rows = read_table(table)
    assert [row['status'] for row in rows] == [FAILED, OK]
    assert rows[0]['error_type'] == 'RuntimeError' and rows[0]['error'] == 'boom'
    assert [row['status'] for row in latest_rows(rows)] == [OK]
    ResultsTable(table).append(flight_row(Job('hover', 'B', 1, 5.0, 10.5), {'crashed': False}))
    assert [row['job']['platform'] for row in read_table(table)] == ['A', 'A', 'B']


def test_a_table_with_a_bad_line_is_named_with_its_line(tmp_path, capsys):
    table = tmp_path / 'results.jsonl'
    table.write_text(json.dumps(flight_row(SHORT, {'crashed': False})) + '\nnot json\n')
    with pytest.raises(CampaignError, match=r'results.jsonl:2: not a JSON row'):
        read_table(table)
    assert main(['--report-only', '--out', str(tmp_path)]) == 2
    assert 'results.jsonl:2: not a JSON row' in capsys.readouterr().err
    assert not (tmp_path / 'experiments.md').exists()
