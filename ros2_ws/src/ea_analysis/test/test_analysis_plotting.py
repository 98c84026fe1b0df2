"""ea_analysis.plotting (figures of recorded flights), scripts/plot.py on both recording kinds, results_page inputs.

The error tracks are checked against scipy's rotations (an independent SO(3) implementation), the
shading against the flight's mode schedule and fault string, the figures for their documented pixel
size; plot.py is run on a core run's record file and on a bag written from the same record.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from ea_analysis.effects import PairedEffectEstimate
from ea_analysis.plotting import (
    DPI,
    FIGURE_NAMES,
    FIGURE_SIZE,
    estimation_error,
    flight_colours,
    labelled_flight,
    mode_switch_times,
    perceived_error,
    plot_all,
    reference_states,
)
from ea_analysis.results_page import METRICS, SweepFigures, awareness_figures, det_drop, write_page
from ea_analysis.statistics import Interval, MetricSpread, ModeSummary
from ea_analysis.sweep_tables import AggregateRow, Improvement, maneuver_demand
from ea_bringup.closed_loop import run_closed_loop
from ea_flight.flight_config import flight_config
from ea_flight.record import RECORD_FILE, FlightRecord
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[4]
FAULTS = "position_outage:0.1-0.2"
PIXELS = (round(FIGURE_SIZE[1] * DPI), round(FIGURE_SIZE[0] * DPI))


@pytest.fixture(scope="module")
def flights() -> list[tuple[FlightRecord, str]]:
    """A baseline flight switched to EA at 0.15 s, and an EA flight, 0.3 s each, with a position outage."""
    out = []
    for mode in ("baseline", "ea"):
        config = flight_config("paper_text", {"controller.mode": mode, "sim.faults": FAULTS})
        record = run_closed_loop(config, 0.3, mode_schedule=[(0.15, "ea")] if mode == "baseline" else ())
        out.append((record, mode))
    return out


def _assert_figure(path: Path) -> None:
    image = mpimg.imread(path)
    assert image.shape[:2] == PIXELS
    assert len(np.unique(image.reshape(-1, image.shape[2]), axis=0)) > 50  # not blank: many colours drawn


def test_flights_are_labelled_and_shaded_from_their_own_parameters(flights: list[tuple[FlightRecord, str]]) -> None:
    baseline, ea = (labelled_flight(record, mode) for record, mode in flights)
    assert baseline.label == "baseline (baseline)" and ea.label == "ea (ea)"
    assert list(baseline.fault_windows) == [("position_outage", 0.1, 0.2)]
    assert baseline.vehicle == flight_config("paper_text").vehicle
    np.testing.assert_allclose(mode_switch_times(baseline.record), [0.15], atol=1e-12)
    assert mode_switch_times(ea.record).size == 0
    assert flight_colours([baseline, ea]) == ["#8c564b", "#2ca02c"]
    assert flight_colours([ea, ea]) == ["#2ca02c", "#ff7f0e"]


def test_error_tracks_match_scipy_rotations(flights: list[tuple[FlightRecord, str]]) -> None:
    record = flights[0][0]
    xyzw = [1, 2, 3, 0]
    true_rot = Rotation.from_quat(record.x_true[:, 6:10][:, xyzw])
    hat_rot = Rotation.from_quat(record.x_hat[:, 6:10][:, xyzw])
    error = estimation_error(record)
    np.testing.assert_allclose(error[:, 0:3], record.x_true[:, 0:3] - record.x_hat[:, 0:3], atol=1e-15)
    np.testing.assert_allclose(error[:, 6:9], (hat_rot.inv() * true_rot).as_rotvec(), atol=1e-12)
    # reference: the setpoint's world velocity rotated into its body frame, its attitude, its body rates
    setpoint = record.setpoint
    ref_rot = Rotation.from_quat(setpoint[:, 3:7])  # the setpoint carries x, y, z, w like scipy
    reference = reference_states(record)
    np.testing.assert_allclose(reference[:, 3:6], ref_rot.inv().apply(setpoint[:, 7:10]), atol=1e-12)
    np.testing.assert_allclose(reference[:, 10:13], setpoint[:, 10:13], atol=0)
    perceived = perceived_error(record)
    np.testing.assert_allclose(perceived[:, 6:9], (ref_rot.inv() * hat_rot).as_rotvec(), atol=1e-12)
    np.testing.assert_allclose(perceived[:, 0:3], record.x_hat[:, 0:3] - setpoint[:, 0:3], atol=1e-15)


def test_plots_of_two_flights_have_expected_size_and_content(flights: list[tuple[FlightRecord, str]],
                                                              tmp_path: Path) -> None:
    labelled = [labelled_flight(record, mode) for record, mode in flights]
    paths = plot_all(labelled, tmp_path)
    assert [p.name for p in paths] == [f"{name}.png" for name in FIGURE_NAMES]
    for path in paths:
        _assert_figure(path)
    with pytest.raises(ValueError, match="flights is empty"):
        plot_all([], tmp_path)


def _write_bag(record: FlightRecord, bag_dir: Path) -> None:
    """A graph-shaped bag of ``record`` (the topics load_recording reads), written with ea_bag."""
    from ea_bag import BagWriter
    from ea_controller.diagnostics import encode_controller_diagnostics
    from ea_model.mixer import wrench_vector
    from ea_model.state import ODOM_SIZE, state_to_odometry_into
    from ea_ros.protocol import Manifest, encode_manifest, layouts, stamp_of_step
    from ea_ros.topics import APPLIED_WRENCH, CMD, CONTROLLER_DIAGNOSTICS, GROUND_TRUTH, ODOM, REFERENCE, SIM_STEP

    wire = layouts()
    writer = BagWriter(bag_dir, metadata={"params_file_text": record.params_text, "schema_version": "2",
                                          "namespace": ""})
    for topic in (GROUND_TRUTH, ODOM, REFERENCE, CMD, APPLIED_WRENCH, CONTROLLER_DIAGNOSTICS, SIM_STEP):
        writer.add_topic("/" + topic.name, topic.type_name, canonical=topic.name in wire)
    truth = np.zeros(ODOM_SIZE)
    for i, k in enumerate(record.step):
        stamp = stamp_of_step(int(k), record.dt)
        state_to_odometry_into(record.x_true[i], truth)
        payloads = {GROUND_TRUTH: wire[GROUND_TRUTH.name].encode(stamp, truth),
                    ODOM: wire[ODOM.name].encode(stamp, record.odometry[i]),
                    REFERENCE: wire[REFERENCE.name].encode(stamp, record.setpoint[i]),
                    CMD: wire[CMD.name].encode(stamp, wrench_vector(record.u_cmd[i])),
                    APPLIED_WRENCH: wire[APPLIED_WRENCH.name].encode(stamp, wrench_vector(record.u_act[i])),
                    CONTROLLER_DIAGNOSTICS: encode_controller_diagnostics(stamp, record.diagnostics[i])}
        for topic, payload in payloads.items():
            writer.write("/" + topic.name, payload, stamp, stamp)
    steps = int(record.step[-1]) + 1
    writer.write("/" + SIM_STEP.name, encode_manifest(Manifest(steps=steps, control_steps=len(record)), record.dt),
                 stamp_of_step(steps, record.dt), stamp_of_step(steps, record.dt))
    writer.close()


def _plot(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, EA_BOOTSTRAPPED="1")
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "plot.py"), *args], capture_output=True,
                          text=True, env=env, timeout=300)


def test_plot_cli_on_a_record_and_on_a_bag(flights: list[tuple[FlightRecord, str]], tmp_path: Path) -> None:
    """plot.py draws the four PNGs from a core run dir (record file, default out dir) and from a bag dir."""
    record = flights[0][0]
    run = tmp_path / "core_run"
    run.mkdir()
    record.save(run / RECORD_FILE)
    bag = tmp_path / "graph_run" / "bag"
    _write_bag(record, bag)
    from ea_analysis.recording import load_recording

    back = load_recording(bag)
    np.testing.assert_array_equal(back.x_true, record.x_true)
    np.testing.assert_array_equal(back.diagnostics[:, 0:4], record.diagnostics[:, 0:4])

    done = _plot(str(run))
    assert done.returncode == 0, done.stderr
    for name in FIGURE_NAMES:
        _assert_figure(run / "figures" / f"{name}.png")
    done = _plot(str(bag), str(run / RECORD_FILE), "--out", str(tmp_path / "both"))
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [str(tmp_path / "both" / f"{name}.png") for name in FIGURE_NAMES]
    for name in FIGURE_NAMES:
        _assert_figure(tmp_path / "both" / f"{name}.png")
    bad = _plot(str(tmp_path / "graph_run" / "nothing"))
    assert bad.returncode == 2 and "not a recording" in bad.stderr


def test_maneuver_demand_of_the_lateral_step_against_closed_forms() -> None:
    for velocity, rise in ((2.0, 0.5), (8.0, 0.25)):
        config = flight_config("paper_text", {"reference.kind": "lateral_step", "reference.step_velocity_mps": velocity,
                                              "reference.step_rise_s": rise})
        demand = maneuver_demand(config, 8.0)  # the mid-rise instants (t = 2 s, 4 s) lie on its 1 ms grid
        # the C^4 smoothstep's steepest slope is 630 (1/2 · 1/2)^4 = 2.4609 at mid-rise
        assert demand["peak_demand_mps2"] == pytest.approx(velocity * 630.0 / 256.0 / rise, rel=1e-6)
        vehicle = config.vehicle
        budget = 0.9 * 4.0 * vehicle.thrust_constant * (vehicle.max_rotor_speed_rpm * 2.0 * np.pi / 60.0) ** 2
        holdable = np.sqrt(budget**2 - (vehicle.mass * vehicle.gravity) ** 2) / vehicle.mass
        assert demand["available_mps2"] == pytest.approx(holdable, rel=1e-9)


def test_results_page_reads_flight_records(flights: list[tuple[FlightRecord, str]], tmp_path: Path) -> None:
    """The awareness figure and det-drop column from FlightRecords; the page from minimal sweep rows."""
    records = {("paper_text", 2.0, mode): record for record, mode in flights}
    # Σ̄ is a correlation matrix: 0 <= det Σ̄ <= 1 (Hadamard), so the dip lies in [0, 1]
    assert 0.0 <= det_drop(flights[0][0]) <= 1.0
    figures = awareness_figures(records, tmp_path)
    assert [p.name for p in figures] == ["awareness_paper_text.png"]
    _assert_figure(figures[0])
    modes = {mode: ModeSummary(3, int(mode == "baseline"), "", {m: MetricSpread(1.0, 0.1) for m in METRICS})
             for mode in ("baseline", "ea")}
    effect = PairedEffectEstimate(paper=Interval(6.0, 2.0, 10.0, 3), per_seed=Interval(5.0, 1.0, 9.0, 3),
                                  equivalence=Interval(6.0, 3.0, 9.0, 3), p_value=0.001, p_holm=0.004)
    entry = AggregateRow("", "paper_text", 46.3, 1.0, mean_speed_mps=1.0, max_speed_mps=2.0, modes=modes, paired_n=3,
                         improvements={m: Improvement(5.0, 1.0, 9.0, 4.0) for m in METRICS},
                         effects={m: effect for m in METRICS})
    page = write_page("./scripts/sweep.py --seeds 3", tmp_path / "results.md", [entry], [], {"seeds": 3},
                      SweepFigures(rmse=figures[0]))
    text = page.read_text()
    assert "Generated by `./scripts/sweep.py --seeds 3`" in text
    # the paper's form with its bootstrap interval, the mean of per-seed changes, the Holm p and the verdict
    assert ("| 46.3 | 1.00 / 2.00 | trk. pos [m] | 1 ± 0.1 | 1 ± 0.1 | 1 of 3 / 0 of 3 | +6.0 % [+2.0, +10] | "
            "+5.0 % [+1.0, +9.0] | 0.004 | EA better | ±4 % |") in text
    assert "EA better" in text
