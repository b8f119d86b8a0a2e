"""The campaign runner: many flights on Dask distributed, every finished one appended to one
results table (JSON lines), so a killed campaign loses nothing and resumes where it stopped.

Why Dask distributed (and not Ray): its wheels are pure Python (a few MB with their
dependencies), ``LocalCluster`` starts one single-threaded worker process per core on this
machine with no set-up, the same code runs on a cluster given a scheduler's address, and it
works in this environment; Ray's wheel is some hundred MB and brings its own object store, which
flights that return a few kB of figures do not need.

The table (``results.jsonl``): one JSON object a line, one line per finished flight:
``key`` (the job's identity, job_key), ``label``, ``job`` (the job's fields), ``status``
('ok': the flight's figures follow, the flight may still have crashed in the sim; 'failed': the
flight raised, ``error_type`` and ``error`` say what), ``cpu_s`` (the flight's CPU time on its
worker, s; 'ok' rows only) and the flight's figures. A table may hold several rows of one job (a
failed job flown again by --resume): the last one counts (latest_rows).

Nothing here knows what a flight is: ``fly_job(job)`` is any module-level function (Dask pickles
it) of a frozen dataclass job returning a JSON-serialisable dict.
"""

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Callable, Iterable, Optional

import numpy as np

TABLE_NAME = 'results.jsonl'
OK, FAILED = 'ok', 'failed'


class CampaignError(ValueError):
    """A results table cannot be read (the message names the file and line), or a scheduler
    cannot be reached."""


def job_key(job) -> str:
    """The identity of ``job`` (a dataclass) in the table: its fields as sorted JSON."""
    return json.dumps(dataclasses.asdict(job), sort_keys=True)


def read_table(path: Path) -> list:
    """Every row of the table at ``path``, in the order written ([] when it does not exist). A
    last line without its newline (a campaign killed while writing it) is left out."""
    path = Path(path)
    if not path.exists():
        return []
    rows = []
    lines = path.read_text().split('\n')
    for number, line in enumerate(lines[:-1], start=1):    # lines[-1]: after the last newline
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as err:
            raise CampaignError(f'{path}:{number}: not a JSON row ({err.msg})') from None
    return rows


def latest_rows(rows: Iterable[dict]) -> list:
    """One row per job key, the last written, in the order those were written."""
    latest = {}
    for row in rows:
        latest.pop(row['key'], None)
        latest[row['key']] = row
    return list(latest.values())


def finished_keys(rows: Iterable[dict]) -> set:
    """The keys of the jobs whose last row is a flight ('ok'): --resume skips those and flies
    failed ones again."""
    return {row['key'] for row in latest_rows(rows) if row['status'] == OK}


class ResultsTable:
    """Appends rows to the table at ``path``, one flushed line each. A partial last line (left
    by a killed campaign) is cut off first, so the next row starts on its own line."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            text = self.path.read_bytes()
            if text and not text.endswith(b'\n'):
                with self.path.open('r+b') as file:
                    file.truncate(text.rfind(b'\n') + 1)

    def append(self, row: dict) -> None:
        line = json.dumps(row, default=_json_value) + '\n'
        with self.path.open('a') as file:
            file.write(line)
            file.flush()
            os.fsync(file.fileno())


def _json_value(value):
    """numpy scalars and arrays as JSON numbers and lists."""
    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    raise TypeError(f'not JSON serialisable: {type(value).__name__}')


def timed_flight(fly_job: Callable, job) -> dict:
    """``fly_job(job)`` with its CPU time, s, as ``cpu_s`` (what a worker runs)."""
    start = time.process_time()
    result = fly_job(job)
    return {**result, 'cpu_s': round(time.process_time() - start, 2)}


def failure_row(job, error: BaseException) -> dict:
    """The table row of a flight that raised ``error``."""
    return {'key': job_key(job), 'label': _label(job), 'job': dataclasses.asdict(job),
            'status': FAILED, 'error_type': type(error).__name__, 'error': str(error)}


def flight_row(job, result: dict) -> dict:
    """The table row of a flight that returned ``result``."""
    return {'key': job_key(job), 'label': _label(job), 'job': dataclasses.asdict(job),
            **result, 'status': OK}


def _label(job) -> str:
    return getattr(job, 'label', job_key(job))


def progress_line(tag: str, done: int, total: int, failed: int, elapsed_s: float,
                  flown: int, text: str) -> str:
    """``[tag]  done/total  failed  text  elapsed  ETA``: the ETA from the ``flown`` flights of
    this session (those resumed from the table took no time)."""
    remaining = total - done
    eta = f'{elapsed_s / flown * remaining:6.0f} s' if flown else '     ? s'
    return (f'[{tag}] {done:4d}/{total}  {failed} failed  {text}  '
            f'elapsed {elapsed_s:6.0f} s  ETA {eta}')


def run_campaign(jobs: list, fly_job: Callable, table: Optional[Path] = None,
                 workers: Optional[int] = None, scheduler: Optional[str] = None,
                 resume: bool = False, describe: Optional[Callable] = None,
                 tag: str = 'campaign') -> list:
    """Fly ``jobs`` (``fly_job(job)`` each, on Dask distributed) and return one row per job, in
    job order (flight_row / failure_row). ``scheduler``: a running scheduler's address
    ('tcp://host:8786'; its workers must have this workspace installed); else a LocalCluster
    of ``workers`` single-threaded processes (default: one per core). ``table``: append every
    row to this JSON-lines file as it finishes; with ``resume`` the jobs already flown there
    (finished_keys) are not flown again and their rows are returned. ``describe(job, row)``:
    the progress line's text for a finished flight (default its label and status)."""
    from dask.distributed import Client, LocalCluster, as_completed   # heavy: only when flying

    describe = describe or (lambda job, row: f'{row["label"]:<32} {row["status"]}')
    keys = [job_key(job) for job in jobs]
    rows = {}
    if table is not None and resume:
        done_before = finished_keys(read_table(table))
        rows = {row['key']: row for row in latest_rows(read_table(table))
                if row['key'] in done_before}
    writer = ResultsTable(table) if table is not None else None
    pending = [job for job, key in zip(jobs, keys) if key not in rows]
    total, done = len(jobs), len(jobs) - len(pending)
    failed = 0
    print(f'[{tag}] {total} flights, {done} already in the table, {len(pending)} to fly',
          flush=True)
    if pending:
        cluster = None if scheduler else LocalCluster(
            n_workers=workers or os.cpu_count(), threads_per_worker=1, processes=True,
            dashboard_address=None)
        try:
            with Client(scheduler or cluster, set_as_default=False) as client:
                start = time.monotonic()
                # pure=False: a job flown again (a failure retried) is a new task
                futures = {client.submit(timed_flight, fly_job, job, pure=False): job
                           for job in pending}
                finished = as_completed(futures, loop=client.loop)
                for flown, future in enumerate(finished, start=1):
                    job = futures[future]
                    if future.status == 'error':
                        row = failure_row(job, future.exception())
                        failed += 1
                    else:
                        row = flight_row(job, future.result())
                    future.release()
                    if writer is not None:
                        writer.append(row)
                    rows[row['key']] = row
                    done += 1
                    print(progress_line(tag, done, total, failed, time.monotonic() - start,
                                        flown, describe(job, row)), flush=True)
        finally:
            if cluster is not None:
                cluster.close()
    return [rows[key] for key in keys]
