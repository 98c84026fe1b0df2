"""The flight configuration stays light to read: no compiled kernels (numba) nor scipy on import, the presets'
reference summaries without scipy's quadrature (the stored arc lengths are quad's, bit for bit), the closest
preset of a preset's own flight."""

from __future__ import annotations

import itertools
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from ea_flight.flight_config import _same, closest_preset, flight_config, known_presets, preset_path
from ea_model.config import load_params_file
from ea_reference import trajectories
from ea_reference.config import ReferenceConfig
from ea_reference.trajectories import QUAD_ARC_LENGTHS, lemniscate_arc_length

HEAVY = ("numba", "llvmlite", "scipy", "rclpy")


def _modules_after(code: str) -> list[str]:
    """The HEAVY packages a fresh interpreter has loaded after running ``code``."""
    probe = f"import sys\n{code}\nprint(sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r})))\n"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, EA_BOOTSTRAPPED="1"))
    assert done.returncode == 0, done.stderr
    return list(eval(done.stdout))  # a printed list of names


def test_reading_a_configuration_imports_no_kernels_nor_scipy() -> None:
    text_of = "from ea_flight.flight_config import flight_config, params_file_text\n"
    assert _modules_after(text_of) == []
    assert _modules_after("import ea_flight.record, ea_reference, ea_reference.config, ea_model.settings") == []
    summary = ("from ea_flight.flight_config import FlightConfig\n"
               "print(FlightConfig().reference_summary(), file=sys.stderr)")
    assert _modules_after(summary) == []


def test_every_presets_arc_length_is_stored_as_quad_gives_it(monkeypatch: pytest.MonkeyPatch) -> None:
    stored = dict(QUAD_ARC_LENGTHS)
    monkeypatch.setattr(trajectories, "QUAD_ARC_LENGTHS", {})  # lemniscate_arc_length integrates every amplitude
    for preset in known_presets():
        flat = load_params_file(preset_path(preset))
        amplitude = tuple(float(a) for a in flat.get("reference.amplitude", ReferenceConfig().amplitude))
        assert amplitude in stored, (preset, amplitude)
        assert stored[amplitude] == lemniscate_arc_length(amplitude), preset  # bit for bit


def test_other_amplitudes_are_integrated() -> None:
    assert lemniscate_arc_length((0.0, 1.0, 0.0)) == pytest.approx(8.0, rel=1e-12)  # 4 |cos 2θ| over a cycle
    assert lemniscate_arc_length((1.0, 0.0, 0.0)) == pytest.approx(4.0, rel=1e-12)


def test_a_presets_flight_is_closest_to_that_preset() -> None:
    for preset in known_presets():
        name, overrides = closest_preset(flight_config(preset).to_flat())
        assert (name, overrides) == (preset, {}), preset
    name, overrides = closest_preset(flight_config("paper_text", {"controller.mode": "ea"}).to_flat())
    assert name == "paper_text" and overrides == {"controller.mode": "ea"}


def test_same_number_is_numpys_isclose() -> None:
    values = [0.0, -0.0, 1.0, 1.0 + 1e-13, 1.0 + 2e-12, 1e300, math.inf, -math.inf, math.nan, 5, 3, 1e-320]
    for a, b in itertools.product(values, values):
        assert _same(a, b) == bool(np.isclose(float(a), float(b), rtol=1e-12, atol=0.0)), (a, b)
    assert _same([1.0, 2.0], (1.0, 2.0 + 1e-14)) and not _same([1.0], [1.0, 2.0])
