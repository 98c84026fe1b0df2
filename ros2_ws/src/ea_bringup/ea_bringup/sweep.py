"""The paper's time-domain experiments as a resumable sweep of graph flights (ROS-free planning).

Each job flies the real node graph through ``scripts/run.py`` (its own processes, its own ROS
domain), then scores the bag. A job is complete when its run directory holds ``score.json``; an
incomplete directory (crash, Ctrl-C) is deleted and flown again, so re-running a sweep resumes it.
"""

from __future__ import annotations

import csv
import json
import math
import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ea_bringup.consistency import block_nees, summarize_consistency
from ea_bringup.statistics import (
    mean_interval,
    minimum_detectable_effect,
    relative_improvement_interval,
    relative_improvements,
)

ROOT = Path(__file__).resolve().parents[4]
PAPER_PERIODS = (46.3, 30.0, 20.0, 15.0, 10.0)
METRICS = ("est_pos_rmse_m", "est_yaw_rmse_deg", "trk_pos_rmse_m", "trk_yaw_rmse_deg")


@dataclass(frozen=True)
class Job:
    """One flight of the sweep."""

    preset: str
    reference: str  # lemniscate | lateral_step
    value: float  # period [s] for the lemniscate, step velocity [m/s] for the lateral step
    mode: str
    seed: int
    duration_s: float

    @property
    def name(self) -> str:
        tag = f"T{self.value:g}" if self.reference == "lemniscate" else f"vy{self.value:g}"
        return f"{self.preset}/{self.reference}/{tag}/{self.mode}/seed{self.seed}"

    def run_args(self, out: Path, domain_id: int) -> list[str]:
        args = [sys.executable, str(ROOT / "scripts" / "run.py"), "--preset", self.preset, "--mode", self.mode,
                "--seed", str(self.seed), "--duration", f"{self.duration_s:.6g}", "--out", str(out),
                "--domain-id", str(domain_id), "--json", "--no-score"]
        if self.reference == "lemniscate":
            args += ["--period", f"{self.value:g}"]
        else:
            args += ["--reference", "lateral_step", "-p", f"reference.step_velocity_mps:={self.value:g}"]
        return args


def plan(
    presets: Sequence[str], periods: Sequence[float], modes: Sequence[str], seeds: Sequence[int], cycles: float,
    awareness_velocities: Sequence[float] = (), awareness_duration_s: float = 8.0,
) -> list[Job]:
    """Every job of the sweep, longest first (better packing on parallel workers)."""
    jobs = [Job(p, "lemniscate", t, m, s, cycles * t) for p in presets for t in periods for m in modes for s in seeds]
    jobs += [Job(p, "lateral_step", v, m, seeds[0], awareness_duration_s)
             for p in presets for v in awareness_velocities for m in modes]
    return sorted(jobs, key=lambda j: -j.duration_s)


def score_run(run_dir: Path) -> dict:
    """Score the bag of a finished flight and add estimator consistency (marginal NEES)."""
    from ea_bringup.graph_record import RECORD_TOPICS, bag_arrays
    from ea_bringup.scoring import score_bag

    data = bag_arrays(run_dir / "bag", (*RECORD_TOPICS, "/sim/applied_wrench"))
    score = score_bag(run_dir, data=data)
    stamps = sorted(set(data.get("/sim/ground_truth", {})) & set(data.get("/odom", {})))
    if stamps:
        x_true = np.array([data["/sim/ground_truth"][s][0] for s in stamps])
        x_hat = np.array([data["/odom"][s][0] for s in stamps])
        twist = np.array([data["/odom"][s][1] for s in stamps]).reshape(-1, 6, 6)
        pose = np.array([data["/odom"][s][2] for s in stamps]).reshape(-1, 6, 6)
        consistency = summarize_consistency(*block_nees(x_true, x_hat, pose, twist))
        score.update({f"nees_{k}": v for k, v in asdict(consistency).items() if k != "dof"})
    return score


