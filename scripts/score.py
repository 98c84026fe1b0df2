#!/usr/bin/env python3
"""Score recorded runs from their recordings alone and print them side by side, paper style.

Each argument is a run dir (with bag/ or record.zip), a bag dir (graph or core run) or a sweep's record.zip.
Error columns also get a relative improvement against the first run, 100 (first - other) / first [%]
(positive = lower error); each run's warnings (early stop, late real-time steps, ...) follow the table.
--json prints a JSON list, one ea_analysis.scoring.score_recording object per run (NaN as null).
A bag whose recorder died is refused (exit 2): make it whole first with ./scripts/repair.py.

Example:  ./scripts/score.py runs/baseline runs/ea --skip 2
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Literal

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()

if TYPE_CHECKING:
    from ea_analysis.scoring import ScoreRow

#: The score fields the table shows (each a float or None).
ColumnKey = Literal["est_pos_rmse_m", "est_yaw_rmse_deg", "trk_pos_rmse_m", "trk_yaw_rmse_deg",
                    "perceived_trk_pos_rmse_m", "saturation_fraction", "max_load_factor", "mean_speed_mps",
                    "max_speed_mps"]

# (key, header, scale, format, improvement?)
COLUMNS: tuple[tuple[ColumnKey, str, float, str, bool], ...] = (
    ("est_pos_rmse_m", "est pos [mm]", 1e3, "{:.1f}", True),
    ("est_yaw_rmse_deg", "est yaw [°]", 1.0, "{:.3f}", True),
    ("trk_pos_rmse_m", "trk pos [m]", 1.0, "{:.4f}", True),
    ("trk_yaw_rmse_deg", "trk yaw [°]", 1.0, "{:.3f}", True),
    ("perceived_trk_pos_rmse_m", "perc pos [m]", 1.0, "{:.4f}", True),
    ("saturation_fraction", "sat [%]", 100.0, "{:.1f}", False),
    ("max_load_factor", "max n [g]", 1.0, "{:.2f}", False),
    ("mean_speed_mps", "v mean [m/s]", 1.0, "{:.2f}", False),
    ("max_speed_mps", "v max [m/s]", 1.0, "{:.2f}", False),
)


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path,
                        help="run dirs (with bag/ or record.zip), bag dirs or record files; the first is the base")
    parser.add_argument("--json", action="store_true", help="print a JSON list, one object per run")
    parser.add_argument("--skip", type=float, default=0.0, metavar="S", help="ignore the first S simulated seconds")
    return parser.parse_args(argv)


def improvement(first: float | None, other: float | None) -> float | None:
    """100 (first - other) / first; None when either is missing or first is 0."""
    if first is None or other is None or first == 0:
        return None
    return 100.0 * (first - other) / first


def _cell(value: float | None, scale: float, fmt: str) -> str:
    return "-" if value is None else fmt.format(value * scale)


def run_name(score: ScoreRow) -> str:
    """The run's label: its run dir's name (a bag dir named bag/ or a record file stands for its run dir)."""
    path = Path(score["recording"] or score["bag"] or "record")
    return path.parent.name if path.name == "bag" or path.is_file() else path.name


def table(scores: list[ScoreRow]) -> str:
    """The runs side by side (one line each, then their improvement against the first), then their notes."""
    from ea_analysis.scoring import stop_warning  # project modules: imported once ensure_environment() ran

    names = [run_name(s) for s in scores]
    label_w = max(12, *(len(n) for n in names)) + 2
    head = f"{'run':{label_w}s}{'mode':>9s}{'T [s]':>8s}{'dur [s]':>9s}" + "".join(f"{h:>14s}" for _k, h, *_ in COLUMNS)
    lines = [head, "-" * len(head)]
    first = scores[0]
    for i, (name, s) in enumerate(zip(names, scores, strict=True)):
        period = "-" if s["period_s"] is None else f"{s['period_s']:.2f}"
        lines.append(f"{name:{label_w}s}{s['mode']:>9s}{period:>8s}{s['duration_s']:>9.2f}"
                     + "".join(f"{_cell(s[k], scale, fmt):>14s}" for k, _h, scale, fmt, _ in COLUMNS))
        if i:
            cells = []
            for k, _h, _scale, _fmt, rel in COLUMNS:
                value = improvement(first[k], s[k]) if rel else None
                cells.append(f"{'' if not rel else ('-' if value is None else f'{value:+.1f} %'):>14s}")
            lines.append(f"{'  vs ' + names[0]:{label_w}s}{'':>9s}{'':>8s}{'':>9s}" + "".join(cells))
    for name, s in zip(names, scores, strict=True):
        if s["mode"] == "mixed":
            text = ", ".join(f"{g['mode']} {g['from_s']:.3f}-{g['to_s']:.3f} s "
                             f"(trk pos {_cell(g['trk_pos_rmse_m'], 1, '{:.4f}')} m)" for g in s["segments"])
            lines.append(f"{name}: segments {text}")
        stopped = s["stopped"]
        if stopped:
            lines.append(f"{name}: STOPPED: {stopped}")
        lines += [f"{name}: WARNING: {warning}" for warning in s["warnings"]
                  if not stopped or warning != stop_warning(stopped)]  # said by STOPPED above
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    """Score every run given (exit 2 for one that is not a scorable recording) and print them."""
    # A short-lived process that makes no reference cycles worth collecting: without the cyclic collector its
    # imports and reads allocate ~2 % faster (reference counting still frees everything).
    gc.disable()
    # project modules: imported once ensure_environment() ran (they import no numba, scipy nor rclpy)
    from ea_analysis.recording import BagError, RecordingError
    from ea_analysis.scoring import score_recording

    args = parse_args(argv)
    scores: list[ScoreRow] = []
    for path in args.runs:
        try:
            scores.append(score_recording(path, args.skip))
        except (RecordingError, BagError) as err:
            print(f"score.py: {err}", file=sys.stderr)
            return 2
    if args.json:
        print(json.dumps(scores, indent=2, allow_nan=False))
    else:
        print(table(scores))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
