"""The paradigms study's cells (issue 19): which filter, which control law, which awareness (ROS-free, flies nothing).

The paper claims awareness is filtering-agnostic (any estimator that supplies a covariance) and defines kinds of
awareness for several control paradigms (Table t:paradigms), of which it flies one (additive Δ(η) on INDI). The
study crosses ``estimator.kind`` {ekf, ukf, iekf} × ``controller.law`` {indi, geometric} × ``controller.awareness``
{additive, parametric} on paper_text at T ∈ {20, 15, 10} s, one lemniscate cycle, both modes, with the same seeds;
plus a long setting (10 cycles at T = 10 s) for {ekf, ukf} × indi × additive.

The baseline flight does not depend on the awareness kind (mode baseline turns no awareness on): each (filter,
law, period, seed) flies its baseline once, and both awareness kinds pair their EA flight with it. A
:class:`ParadigmCell` is one (filter, law, awareness, period, cycles); its EA flights live under its own label,
its baseline flights under :attr:`ParadigmCell.baseline_label`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ea_controller.config import Awareness, ControlLaw
from ea_estimator.config import EstimatorKind

from ea_analysis.run_rows import Overrides

PRESET = "paper_text"
KINDS = tuple(k.value for k in EstimatorKind)
LAWS = tuple(law.value for law in ControlLaw)
AWARENESS = tuple(a.value for a in Awareness)
PERIODS_S = (20.0, 15.0, 10.0)
LONG_PERIOD_S, LONG_CYCLES = 10.0, 10.0
LONG_KINDS = ("ekf", "ukf")


@dataclass(frozen=True)
class ParadigmCell:
    """One (filter, law, awareness) at one period and cycle count."""

    kind: str
    law: str
    awareness: str
    period_s: float
    cycles: float = 1.0

    @property
    def setting(self) -> str:
        """'T10' or 'T10x10' (ten cycles): the flight setting the cell belongs to."""
        return f"T{self.period_s:g}" + ("" if self.cycles == 1.0 else f"x{self.cycles:g}")

    @property
    def baseline_label(self) -> str:
        """The study label of the cell's baseline flights (shared by both awareness kinds)."""
        return f"{self.kind}_{self.law}_{self.setting}"

    @property
    def label(self) -> str:
        """The study label of the cell's EA flights."""
        return f"{self.baseline_label}_{self.awareness}"

    @property
    def title(self) -> str:
        """'ukf · geometric · parametric'."""
        return f"{self.kind} · {self.law} · {self.awareness}"

    def overrides(self, with_awareness: bool) -> Overrides:
        """The parameters that make paper_text this cell's flight (the awareness only for its EA flights)."""
        pairs: list[tuple[str, str]] = [("controller.law", self.law), ("estimator.kind", self.kind)]
        if with_awareness:
            pairs.append(("controller.awareness", self.awareness))
        return tuple(sorted(pairs))


def default_cells(kinds: Sequence[str] = KINDS, laws: Sequence[str] = LAWS, awareness: Sequence[str] = AWARENESS,
                  periods_s: Sequence[float] = PERIODS_S, long_setting: bool = True) -> tuple[ParadigmCell, ...]:
    """Every cell of the study in the order its tables show them (period, then law, awareness, filter)."""
    cells = [ParadigmCell(k, law, a, t) for t in periods_s for law in laws for a in awareness for k in kinds]
    if long_setting:
        cells += [ParadigmCell(k, "indi", "additive", LONG_PERIOD_S, LONG_CYCLES) for k in LONG_KINDS if k in kinds
                  and "indi" in laws and "additive" in awareness]
    return tuple(cells)
