"""docs/public_code.md: what the paper's public code itself says about EA, from the noise-free flights and the sweeps.

The ``paper_code_literal`` preset reproduces the public MATLAB code (``ansfl/Estimation-Aware-Control``)
as published: its reference, its sample-1 start, its unwrapped yaw innovation (tested against an
independent port of the ``.m`` files run as published: ea_bringup/test/test_paper_code_as_published.py).
Without noise, one cycle of T = 20 s and five cycles of T = 10 s give the code's own EA effect on tracking:
``ea_experiments.public_code`` flies them into :class:`NoiseFreeRow` rows (``results/public_code.csv``).
With noise, the 20 paired seeds of the committed sweeps give the same comparison (results/runs.csv at
T = 20 s, one cycle; results/paper_length/runs.csv at T = 10 s, ten cycles).

The GNU Octave figures are outside measurements (the code run as published in GNU Octave 7.3 with
octave-control, reported in issue 24); they are quoted, not computed here.

:func:`write_page` writes the page and its CSV from the noise-free rows; :func:`rebuild_page`
(``scripts/public_code.py --pages-only``) writes the page again from the committed CSV, flying nothing.
ROS-free.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

from ea_bag.provenance import stamp

from ea_analysis.run_rows import metric_value, read_runs_csv
from ea_analysis.statistics import relative_improvement_interval, stopped_count

PRESET = "paper_code_literal"
#: The public code run as published in GNU Octave 7.3 (issue 24): baseline and EA tracking RMSE [m].
OCTAVE: dict[tuple[float, int], tuple[float, float]] = {(20.0, 1): (0.25552, 0.25601), (10.0, 5): (3.772, 4.125)}
CSV_HEADER = "period_s,cycles,baseline_trk_pos_rmse_m,ea_trk_pos_rmse_m,ea_effect_percent"


class NoiseFreeRow(NamedTuple):
    """One noise-free case flown by the stack (both modes)."""

    period_s: float
    cycles: int
    baseline_trk_m: float
    ea_trk_m: float

    @property
    def ea_effect_percent(self) -> float:
        """100 (b − e) / b: positive = EA better (the paper's form)."""
        return 100.0 * (self.baseline_trk_m - self.ea_trk_m) / self.baseline_trk_m


def write_noise_free_csv(rows: Sequence[NoiseFreeRow], path: Path) -> Path:
    """results/public_code.csv: one line per case, the errors as ``repr`` (read back exactly)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(CSV_HEADER + "\n" + "".join(
        f"{r.period_s:g},{r.cycles},{r.baseline_trk_m!r},{r.ea_trk_m!r},{r.ea_effect_percent!r}\n" for r in rows))
    return path


def read_noise_free_csv(path: Path) -> list[NoiseFreeRow]:
    """The rows of a CSV written by :func:`write_noise_free_csv`."""
    with open(path, newline="") as handle:
        return [NoiseFreeRow(float(r["period_s"]), int(r["cycles"]), float(r["baseline_trk_pos_rmse_m"]),
                             float(r["ea_trk_pos_rmse_m"])) for r in csv.DictReader(handle)]


def noisy_effects(results: Path) -> list[str]:
    """The 20-seed EA effect of the literal preset with noise, from the committed sweeps (generated sentences)."""
    lines = []
    for csv_path, period, cycles in ((results / "runs.csv", 20.0, 1), (results / "paper_length" / "runs.csv", 10.0,
                                                                       10)):
        if not csv_path.is_file():
            continue
        rows = [r for r in read_runs_csv(csv_path) if r.get("preset") == PRESET and r.get("reference") == "lemniscate"
                and (flown := r.get("period_s")) is not None and abs(float(flown) - period) < 1e-6]
        by_seed = {(r["mode"], int(r["seed"])): r for r in rows}
        seeds = sorted(s for m, s in by_seed if m == "baseline" and ("ea", s) in by_seed)
        if not seeds:
            continue
        base = [metric_value(by_seed["baseline", s], "trk_pos_rmse_m") for s in seeds]
        ea = [metric_value(by_seed["ea", s], "trk_pos_rmse_m") for s in seeds]
        per_seed = relative_improvement_interval(base, ea)
        of_means = 100.0 * (sum(base) - sum(ea)) / sum(base)
        stopped = stopped_count(rows)
        lines.append(f"| T = {period:g} s, {cycles} cycle{'s' if cycles > 1 else ''}, {len(seeds)} seeds "
                     f"(`{csv_path.relative_to(results.parent)}`) | {sum(base) / len(base):.4g} → "
                     f"{sum(ea) / len(ea):.4g} m | **{of_means:+.2f} %** | {per_seed.text()} % | "
                     f"{stopped} of {len(rows)} |")
    return lines


def write_page(rows: Sequence[NoiseFreeRow], command: str, page: Path, csv_out: Path | None, results: Path) -> Path:
    """docs/public_code.md (stamped with the command and the revision) and, unless ``csv_out`` is None, its CSV;
    ``results``: the directory of the committed sweeps (their CSVs give the section with noise)."""
    if csv_out is not None:
        write_noise_free_csv(rows, csv_out)
    lines = [stamp(command), "", "# The public code's own answer", "",
             "`paper_code_literal` flies the paper's public MATLAB code as published (reference of "
             "`f_Trajectory.m`, first update at sample 1, unwrapped yaw innovation; checked against an "
             "independent port of the `.m` files run as published, `ea_bringup/test/test_paper_code_as_published.py`: "
             "≤ 1 mm RMS over one T = 20 s cycle, ≤ 10 mm over five T = 10 s cycles, tracking within 0.2 % per "
             "mode). EA effect = 100 (b − e) / b on the true tracking RMSE: positive = EA better.", "",
             "## Noise-free (plant and sensor noise zero; the filter keeps W and V)", "",
             "| case | stack baseline → EA | stack EA effect | the code in GNU Octave 7.3 (outside, issue 24) |",
             "|---|---|---|---|"]
    for r in rows:
        octave = OCTAVE.get((r.period_s, r.cycles))
        octave_text = (f"{octave[0]:.5g} → {octave[1]:.5g} m ({100 * (octave[0] - octave[1]) / octave[0]:+.2f} %)"
                       if octave else "—")
        lines.append(f"| T = {r.period_s:g} s, {r.cycles} cycle{'s' if r.cycles > 1 else ''} | "
                     f"{r.baseline_trk_m:.5g} → {r.ea_trk_m:.5g} m | **{r.ea_effect_percent:+.2f} %** | "
                     f"{octave_text} |")
    noisy = noisy_effects(results)
    lines += ["", "## With noise (20 paired seeds of the committed sweeps)", ""]
    if noisy:
        lines += ["| case | mean baseline → EA | EA effect of the means | mean of per-seed effects [95 % CI] | "
                  "stopped |", "|---|---|---|---|---|", *noisy]
    else:
        lines.append("No literal rows in the committed sweeps.")
    verdict = ("The public code itself shows EA making tracking worse in every case above"
               if all(r.ea_effect_percent < 0 for r in rows) else
               "The public code shows EA helping in: " + ", ".join(
                   f"T = {r.period_s:g} s" for r in rows if r.ea_effect_percent > 0))
    lines += ["", f"{verdict} (noise-free): the paper's EA tracking gains are not the public code's behaviour.", ""]
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text("\n".join(lines))
    return page


def rebuild_page(command: str, page: Path, csv_path: Path, results: Path) -> list[NoiseFreeRow] | None:
    """The page again from its committed CSV ``csv_path`` (the CSV is left as it is), flying nothing; its rows, or
    None when the CSV does not exist."""
    if not csv_path.is_file():
        return None
    rows = read_noise_free_csv(csv_path)
    write_page(rows, command, page, None, results)
    return rows
