"""The INDI study's cells (issue 13): where INDI's state derivative comes from, against model mismatch and disturbances.

Cells: each ``controller.xdot_source`` (model, observer, sensor) × {matched model, each model-mismatch
scale alone at ±20 % (``controller.model.{mass,inertia,drag,thrust_constant}_scale``), a constant
body-frame force and a constant body-frame torque (``sim.disturbance``)} on paper_text, one lemniscate
cycle of T = 20 s; the disturbances flown with the controller on the estimate and on the ground truth
(``controller.state_source``), since the default estimator's process model knows no disturbance, and on the
estimate of the EKF with disturbance states (``estimator.disturbance_states``, issue 19), which estimates it.
Extra cells: the matched model and the mass mismatch at T = 10 s, and on paper_code (T = 20 s and 10 s). The sensor
source needs the accelerometer and the gyro; a preset that measures no specific force (paper_code)
flies model and observer only. Every cell flies baseline and EA with the same seeds.

A :class:`Cell` is the study's unit on both sides: the planner (``ea_experiments.indi_study``) flies each
cell's overrides in both modes with every seed, the tables and the page (:mod:`ea_analysis.indi_tables`,
:mod:`ea_analysis.indi_page`) group the flights by the cell's :attr:`Cell.label` and describe it.
:func:`default_cells` lists the study in the order its tables show it. ROS-free, flies nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache

from ea_controller.config import Mode, XdotSource
from ea_flight.flight_config import flight_config
from ea_model.timing import StateSource

from ea_analysis.run_rows import Overrides, OverrideValue

XDOT_SOURCES = tuple(s.value for s in XdotSource)
MODES = tuple(m.value for m in Mode)
MISMATCH_PARAMETERS = ("mass", "inertia", "drag", "thrust_constant")
MISMATCH_SCALES = (0.8, 1.2)
MAIN_PRESET, MAIN_PERIOD_S = "paper_text", 20.0
EXTRA_SETTINGS = (("paper_text", 10.0), ("paper_code", 20.0), ("paper_code", 10.0))
"""(preset, period) of the extra cells: matched model and mass mismatch only."""
DISTURBANCE_FORCE_N = (0.5, 0.0, 0.0)
DISTURBANCE_TORQUE_NM = (0.01, 0.0, 0.0)


@dataclass(frozen=True)
class Perturbation:
    """What differs from the nominal flight in a cell: nothing, one model scale, or a disturbance."""

    name: str  # directory-safe, e.g. 'matched', 'mass_x1.2', 'force_bx0.5N'
    kind: str  # matched | mismatch | disturbance
    overrides: Overrides = ()
    parameter: str = ""  # mismatch: the scaled parameter of the controller's model
    scale: float = 1.0  # mismatch: its factor
    description: str = "the controller's model equals the vehicle"


MATCHED = Perturbation("matched", "matched")


def mismatch(parameter: str, scale: float) -> Perturbation:
    """The controller's model with one parameter scaled (plant and estimator keep the true value)."""
    if parameter not in MISMATCH_PARAMETERS:
        raise ValueError(f"mismatch parameter {parameter!r} unknown; allowed: {', '.join(MISMATCH_PARAMETERS)}")
    return Perturbation(f"{parameter}_x{scale:g}", "mismatch", ((f"controller.model.{parameter}_scale", scale),),
                        parameter, scale, f"controller.model.{parameter}_scale = {scale:g}")


def _axes_name(vector: Sequence[float], unit: str) -> str:
    """'bx0.5N' for (0.5, 0, 0): the non-zero body axes with their values."""
    return "_".join(f"b{axis}{value:g}{unit}" for axis, value in zip("xyz", vector, strict=True) if value != 0.0)


ESTIMATED_SUFFIX = "_dstates"
"""The name suffix of a disturbance cell whose EKF estimates a body wrench (``estimator.disturbance_states``)."""