def _score_in_subprocess(job: Job, run_dir: Path, env: dict[str, str]) -> dict:
    # Scored in a process of its own: in a worker thread it would hold the GIL against the others.
    scoring = subprocess.run([sys.executable, "-m", "ea_bringup.sweep", "score", str(run_dir)],
                             capture_output=True, text=True, env=env)
    if scoring.returncode != 0:
        raise RuntimeError(f"{job.name}: scoring failed:\n{scoring.stderr[-2000:]}")
    return json.loads(scoring.stdout)


def run_job(job: Job, out_root: Path, domain_id: int, rescore: bool = False) -> dict:
    """Fly one job (resuming: a complete run is read back, an incomplete one is flown again).

    ``rescore``: a complete run is scored again from its bag (after a change to the scoring code);
    nothing is flown again.
    """
    run_dir = out_root / "runs" / job.name
    done = run_dir / "score.json"
    env = dict(os.environ, EA_BOOTSTRAPPED="1")
    if done.is_file():
        score = json.loads(done.read_text())
        planned = score.get("planned_duration_s", score.get("duration_s", -1.0))
        if math.isclose(planned, job.duration_s, rel_tol=1e-9, abs_tol=1e-6):
            if rescore:  # keep what only the flight knew (its exit code, what was planned)
                score = {**score, **_score_in_subprocess(job, run_dir, env)}
                done.write_text(json.dumps(score, indent=2, default=float))
            return score  # complete, and flown for this job's duration
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    completed = subprocess.run(job.run_args(run_dir, domain_id), capture_output=True, text=True, env=env)
    if completed.returncode not in (0, 1) or not (run_dir / "bag" / "metadata.yaml").is_file():
        raise RuntimeError(f"{job.name}: run.py exited {completed.returncode}:\n{completed.stderr[-2000:]}")
    score = {**asdict(job), "name": job.name, **_score_in_subprocess(job, run_dir, env),
             "run_exit_code": completed.returncode,
             "planned_duration_s": job.duration_s}  # a run that stopped early (diverged) is complete too
    done.write_text(json.dumps(score, indent=2, default=float))
    return score


def execute(jobs: Sequence[Job], out_root: Path, workers: int, domain_base: int,
            progress: Callable[[int, int, float, Job], None] | None = None, rescore: bool = False) -> list[dict]:
    """Run ``jobs`` on ``workers`` parallel slots, each with its own ROS domain id."""
    domains: queue.Queue[int] = queue.Queue()
    for slot in range(workers):
        domains.put(domain_base + slot)
    results: list[dict] = []
    errors: list[str] = []
    lock = threading.Lock()
    pending = list(jobs)
    start = time.monotonic()
    remaining_work = sum(j.duration_s for j in jobs)
    flown_work = 0.0

    def worker() -> None:
        nonlocal remaining_work, flown_work
        while True:
            with lock:
                if not pending or errors:
                    return
                job = pending.pop(0)
            domain = domains.get()
            started = time.monotonic()
            try:
                result = run_job(job, out_root, domain, rescore)
            except Exception as err:
                with lock:
                    errors.append(str(err))
                return
            finally:
                domains.put(domain)
            with lock:
                results.append(result)
                remaining_work -= job.duration_s
                if time.monotonic() - started > 1.0:  # flown now, not read back from an earlier run
                    flown_work += job.duration_s
                if progress:
                    elapsed = time.monotonic() - start
                    rate = flown_work / elapsed if flown_work else math.inf
                    progress(len(results), len(jobs), remaining_work / rate, job)

    threads = [threading.Thread(target=worker, daemon=True) for _ in range(workers)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    if errors:
        raise RuntimeError("; ".join(errors))
    return results


def write_csv(rows: Sequence[dict], path: Path) -> Path:
    """One CSV row per dict (union of keys; lists/dicts as JSON)."""
    keys: list[str] = []
    for row in rows:
        keys += [k for k in row if k not in keys]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=keys)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: json.dumps(v) if isinstance(v, list | dict) else v for k, v in row.items()})
    return path


