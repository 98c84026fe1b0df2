"""Running a sweep's jobs: resumable, on local worker processes or on a Dask distributed cluster.

Each job flies through ``ea_bringup.flight.fly`` (the ROS-free loop by default, the node graph with
``backend="graph"``), is scored, and leaves ``runs/<job name>/`` with its recording (core: the compact
record.zip, which ``scripts/record_to_bag.py`` turns into the flight's bag; graph: bag/), params.yaml and
``score.json``. A job is complete when its ``score.json`` exists for the
planned duration; an incomplete directory (crash, Ctrl-C) is deleted and flown again, so re-running
a sweep resumes it. ``rescore=True`` scores every complete run again from its recording (after a
scoring change) and flies only what is missing.

Runners: ``LocalRunner`` (a process pool, one job per worker at a time; graph jobs take a ROS domain
id each from a pool of ``workers`` ids) and ``DaskRunner`` (``dask.distributed.Client(address)``:
the same job function on the cluster's workers, which must share the output directory and have the
project installed; core jobs only). :func:`graph_check` re-flies a sample of core jobs through the
graph and compares their score JSON field by field.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import queue
import shutil
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Protocol

from ea_analysis.run_rows import RunRow
from ea_analysis.scoring import RECORDING_SPECIFIC_FIELDS, score_recording
from ea_analysis.sweep_tables import GraphCheck
from ea_bringup.flight import fly
from ea_flight.flight_config import flight_config
from ea_flight.record import Backend, RecordFormat

from ea_experiments.sweep import Job

Progress = Callable[[int, int, float, Job], None]
"""progress(done, total, eta_s, job) after each finished job."""


def _is_complete(row: RunRow, job: Job) -> bool:
    """Whether a run's stored score is that of ``job``'s whole planned flight."""
    return math.isclose(row.get("planned_duration_s", -1.0), job.duration_s, rel_tol=1e-9, abs_tol=1e-6)


def run_job(job: Job, out_root: str | Path, backend: str = "core", domain_id: int | None = None,
            rescore: bool = False) -> RunRow:
    """Fly one job (resuming: a complete run is read back, an incomplete one is flown again); its result row."""
    run_dir = Path(out_root) / "runs" / job.name
    done = run_dir / "score.json"
    if done.is_file():
        stored: RunRow = json.loads(done.read_text())
        if _is_complete(stored, job):
            if rescore:
                stored = {**stored, **score_recording(run_dir), **job.row()}  # the job's columns name the flight
                done.write_text(json.dumps(stored, indent=1, allow_nan=False))
            return stored
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    config = flight_config(job.preset, job.parameters())
    # core jobs keep the compact record (record.zip): per 20 s flight 11.6 instead of 25.1 MB and 1.25 s less than
    # its bag (2.27 vs 3.52 s), scored in 0.17 instead of 0.71 s (bench.py --only recording); the bag of any job:
    # ./scripts/record_to_bag.py runs/JOB/record.zip runs/JOB/bag
    record_format = RecordFormat.ZIP if backend == Backend.CORE else RecordFormat.BAG
    result = fly(config, job.duration_s, backend, run_dir, domain_id=domain_id, record_format=record_format)
    # the score's columns, then the job's (they name the flight), then the wall time of this flight
    row: RunRow = {**score_recording(run_dir), **job.row(), "wall_s": round(result.wall_s, 3)}
    done.write_text(json.dumps(row, indent=1, allow_nan=False))
    return row


class Runner(Protocol):
    """Runs jobs and yields their rows as they finish."""

    def run(self, jobs: Sequence[Job], out_root: Path, backend: str, rescore: bool) -> Iterable[RunRow]:
        """Rows of the finished jobs, in completion order."""
        ...


def _local_job(job: Job, out_root: str, backend: str, rescore: bool, domains: queue.Queue[int]) -> RunRow:
    """:func:`run_job` in a worker process; a graph job holds one ROS domain id of the pool while it flies."""
    domain = domains.get() if backend == "graph" else None
    try:
        return run_job(job, out_root, backend, domain, rescore)
    finally:
        if domain is not None:
            domains.put(domain)


class LocalRunner:
    """A pool of ``workers`` processes on this machine (graph jobs get ROS domains domain_base ...)."""

    def __init__(self, workers: int, domain_base: int = 70) -> None:
        self.workers = max(1, workers)
        self.domain_base = domain_base

    def run(self, jobs: Sequence[Job], out_root: Path, backend: str, rescore: bool) -> Iterator[RunRow]:
        """Rows as jobs finish; the first failing job stops the sweep (its error re-raised, the others waited for)."""
        context = multiprocessing.get_context("spawn")
        with context.Manager() as manager:
            domains: queue.Queue[int] = manager.Queue()
            for slot in range(self.workers):
                domains.put(self.domain_base + slot)
            with ProcessPoolExecutor(max_workers=self.workers, mp_context=context) as pool:
                pending: dict[Future[RunRow], Job] = {}
                waiting = list(jobs)
                while waiting or pending:
                    while waiting and len(pending) < 2 * self.workers:
                        job = waiting.pop(0)
                        pending[pool.submit(_local_job, job, str(out_root), backend, rescore, domains)] = job
                    finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for future in finished:
                        job = pending.pop(future)
                        try:
                            yield future.result()
                        except Exception as err:
                            for other in pending:
                                other.cancel()
                            raise RuntimeError(f"{job.name}: {err}") from err


class DaskRunner:
    """The jobs on a Dask distributed cluster (``address``: its scheduler, e.g. tcp://host:8786)."""

    def __init__(self, address: str) -> None:
        self.address = address

    def run(self, jobs: Sequence[Job], out_root: Path, backend: str, rescore: bool) -> Iterator[RunRow]:
        """Rows as jobs finish on the cluster."""
        if backend != "core":
            raise ValueError("a Dask cluster runs core jobs only (graph flights need one ROS domain per job on a "
                             "host); use the local runner for --backend graph")
        from dask.distributed import Client, as_completed  # optional heavy dependency: only for --scheduler

        with Client(self.address) as client:
            futures = {client.submit(run_job, job, str(out_root), backend, None, rescore, pure=False): job
                       for job in jobs}
            for future in as_completed(futures):
                job = futures[future]
                try:
                    yield future.result()
                except Exception as err:
                    client.cancel(list(futures))
                    raise RuntimeError(f"{job.name}: {err}") from err


def execute(jobs: Sequence[Job], out_root: Path, runner: Runner, backend: str = "core", rescore: bool = False,
            progress: Progress | None = None) -> list[RunRow]:
    """Run every job; rows in completion order. ETA from the simulated seconds flown per wall second so far."""
    start = time.monotonic()
    remaining = sum(j.duration_s for j in jobs)
    flown = 0.0
    rows: list[RunRow] = []
    by_name = {j.name: j for j in jobs}
    for row in runner.run(jobs, out_root, backend, rescore):
        job = by_name[row["name"]]
        rows.append(row)
        remaining -= job.duration_s
        if "wall_s" in row and time.monotonic() - start > 0:
            flown += job.duration_s
        if progress is not None:
            elapsed = time.monotonic() - start
            rate = flown / elapsed if flown and elapsed > 0 else math.inf
            progress(len(rows), len(jobs), remaining / rate if rate else math.inf, job)
    return rows


def graph_check_sample(jobs: Sequence[Job], count: int) -> list[Job]:
    """``count`` short lemniscate jobs for the graph check, one per (preset, mode) first, deterministic."""
    candidates = sorted((j for j in jobs if j.reference == "lemniscate"), key=lambda j: (j.duration_s, j.name))
    chosen: list[Job] = []
    seen: set[tuple[str, str]] = set()
    for job in candidates:
        if len(chosen) < count and (job.preset, job.mode) not in seen:
            chosen.append(job)
            seen.add((job.preset, job.mode))
    for job in candidates:
        if len(chosen) < count and job not in chosen:
            chosen.append(job)
    return chosen


def graph_check(jobs: Sequence[Job], rows: Mapping[str, RunRow], out_root: Path, domain_id: int = 90,
                rescore: bool = False) -> list[GraphCheck]:
    """Fly ``jobs`` again through the node graph (under out_root/graph_check/) and compare each score JSON with
    the core run's, every field but those only one kind of recording has; returns one entry per job with the
    fields that differ (empty = identical). Resumable like :func:`run_job` (``rescore``: score again)."""
    out = []
    for job in jobs:
        graph_row: Mapping[str, object] = run_job(job, out_root / "graph_check", "graph", domain_id, rescore)
        core_row: Mapping[str, object] = rows[job.name]
        skip = set(RECORDING_SPECIFIC_FIELDS) | {"wall_s"}
        keys = sorted((set(core_row) | set(graph_row)) - skip)
        differing = [k for k in keys if core_row.get(k) != graph_row.get(k)]
        out.append(GraphCheck(name=job.name, fields_compared=len(keys), differing=differing,
                              differences={k: [core_row.get(k), graph_row.get(k)] for k in differing}))
    return out


def default_workers() -> int:
    """One worker per CPU."""
    return os.cpu_count() or 1
