"""Benchmark: seconds to score a 20 s flight from its core record and from its graph bag (prints JSON).

Flies the flight once each way (core: record.zip; graph: a bag, lockstep, ROS_DOMAIN_ID from --domain-id
with LOCALHOST discovery), unless ``--dir`` already holds them, then times ``score_recording`` (best and
median of ``--repeat`` calls in this process) split into reading the recording and scoring the record, and
the whole ``scripts/score.py --json`` command (interpreter start and imports included; goal: 1 s), each with
its CPU seconds, and which heavy packages (numba, scipy, rclpy) that command imports (goal: none). The machine
load (1-minute load average before and after, CPU count) is printed with the figures, since the machine is
shared.

    python ros2_ws/src/ea_analysis/test/bench_scoring.py [--dir DIR] [--duration 20] [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parents[4]


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timings(call: Callable[[], object], repeat: int) -> dict[str, float]:
    """Best and median wall seconds of ``repeat`` calls, and the median CPU seconds (this process and its
    children: on a shared machine the CPU time is the figure the load does not inflate)."""
    walls, cpus = [], []
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time() + _children_cpu_s()
        call()
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() + _children_cpu_s() - cpu)
    return {"best_s": round(min(walls), 4), "median_s": round(statistics.median(walls), 4),
            "median_cpu_s": round(statistics.median(cpus), 4)}


def heavy_imports(command: list[str], env: dict[str, str]) -> list[str]:
    """The heavy packages (numba, llvmlite, scipy, rclpy) the command imports (``python -X importtime``)."""
    done = subprocess.run([command[0], "-X", "importtime", *command[1:]], env=env, check=True, capture_output=True,
                          text=True)
    found = {line.rsplit("|", 1)[-1].strip().split(".")[0] for line in done.stderr.splitlines()
             if line.startswith("import time:")}
    return sorted(found & {"numba", "llvmlite", "scipy", "rclpy"})


def fly_once(out: Path, duration_s: float, domain_id: int) -> tuple[Path, Path, dict[str, float]]:
    """(core run dir, graph run dir, wall seconds of each flight), flying only what ``out`` lacks."""
    from ea_bringup.flight import fly
    from ea_flight.flight_config import flight_config

    config = flight_config("paper_text", {"controller.mode": "ea"})
    core, graph = out / "core", out / "graph"
    walls: dict[str, float] = {}
    if not core.exists():
        walls["core_flight_wall_s"] = round(fly(config, duration_s, "core", core).wall_s, 2)
    if not graph.exists():
        walls["graph_flight_wall_s"] = round(fly(config, duration_s, "graph", graph, domain_id=domain_id).wall_s, 2)
    return core, graph, walls


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dir", type=Path, default=None, help="where the two flights are (or get) recorded")
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds per flight")
    parser.add_argument("--repeat", type=int, default=5, help="timed calls per figure")
    parser.add_argument("--domain-id", type=int, default=174, help="ROS_DOMAIN_ID of the graph flight")
    args = parser.parse_args(argv)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    out = args.dir or Path(tempfile.mkdtemp(prefix="bench_scoring_"))
    out.mkdir(parents=True, exist_ok=True)
    load_before = os.getloadavg()[0]
    core, graph, walls = fly_once(out, args.duration, args.domain_id)

    from ea_analysis.recording import read_recording
    from ea_analysis.scoring import recording_fields, score_record, score_recording

    figures: dict[str, dict[str, object]] = {}
    env = dict(os.environ, EA_BOOTSTRAPPED="1")
    for name, path in (("core_record", core), ("graph_bag", graph)):
        score_recording(path)  # warm: modules imported, presets parsed
        record, info = read_recording(path)
        command = [sys.executable, str(ROOT / "scripts" / "score.py"), str(path), "--json"]
        figures[name] = {
            "rows": len(record),
            "score_recording": timings(partial(score_recording, path), args.repeat),
            "read_recording": timings(partial(read_recording, path), args.repeat),
            "score_record": timings(partial(score_record, record, extras=recording_fields(record, info)),
                                    args.repeat),
            "score_py_command": timings(partial(subprocess.run, command, env=env, check=True, capture_output=True),
                                        max(1, args.repeat // 2)),
            "score_py_heavy_imports": heavy_imports(command, env),
        }
    print(json.dumps({
        "duration_s": args.duration,
        "recordings": str(out),
        **walls,
        **figures,
        "goal_s": 1.0,
        "load_average_1min_before": round(load_before, 2),
        "load_average_1min_after": round(os.getloadavg()[0], 2),
        "cpus": os.cpu_count(),
    }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