def disturbance(force_n: Sequence[float] = (0.0, 0.0, 0.0), torque_nm: Sequence[float] = (0.0, 0.0, 0.0),
                estimated: bool = False) -> Perturbation:
    """A constant body-frame force and/or torque on the plant for the whole flight (the controller's model does
    not know it; the estimator neither, unless ``estimated``: then the EKF carries a body force and torque
    random walk, ``estimator.disturbance_states``, and estimates it)."""
    force, torque = tuple(float(v) for v in force_n), tuple(float(v) for v in torque_nm)
    parts: list[str] = []
    overrides: list[tuple[str, OverrideValue]] = []
    text: list[str] = []
    if any(force):
        parts.append("force_" + _axes_name(force, "N"))
        overrides.append(("sim.disturbance.force_n", force))
        text.append(f"sim.disturbance.force_n = {list(force)} N")
    if any(torque):
        parts.append("torque_" + _axes_name(torque, "Nm"))
        overrides.append(("sim.disturbance.torque_nm", torque))
        text.append(f"sim.disturbance.torque_nm = {list(torque)} N m")
    if not parts:
        raise ValueError("disturbance: force_n and torque_nm are both zero; give a non-zero force or torque")
    name = "_".join(parts)
    if estimated:
        name += ESTIMATED_SUFFIX
        overrides.append(("estimator.disturbance_states", True))
        text.append("estimator.disturbance_states = true (the EKF estimates a body force and torque random walk)")
    return Perturbation(name, "disturbance", tuple(overrides), description=", ".join(text))


CellColumns = dict[str, str | float]
"""The columns that name a cell in a table row (:meth:`Cell.columns`)."""


@dataclass(frozen=True)
class Cell:
    """One configuration of the study, flown in both modes with every seed."""

    preset: str
    period_s: float
    source: str  # controller.xdot_source
    perturbation: Perturbation = MATCHED
    state_source: str = StateSource.ESTIMATE.value

    @property
    def label(self) -> str:
        """The cell's part of its jobs' names (and run directories): its flights' ``label`` column."""
        return f"{self.source}/{self.perturbation.name}/{self.state_source}"

    @property
    def key(self) -> str:
        """The cell without its source: what the sources are compared within."""
        return f"{self.preset} T={self.period_s:g} {self.perturbation.name} {self.state_source}"

    @property
    def overrides(self) -> dict[str, OverrideValue]:
        """The parameters that make the preset this cell's flight (mode and seed aside)."""
        return {"controller.xdot_source": self.source, "controller.state_source": self.state_source,
                **dict(self.perturbation.overrides)}

    def columns(self) -> CellColumns:
        """The cell's own columns of a table row."""
        return {"preset": self.preset, "period_s": self.period_s, "perturbation": self.perturbation.name,
                "kind": self.perturbation.kind, "parameter": self.perturbation.parameter,
                "scale": self.perturbation.scale, "state_source": self.state_source, "source": self.source,
                "cell": self.key, "label": self.label}


@cache
def sources_for(preset: str) -> tuple[str, ...]:
    """The xdot sources a preset can fly: sensor needs the accelerometer and the gyro."""
    imu = flight_config(preset).sensors.imu
    return tuple(s for s in XDOT_SOURCES if s != XdotSource.SENSOR or (imu.accel_enabled and imu.gyro_enabled))


def default_cells() -> tuple[Cell, ...]:
    """Every cell of the study (see the module docstring)."""
    main: list[Perturbation] = [MATCHED]
    main += [mismatch(p, s) for p in MISMATCH_PARAMETERS for s in MISMATCH_SCALES]
    forced = [disturbance(force_n=DISTURBANCE_FORCE_N), disturbance(torque_nm=DISTURBANCE_TORQUE_NM)]
    estimated = [disturbance(force_n=DISTURBANCE_FORCE_N, estimated=True),
                 disturbance(torque_nm=DISTURBANCE_TORQUE_NM, estimated=True)]
    estimate, truth = StateSource.ESTIMATE.value, StateSource.TRUTH.value
    cells = [Cell(MAIN_PRESET, MAIN_PERIOD_S, source, p, estimate)
             for source in sources_for(MAIN_PRESET) for p in [*main, *forced, *estimated]]
    cells += [Cell(MAIN_PRESET, MAIN_PERIOD_S, source, p, truth)
              for source in sources_for(MAIN_PRESET) for p in [MATCHED, *forced]]
    extra = [MATCHED, *(mismatch("mass", s) for s in MISMATCH_SCALES)]
    cells += [Cell(preset, period, source, p, estimate)
              for preset, period in EXTRA_SETTINGS for source in sources_for(preset) for p in extra]
    return tuple(cells)