def aggregate(rows: Sequence[dict]) -> list[dict]:
    """Per (preset, period): speeds, mean ± std per metric and mode, EA-vs-baseline paired CI."""
    out = []
    lemniscate = [r for r in rows if r["reference"] == "lemniscate"]
    for preset in sorted({r["preset"] for r in lemniscate}):
        for period in sorted({r["value"] for r in lemniscate if r["preset"] == preset}, reverse=True):
            group = [r for r in lemniscate if r["preset"] == preset and r["value"] == period]
            entry: dict = {"preset": preset, "period_s": period,
                           "mean_speed_mps": float(np.mean([r["mean_speed_mps"] for r in group])),
                           "max_speed_mps": float(np.mean([r["max_speed_mps"] for r in group]))}
            by_mode = {m: sorted((r for r in group if r["mode"] == m), key=lambda r: r["seed"])
                       for m in ("baseline", "ea")}
            for mode, runs in by_mode.items():
                entry[f"{mode}_n"] = len(runs)
                entry[f"{mode}_diverged"] = sum(1 for r in runs if r.get("stopped"))
                for metric in (*METRICS, "saturation_fraction"):
                    values = [r[metric] for r in runs]
                    entry[f"{mode}_{metric}_mean"] = float(np.mean(values)) if values else math.nan
                    entry[f"{mode}_{metric}_std"] = float(np.std(values, ddof=1)) if len(values) > 1 else math.nan
            paired = [(b, e) for b in by_mode["baseline"] for e in by_mode["ea"] if b["seed"] == e["seed"]]
            for metric in METRICS:
                if paired:
                    baseline, ea = [b[metric] for b, _ in paired], [e[metric] for _, e in paired]
                    ci = relative_improvement_interval(baseline, ea)
                    entry[f"improvement_{metric}_pct"] = ci.mean
                    entry[f"improvement_{metric}_low"] = ci.low
                    entry[f"improvement_{metric}_high"] = ci.high
                    entry["paired_n"] = ci.n
                    # Smallest true improvement (in %) these seeds detect with 80 % power, given the observed
                    # seed-to-seed spread of the paired improvements.
                    per_seed = relative_improvements(baseline, ea)
                    spread = float(np.std(per_seed, ddof=1)) if per_seed.size > 1 else math.nan
                    entry[f"detectable_{metric}_pct"] = minimum_detectable_effect(ci.n) * spread
            out.append(entry)
    return out


def nees_table(rows: Sequence[dict]) -> list[dict]:
    """Per (preset, period, mode): mean marginal NEES over runs (expected 6) and in-band fractions."""
    out = []
    keys = sorted({(r["preset"], r["reference"], r["value"], r["mode"]) for r in rows if "nees_pose_nees_mean" in r})
    for preset, reference, value, mode in keys:
        group = [r for r in rows if (r["preset"], r["reference"], r["value"], r["mode"]) == (preset, reference,
                                                                                             value, mode)]
        pose = mean_interval([r["nees_pose_nees_mean"] for r in group])
        twist = mean_interval([r["nees_twist_nees_mean"] for r in group])
        out.append({"preset": preset, "reference": reference, "value": value, "mode": mode, "runs": len(group),
                    "pose_nees": pose.mean, "twist_nees": twist.mean,
                    "pose_in_band": float(np.mean([r["nees_pose_in_band"] for r in group])),
                    "twist_in_band": float(np.mean([r["nees_twist_in_band"] for r in group]))})
    return out


def main(argv: list[str]) -> int:
    """``python -m ea_bringup.sweep score RUN_DIR``: print the run's score as JSON (what run_job stores)."""
    if len(argv) != 2 or argv[0] != "score":
        print("usage: python -m ea_bringup.sweep score RUN_DIR", file=sys.stderr)
        return 2
    json.dump(score_run(Path(argv[1])), sys.stdout, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
