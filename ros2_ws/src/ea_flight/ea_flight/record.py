"""The flight record: a flight's per-control-step arrays, as the ROS-free loop writes it and a bag is read back.

Row i holds the flight at its i-th control instant, step k_i (t = k_i dt): the true state, the
estimate exactly as /odom carries it (x̂ with the pose and twist covariances), the setpoint as
/reference carries it, the command /cmd(t_k), the wrench the rotors deliver at t_k
(/sim/applied_wrench) and the controller's diagnostics. A core run records the same rosbag2 bag as a graph
run (``ea_bringup.flight``, :attr:`RecordFormat.BAG`, the default) or, for sweeps, only this record as
``record.zip`` (:attr:`RecordFormat.ZIP`: a documented columnar file, see :meth:`FlightRecord.save`, readable
by this project only; ``scripts/record_to_bag.py`` turns it into the bag). A bag yields the same record
(``ea_analysis.recording``), so every analysis tool reads both kinds.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from ea_controller.diagnostics import D_EA, D_SATURATED, DIAGNOSTICS_SIZE
from ea_model.reference_state import SETPOINT_SIZE
from ea_model.state import INPUT_DIM, ODOM_SIZE, STATE_DIM, states_from_odometry


class Backend(StrEnum):
    """Where a flight runs: the ROS 2 node graph, or the ROS-free loop in one process."""

    GRAPH = "graph"
    CORE = "core"


class RecordFormat(StrEnum):
    """What a saved core flight writes: the rosbag2 MCAP bag every outside tool opens, or the compact record."""

    BAG = "bag"  # <run>/bag: the graph's topics, schemas and metadata (ea_bringup.flight.record_to_bag)
    ZIP = "zip"  # <run>/record.zip: the per-control-step arrays only (FlightRecord.save); sweeps


RECORD_FILE = "record.zip"
RECORD_SCHEMA_VERSION = 1
ARRAYS = ("step", "x_true", "odometry", "setpoint", "u_cmd", "u_act", "diagnostics")
WIDTHS = {"x_true": STATE_DIM, "odometry": ODOM_SIZE, "setpoint": SETPOINT_SIZE, "u_cmd": INPUT_DIM, "u_act": INPUT_DIM,
          "diagnostics": DIAGNOSTICS_SIZE}


class RecordingError(ValueError):
    """The path is not a readable recording of a flight (the message says why)."""


def find_recording(path: Path | str) -> Path:
    """The bag directory or record file a path means: a run dir (with bag/ or RECORD_FILE), a bag dir, or a
    record file itself."""
    path = Path(path)
    if path.is_file() and path.suffix == Path(RECORD_FILE).suffix:
        return path
    if (path / RECORD_FILE).is_file():
        return path / RECORD_FILE
    for candidate in (path, path / "bag"):
        if candidate.is_dir() and any(candidate.glob("*.mcap")):
            return candidate
    raise RecordingError(f"{path}: not a recording (no {RECORD_FILE}, no *.mcap in it nor in {path / 'bag'})")


@dataclass
class FlightRecord:
    """Per-control-step arrays of one flight (see the module docstring), plus what the flight knew."""

    dt: float
    step: np.ndarray  # (N,) int64: the physics step k of each row
    x_true: np.ndarray  # (N, 13)
    odometry: np.ndarray  # (N, 85): /odom float vector (ea_model.vectors)
    setpoint: np.ndarray  # (N, 19): /reference float vector
    u_cmd: np.ndarray  # (N, 4): thrust, tau_x, tau_y, tau_z of /cmd
    u_act: np.ndarray  # (N, 4): delivered wrench at t_k (NaN where unknown)
    diagnostics: np.ndarray  # (N, 15): ea_controller.control_kernels.D_*
    params_text: str = ""  # the resolved params file of the flight
    stopped_reason: str = ""
    counters: dict[str, dict[str, int]] = field(default_factory=dict)  # estimator gate counters per sensor
    metadata: dict[str, str] = field(default_factory=dict)  # git revision, backend, schema version, ...

    @classmethod
    def allocate(cls, rows: int, dt: float) -> FlightRecord:
        """An empty record with room for ``rows`` rows (filled by :meth:`write_row`, cut by :meth:`truncate`)."""
        def blank(name: str) -> np.ndarray:
            return np.full((rows, WIDTHS[name]), np.nan)

        return cls(dt=dt, step=np.zeros(rows, dtype=np.int64), x_true=blank("x_true"), odometry=blank("odometry"),
                   setpoint=blank("setpoint"), u_cmd=blank("u_cmd"), u_act=blank("u_act"),
                   diagnostics=blank("diagnostics"))

    def write_row(self, row: int, k: int, x_true: np.ndarray, odometry: np.ndarray, setpoint: np.ndarray,
                  u_cmd: np.ndarray, u_act: np.ndarray, diagnostics: np.ndarray) -> None:
        """Fill row ``row`` with step k's values (copied)."""
        self.step[row] = k
        self.x_true[row] = x_true
        self.odometry[row] = odometry
        self.setpoint[row] = setpoint
        self.u_cmd[row] = u_cmd
        self.u_act[row] = u_act
        self.diagnostics[row] = diagnostics

    def truncate(self, rows: int) -> FlightRecord:
        """Keep the first ``rows`` rows (after an early stop)."""
        return self.select(slice(0, rows))

    def select(self, rows: slice | np.ndarray) -> FlightRecord:
        """The record restricted to ``rows`` (every per-row array sliced alike)."""
        arrays = {name: getattr(self, name)[rows] for name in ARRAYS}
        return FlightRecord(dt=self.dt, **arrays, params_text=self.params_text, stopped_reason=self.stopped_reason,
                            counters=self.counters, metadata=self.metadata)

    def __len__(self) -> int:
        return int(self.step.shape[0])

    @property
    def time(self) -> np.ndarray:
        """t_k = k dt of each row [s]."""
        return self.step * self.dt

    @property
    def x_hat(self) -> np.ndarray:
        """(N, 13) estimated states."""
        return states_from_odometry(self.odometry)

    @property
    def ea_active(self) -> np.ndarray:
        """(N,) bool: the controller ran in EA mode at that step."""
        return self.diagnostics[:, D_EA] > 0.5

    @property
    def saturated(self) -> np.ndarray:
        """(N,) bool: the unsaturated command left the rotor limits."""
        return self.diagnostics[:, D_SATURATED] > 0.5

    def save(self, path: Path | str) -> Path:
        """Write ``path`` (a directory gets RECORD_FILE inside).

        The file is a zip archive (entries stored, not deflated) holding ``info.json`` — dt, the record
        schema version, params_text, stopped_reason, counters, metadata, and per array its dtype and
        shape — and, per array (step int64; x_true, odometry, setpoint, u_cmd, u_act, diagnostics
        float64, little-endian, row per control step), an entry ``<name>.zst``: the array's bytes
        shuffled by byte significance (byte b of each column's elements over time together, so the slowly
        varying high bytes sit side by side) and compressed with zstd level 3. Lossless; about half the
        raw size, written in ~0.1 s per 20 s of flight.
        """
        path = Path(path)
        if path.is_dir():
            path = path / RECORD_FILE
        arrays = {name: np.ascontiguousarray(getattr(self, name)) for name in ARRAYS}
        info = {"dt": self.dt, "schema_version": RECORD_SCHEMA_VERSION, "params_text": self.params_text,
                "stopped_reason": self.stopped_reason, "counters": self.counters, "metadata": dict(self.metadata),
                "arrays": {name: {"dtype": array.dtype.str, "shape": list(array.shape)}
                           for name, array in arrays.items()}}
        compressor = zstandard.ZstdCompressor(level=3)
        with zipfile.ZipFile(path, "x", compression=zipfile.ZIP_STORED) as archive:
            archive.writestr("info.json", json.dumps(info, indent=1))
            for name, array in arrays.items():
                archive.writestr(f"{name}.zst", compressor.compress(_shuffle(array)))
        return path

    @classmethod
    def load(cls, path: Path | str) -> FlightRecord:
        """Read a record written by :meth:`save` (``path`` may be the run directory)."""
        path = Path(path)
        if path.is_dir():
            path = path / RECORD_FILE
        decompressor = zstandard.ZstdDecompressor()
        with zipfile.ZipFile(path) as archive:
            info: Mapping[str, Any] = json.loads(archive.read("info.json"))  # JSON: values of any type
            if int(info.get("schema_version", 0)) > RECORD_SCHEMA_VERSION:
                raise ValueError(f"{path}: record schema version {info.get('schema_version')} is newer than this "
                                 f"code reads ({RECORD_SCHEMA_VERSION})")
            arrays = {}
            for name in ARRAYS:
                spec = info["arrays"][name]
                raw = decompressor.decompress(archive.read(f"{name}.zst"))
                arrays[name] = _unshuffle(raw, np.dtype(spec["dtype"]), tuple(spec["shape"]))
        return cls(dt=float(info["dt"]), **arrays, params_text=str(info.get("params_text", "")),
                   stopped_reason=str(info.get("stopped_reason", "")), counters=dict(info.get("counters", {})),
                   metadata={str(k): str(v) for k, v in dict(info.get("metadata", {})).items()})


def _shuffle(array: np.ndarray) -> bytes:
    """The array's bytes by significance, then column, then row: byte 0 of column 0 over all rows, ... (lossless)."""
    rows = array.shape[0]
    width = array.dtype.itemsize
    planes = array.reshape(rows, -1).view(np.uint8).reshape(rows, -1, width).transpose(2, 1, 0)
    return np.ascontiguousarray(planes).tobytes()


def _unshuffle(data: bytes, dtype: np.dtype[Any], shape: tuple[int, ...]) -> np.ndarray:
    rows = shape[0]
    width = dtype.itemsize
    columns = int(np.prod(shape[1:])) if len(shape) > 1 else 1
    planes = np.frombuffer(data, dtype=np.uint8).reshape(width, columns, rows)
    return np.ascontiguousarray(planes.transpose(2, 1, 0)).view(dtype).reshape(shape).copy()
