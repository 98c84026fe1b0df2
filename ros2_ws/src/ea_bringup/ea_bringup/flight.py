"""``fly()``: the one entry point of a flight, whatever runs it (run.py, the sweep's workers, bench.py).

``backend=core`` flies the ROS-free loop in this process (ea_bringup.closed_loop) and, with an output
directory, saves its record (``record.npz``, ea_flight.record); ``backend=graph`` flies the node
graph (ea_bringup.graph) and records a bag. Both give a :class:`FlightResult` whose recording every
analysis tool reads (``ea_analysis.recording.load_recording``); in lockstep the two are the same
flight (tested: max difference 0.0).
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ea_controller.config import Mode
from ea_flight.flight_config import FlightConfig, params_file_text, with_duration
from ea_flight.record import RECORD_FILE, Backend, FlightRecord
from ea_ros.protocol import Progress
from ea_ros.topics import Role

from ea_bringup.graph import ALL_ROLES, ProgressCallback, check_output_dir, run_graph


@dataclass
class FlightResult:
    """What a flight produced."""

    backend: Backend
    config: FlightConfig
    duration_s: float
    wall_s: float
    recording: Path | None  # the bag directory (graph) or record.npz (core); None for an unsaved core flight
    record: FlightRecord | None = None  # in memory (core flights)

    @property
    def out_dir(self) -> Path | None:
        """The run directory (holding params.yaml and the recording)."""
        return None if self.recording is None else self.recording.parent


def fly(
    config: FlightConfig,
    duration_s: float | None = None,
    backend: Backend | str = Backend.CORE,
    out_dir: Path | str | None = None,
    *,
    domain_id: int | None = None,
    real_time: bool = False,
    floor: bool = False,
    namespace: str = "",
    roles: Sequence[Role] = ALL_ROLES,
    mode_schedule: Sequence[tuple[float, Mode | str]] = (),
    progress: ProgressCallback | None = None,
    git_revision: str | None = None,
) -> FlightResult:
    """Fly ``config`` for ``duration_s`` (default sim.duration_s) on ``backend``.

    ``out_dir``: the run directory (graph: required; core: optional, the record is saved there).
    ``domain_id`` (graph): ROS_DOMAIN_ID of the run (default $ROS_DOMAIN_ID or 42). ``real_time``,
    ``floor``, ``namespace`` and ``roles`` are graph options; ``mode_schedule`` [(t, mode)] is a core
    option (in the graph, modes are switched through the controller's parameter services).
    ``progress(Progress)`` (ea_ros.protocol) is called about once per wall second.
    """
    backend = Backend(backend)
    config = with_duration(config, duration_s)
    duration = config.plant.duration_s
    start = time.monotonic()
    if backend == Backend.GRAPH:
        if out_dir is None:
            raise ValueError("fly(backend=graph) needs an output directory for its bag")
        if mode_schedule:
            raise ValueError("a mode schedule is a core option; in the graph switch modes with scripts/set_mode.py")
        domain = int(os.environ.get("ROS_DOMAIN_ID", "42")) if domain_id is None else int(domain_id)
        bag = run_graph(config, out_dir, domain, real_time=real_time, floor=floor, roles=roles, namespace=namespace,
                        progress=progress)
        return FlightResult(backend, config, duration, time.monotonic() - start, bag)
    if real_time or floor or namespace:
        raise ValueError("real time, floor mode and namespaces are graph options (backend='graph')")
    steps = config.steps()
    last_report = [time.monotonic()]

    def report(k: int, total: int) -> None:
        now = time.monotonic()
        if progress is not None and now - last_report[0] >= 1.0:
            last_report[0] = now
            progress(Progress(k, total, now - start, 0, 0.0, sim_s=k * config.settings.dt))

    from ea_bringup.closed_loop import run_closed_loop  # core only: a graph's supervisor needs no component

    target = None if out_dir is None else check_output_dir(out_dir)
    record = run_closed_loop(config, None, mode_schedule, progress=report)
    record.metadata.update({"backend": Backend.CORE.value, "git_revision": git_revision or _revision()})
    if progress is not None:
        flown = len(record) * config.controller.period_steps
        progress(Progress(flown, steps, time.monotonic() - start, 0, 0.0, sim_s=flown * config.settings.dt))
    recording = None
    if target is not None:
        (target / "params.yaml").write_text(params_file_text(config))
        recording = record.save(target / RECORD_FILE)
    return FlightResult(backend, config, duration, time.monotonic() - start, recording, record)


def _revision() -> str:
    from ea_bag.provenance import git_revision  # core flights only (a graph's recorder stamps its own bag)

    return git_revision()
