"""``fly()``: the one entry point of a flight, whatever runs it (run.py, the sweep's workers, bench.py).

``backend=graph`` flies the node graph (ea_bringup.graph), whose recorder writes the bag ``<out>/bag``.
``backend=core`` flies the ROS-free loop in this process (ea_bringup.closed_loop) and, with an output
directory, records ``<out>/bag`` too (``record_format=bag``, the default: :func:`record_to_bag`) or only the
compact per-control-step record ``<out>/record.zip`` (``record_format=zip``, for sweeps; ea_flight.record).
Both backends give a :class:`FlightResult` whose recording every analysis tool reads
(``ea_analysis.recording.load_recording``); in lockstep the two are the same flight (tested: max difference 0.0).

The core bag (:func:`record_to_bag`) is the graph's bag of the same flight: the same rosbag2 MCAP layout
(ea_bag.BagWriter), the same 13 topics in the same order with the same types, schemas, RIHS01 hashes and QoS
offers, and on every flight topic — /clock, /sim/ground_truth, /sim/applied_wrench, /imu, /position, /velocity
(delayed samples included, with their own stamps), /odom, /reference, /cmd, /controller/diagnostics and the
done manifest on /sim/step — the payloads the graph's nodes publish, bit for bit, with the lockstep recorder's
sim-clock log times (each message's own stamp). It differs in what only a node graph has:

* /rosout and /parameter_events are declared but empty (no node logs, no node declares parameters; an in-flight
  mode switch, ``fly(..., mode_schedule=...)``, shows in the per-step mode of /controller/diagnostics only);
* MCAP ``publish_time`` is the log time (sim clock), not a recorder's wall-clock receive time, and messages are
  in log-time order (a recorder writes them as they arrive: /reference up to 64 control periods early);
* ``ea_run_config`` names ``node: ea_core`` and holds ``backend: core`` (what ea_analysis.recording reports).

How it is built: the record fixes every command, and the simulator (and, when odom is published between
control instants, the estimator) is a deterministic function of the configuration, the seed and the commands.
So the plant and sensors are flown again with the recorded commands (~40 % of the flight's cost), each
control instant's true state (and estimate) checked equal to the record's, and every message encoded in bulk
(ea_bag.FixedLayout.encode_many, BagWriter.write_batch). A record file converts the same way
(``scripts/record_to_bag.py``).
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from ea_bag.codec import FixedLayout, encode_diagnostics_many
from ea_bag.write import BagWriter, TopicBatch
from ea_controller.config import Mode
from ea_controller.diagnostics import D_EA, DIAGNOSTIC_KEYS, FLAG_KEYS, encode_controller_diagnostics
from ea_flight.flight_config import FlightConfig, config_from_params_text, params_file_text, with_duration
from ea_flight.record import RECORD_FILE, Backend, FlightRecord, RecordFormat, RecordingError
from ea_model.config import params_from_document
from ea_model.mixer import WRENCH_SIZE, WRENCH_THRUST, WRENCH_TORQUE
from ea_ros.protocol import Manifest, Progress, encode_manifest, layouts, stamp_of_step
from ea_ros.topics import (
    APPLIED_WRENCH,
    CLOCK,
    CMD,
    CONTROLLER_DIAGNOSTICS,
    GROUND_TRUTH,
    IMU,
    ODOM,
    POSITION,
    REFERENCE,
    SIM_STEP,
    TOPICS,
    VELOCITY,
    Qos,
    Role,
    resolve,
)

from ea_bringup.derived_topics import BagDerivation
from ea_bringup.graph import ALL_ROLES, OutputDirError, ProgressCallback, check_output_dir, run_graph

#: What the core bag says it is (``ea_run_config``): recorder_node.BAG_SCHEMA_VERSION (tested equal; the node
#: module imports rclpy), and the writer.
CORE_BAG_SCHEMA_VERSION = 2
CORE_BAG_NODE = "ea_core"
#: Control periods the reference node publishes ahead of the clock: ea_reference.reference_node.LOOKAHEAD (tested
#: equal). A flight that stops at step K has the references up to t_{K + LOOKAHEAD N}, as the graph's.
REFERENCE_LOOKAHEAD = 64
#: Physics steps replayed between two bag writes (bounds memory; a crash keeps the bag's complete chunks).
BATCH_STEPS = 4000
#: The recorder's QoS offer of every topic (keep-all reliable; /rosout transient-local, as rcl's).
_QOS_KEEP_ALL = {"history": "keep_all", "reliability": "reliable", "durability": "volatile"}


@dataclass
class FlightResult:
    """What a flight produced."""

    backend: Backend
    config: FlightConfig
    duration_s: float
    wall_s: float
    recording: Path | None  # the bag directory, or record.zip (core, record_format=zip); None for an unsaved flight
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
    record_format: RecordFormat | str = RecordFormat.BAG,
) -> FlightResult:
    """Fly ``config`` for ``duration_s`` (default sim.duration_s) on ``backend``.

    ``out_dir``: the run directory (graph: required; core: optional, the recording is saved there: the bag, or
    with ``record_format='zip'`` the record file). ``domain_id`` (graph): ROS_DOMAIN_ID of the run (default
    $ROS_DOMAIN_ID or 42). ``real_time``, ``floor``, ``namespace`` and ``roles`` are graph options;
    ``mode_schedule`` [(t, mode)] and ``record_format`` are core options (in the graph, modes are switched
    through the controller's parameter services). ``progress(Progress)`` (ea_ros.protocol) is called about
    once per wall second.
    """
    backend = Backend(backend)
    record_format = RecordFormat(record_format)
    config = with_duration(config, duration_s)
    duration = config.plant.duration_s
    start = time.monotonic()
    if backend == Backend.GRAPH:
        if out_dir is None:
            raise ValueError("fly(backend=graph) needs an output directory for its bag")
        if mode_schedule:
            raise ValueError("a mode schedule is a core option; in the graph switch modes with scripts/set_mode.py")
        if record_format != RecordFormat.BAG:
            raise ValueError(f"record_format={record_format.value!r}: the graph records a bag (its recorder node)")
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
    if target is not None and record_format == RecordFormat.ZIP and (target / RECORD_FILE).exists():
        raise OutputDirError(f"output {target / RECORD_FILE}: exists (a record is never overwritten); choose "
                             "another --out or remove it")
    record = run_closed_loop(config, None, mode_schedule, progress=report)
    record.metadata.update({"backend": Backend.CORE.value, "git_revision": git_revision or _revision()})
    if progress is not None:
        flown = len(record) * config.controller.period_steps
        progress(Progress(flown, steps, time.monotonic() - start, 0, 0.0, sim_s=flown * config.settings.dt))
    recording = None
    if target is not None:
        (target / "params.yaml").write_text(params_file_text(config))
        if record_format == RecordFormat.ZIP:
            recording = record.save(target / RECORD_FILE)
        else:
            recording = record_to_bag(record, target / "bag", config)
    return FlightResult(backend, config, duration, time.monotonic() - start, recording, record)


def _revision() -> str:
    from ea_bag.provenance import git_revision  # core flights only (a graph's recorder stamps its own bag)

    return git_revision()


# ------------------------------------------------------------------------------------ the core bag


class _Samples:
    """One sensor topic's samples of the current batch (stamps and vectors, preallocated, grown if needed)."""

    def __init__(self, layout: FixedLayout, capacity: int) -> None:
        self.layout = layout
        self.stamps = np.empty(capacity, dtype=np.int64)
        self.values = np.empty((capacity, layout.size))
        self.count = 0

    def add(self, stamp: int, values: np.ndarray) -> None:
        """One sample (its values copied)."""
        n = self.count
        if n == self.stamps.size:  # delayed samples may add a few: grow
            self.stamps = np.concatenate([self.stamps, np.empty_like(self.stamps)])
            self.values = np.concatenate([self.values, np.empty_like(self.values)])
        self.stamps[n] = stamp
        self.values[n] = values
        self.count = n + 1

    def take(self, topic: str) -> TopicBatch:
        """The batch so far (log time = stamp, as the lockstep recorder logs it), emptied."""
        n, self.count = self.count, 0
        stamps = self.stamps[:n].copy()
        return TopicBatch(topic, stamps, self.layout.encode_many(stamps, self.values[:n]))


def run_config_metadata(params_text: str, git_revision: str) -> dict[str, str]:
    """The ``ea_run_config`` of a core bag: what the graph's recorder stores (every resolved parameter as the repr
    of its value as the params file's YAML gives it, the file's text, the revision, the bag schema version, the
    root namespace), plus the writer (``node``) and ``backend: core``."""
    document = yaml.load(params_text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader)) or {}  # = safe_load
    metadata = {"node": CORE_BAG_NODE, "backend": Backend.CORE.value, "git_revision": git_revision,
                "schema_version": str(CORE_BAG_SCHEMA_VERSION), "namespace": "/"}
    metadata.update({k: repr(v) for k, v in sorted(params_from_document(document, "record").items())})
    metadata["params_file_text"] = params_text
    return metadata


def record_to_bag(record: FlightRecord, bag_dir: Path | str, config: FlightConfig | None = None) -> Path:
    """Write the rosbag2 bag of a core flight's record to ``bag_dir`` (see the module docstring); its path.

    ``config``: the flight's configuration when the caller has it (default: parsed from ``record.params_text``).
    Raises RecordingError naming the step and what differs when the replayed plant (or estimator) does not give
    the record's true state (or estimate), e.g. a record flown by other code, or naming what is missing; ea_bag's
    BagExistsError / BagNotWritableError for an unusable ``bag_dir`` (nothing is written then).
    """
    if not record.params_text:
        raise RecordingError("record has no run configuration (params_text is empty): cannot replay it")
    if config is None:
        config = config_from_params_text(record.params_text, "record")
    dt = config.settings.dt
    steps = config.steps()
    period = config.controller.period_steps
    rows = len(record)
    if rows == 0:
        raise RecordingError("record holds no control step: nothing to record")
    planned = -(-steps // period)
    if not record.stopped_reason and rows != planned:
        raise RecordingError(f"record holds {rows} control steps but its configuration flies {planned} "
                             f"({steps} steps of {dt} s, controller.period_steps = {period}) and it did not stop")
    expected = np.arange(rows, dtype=np.int64) * period
    if not np.array_equal(record.step, expected):
        first = int(np.flatnonzero(record.step != expected)[0])
        raise RecordingError(f"record row {first} is step {int(record.step[first])}, expected {int(expected[first])} "
                             f"(one row per control instant, controller.period_steps = {period})")
    flown = int(record.step[-1]) + 1 if record.stopped_reason else steps  # the steps whose messages the sim sent
    existed = Path(bag_dir).is_dir()
    writer = BagWriter(bag_dir, metadata=run_config_metadata(record.params_text,
                                                             record.metadata.get("git_revision", "unrecorded")),
                       custom_data={"schema_version": str(CORE_BAG_SCHEMA_VERSION)})
    try:
        names = _add_topics(writer)
        derivation = BagDerivation()  # the recorder's derived topics (tf, tf_static, numeric diagnostics, errors)
        derivation.declare(writer)
        published = _replay(record, config, flown, writer, names, derivation)
        last_reference = min(steps - 1, int(record.step[-1]) + REFERENCE_LOOKAHEAD * period)
        _write_references(record, config, last_reference, writer, names, derivation)
        manifest = Manifest(steps=flown, counts={name: n for name, n in published.items() if n},
                            reason=record.stopped_reason, control_steps=rows)
        writer.write_batch([TopicBatch(names[SIM_STEP.name], np.array([stamp_of_step(flown, dt)]),
                                       [encode_manifest(manifest, dt)])])
        derivation.write(writer)
    except BaseException:  # no half bag that reads like a flight: what was written goes
        writer.close()
        for path in (writer.mcap_path, writer.bag_dir / "metadata.yaml"):
            path.unlink(missing_ok=True)
        if not existed:
            writer.bag_dir.rmdir()
        raise
    writer.close()
    return writer.bag_dir


def _add_topics(writer: BagWriter) -> dict[str, str]:
    """Every graph topic, in the recorder's order with its QoS offer; {relative name: bag topic name}."""
    fixed = set(layouts())
    names = {}
    for topic in TOPICS:
        names[topic.name] = resolve(topic.name)
        qos = {**_QOS_KEEP_ALL, "durability": "transient_local" if topic.qos == Qos.ROSOUT else "volatile"}
        writer.add_topic(names[topic.name], topic.type_name, qos, canonical=topic.name in fixed)
    return names


def _replay(record: FlightRecord, config: FlightConfig, flown: int, writer: BagWriter,
            names: dict[str, str], derivation: BagDerivation) -> dict[str, int]:
    """Fly steps 0 .. flown - 1 again with the recorded commands and write every step's messages but the
    reference's, BATCH_STEPS steps at a time; the sim's published counts per topic (its done manifest's)."""
    from ea_bringup.closed_loop import build_components  # the components exactly as the flight built them

    grid = stamp_of_step(1, config.settings.dt)
    period = config.controller.period_steps
    estimation_period = config.estimator.period_steps
    parts = build_components(config, config.steps())
    sim = parts.simulator
    # odom between control instants exists only when the estimator runs faster than the controller
    estimator = parts.estimator if estimation_period < period else None
    wire = layouts()
    truth = np.empty((BATCH_STEPS, wire[GROUND_TRUTH.name].size))
    wrench = np.empty((BATCH_STEPS, wire[APPLIED_WRENCH.name].size))
    states = np.empty((BATCH_STEPS // period + 1, record.x_true.shape[1]))  # at the control instants
    estimates = np.empty((BATCH_STEPS // estimation_period + 1, wire[ODOM.name].size))
    samples = {name: _Samples(wire[name], BATCH_STEPS + 1) for name in (IMU.name, POSITION.name, VELOCITY.name)}
    imu, position, velocity = samples[IMU.name], samples[POSITION.name], samples[VELOCITY.name]
    published = dict.fromkeys((CLOCK.name, GROUND_TRUTH.name, APPLIED_WRENCH.name, IMU.name, POSITION.name,
                               VELOCITY.name), 0)
    u_cmd = np.array(config.initial.command, dtype=float)
    commands = record.u_cmd

    def write(first: int, end: int) -> None:
        """The messages of steps first .. end - 1."""
        stamps = np.arange(first, end, dtype=np.int64) * grid
        rows = np.arange(-(-first // period), -(-end // period), dtype=np.int64)  # control instants in the batch
        instants = rows * period * grid
        _check(record, rows, "true state", states[:rows.size], record.x_true[rows])
        if estimator is None:
            odom_stamps, odom_values = instants, record.odometry[rows]
        else:
            odom_steps = np.arange(-(-first // estimation_period), -(-end // estimation_period)) * estimation_period
            odom_stamps, odom_values = odom_steps * grid, estimates[:odom_steps.size]
            at_control = (odom_steps % period) == 0
            _check(record, rows, "estimate (odom)", odom_values[at_control], record.odometry[rows])
        command = np.zeros((rows.size, WRENCH_SIZE))
        command[:, WRENCH_THRUST] = record.u_cmd[rows, 0]
        command[:, WRENCH_TORQUE] = record.u_cmd[rows, 1:4]
        sim_batches = {name: samples[name].take(names[name]) for name in samples if samples[name].count}
        sim_batches[CLOCK.name] = TopicBatch(names[CLOCK.name], stamps, wire[CLOCK.name].encode_many(
            stamps, np.empty((stamps.size, 0))))
        sim_batches[GROUND_TRUTH.name] = TopicBatch(names[GROUND_TRUTH.name], stamps, wire[
            GROUND_TRUTH.name].encode_many(stamps, truth[:stamps.size]))
        sim_batches[APPLIED_WRENCH.name] = TopicBatch(names[APPLIED_WRENCH.name], stamps, wire[
            APPLIED_WRENCH.name].encode_many(stamps, wrench[:stamps.size]))
        for name, batch in sim_batches.items():
            published[name] += len(batch)
        batches = [
            *sim_batches.values(),
            TopicBatch(names[ODOM.name], odom_stamps, wire[ODOM.name].encode_many(odom_stamps, odom_values)),
            TopicBatch(names[CMD.name], instants, wire[CMD.name].encode_many(instants, command)),
            TopicBatch(names[CONTROLLER_DIAGNOSTICS.name], instants,
                       controller_diagnostics_payloads(instants, record.diagnostics[rows])),
        ]
        writer.write_batch(batches)
        derivation.collect_batch(batches)

    first = first_row = first_estimate = 0  # the batch's first step, its first control and estimation instants
    for k in range(flown):
        j = k - first
        frame = sim.sense(k)
        stamp = k * grid
        if frame.has_imu:
            imu.add(stamp, frame.imu)
        if frame.has_position:
            position.add(stamp, frame.position)
        if frame.has_velocity:
            velocity.add(stamp, frame.velocity)
        truth[j] = sim.truth
        wrench[j] = sim.applied_wrench
        for topic, stamp_step, vector in frame.late:  # delayed samples, with their own stamps
            samples[topic].add(stamp_step * grid, vector)
        if estimator is not None:
            for topic, _stamp, vector in frame.late:
                estimator.count_stale(topic, vector)
            estimator.fuse(frame.imu if frame.has_imu else None, frame.position if frame.has_position else None,
                           frame.velocity if frame.has_velocity else None)
            if k % estimation_period == 0:
                estimates[k // estimation_period - first_estimate] = estimator.odometry()
        if k % period == 0:
            states[k // period - first_row] = sim.x
            u_cmd[:] = commands[k // period]
        if j + 1 == BATCH_STEPS:
            write(first, k + 1)
            first = k + 1
            first_row, first_estimate = -(-first // period), -(-first // estimation_period)
        if k + 1 < flown:
            sim.advance(u_cmd)
            if estimator is not None:
                estimator.predict(u_cmd)
    if first < flown:
        write(first, flown)
    return published


def controller_diagnostics_payloads(stamps_ns: np.ndarray, diagnostics: np.ndarray) -> list[bytes]:
    """/controller/diagnostics of many control steps: ``encode_controller_diagnostics`` of each row, in bulk.

    The controller node's KeyValues (ea_controller.diagnostics: the float keys as ``repr``, ``mode`` third, the
    flags as true/false, the mode as the status message) laid out by ``ea_bag.codec.encode_diagnostics_many``;
    the first and last payload are compared with the node's own encoder, and on any difference (its format
    changed) every payload is taken from it.
    """
    n = len(stamps_ns)
    if n == 0:
        return []
    modes = np.where(diagnostics[:, D_EA] > 0.5, "ea", "baseline").tolist()
    keys = [key for key, _ in DIAGNOSTIC_KEYS]
    columns = [list(map(repr, diagnostics[:, index].tolist())) for _, index in DIAGNOSTIC_KEYS]
    keys.insert(2, "mode")
    columns.insert(2, modes)
    keys += [key for key, _ in FLAG_KEYS]
    columns += [np.where(diagnostics[:, index] > 0.5, "true", "false").tolist() for _, index in FLAG_KEYS]
    payloads = encode_diagnostics_many(stamps_ns, "controller", modes, "ea_controller", 0, keys, columns)
    if any(payloads[i] != encode_controller_diagnostics(int(stamps_ns[i]), diagnostics[i]) for i in (0, n - 1)):
        return [encode_controller_diagnostics(int(stamps_ns[i]), diagnostics[i]) for i in range(n)]
    return payloads


def _check(record: FlightRecord, rows: np.ndarray, what: str, replayed: np.ndarray, recorded: np.ndarray) -> None:
    """RecordingError unless the replay gives the record's values bit for bit (NaN where the record has NaN)."""
    if np.array_equal(replayed, recorded, equal_nan=True):
        return
    bad = np.flatnonzero(~np.all((replayed == recorded) | (np.isnan(replayed) & np.isnan(recorded)), axis=1))
    row = int(rows[bad[0]])
    worst = float(np.nanmax(np.abs(replayed[bad[0]] - recorded[bad[0]])))
    raise RecordingError(f"replaying the record: the {what} at step {int(record.step[row])} (row {row} of "
                         f"{len(record)}) differs from the recorded one by up to {worst:.3g}: a record of another "
                         "code version or configuration cannot be turned into a bag")


def _write_references(record: FlightRecord, config: FlightConfig, last: int, writer: BagWriter,
                      names: dict[str, str], derivation: BagDerivation) -> None:
    """/reference of every control instant up to ``last``: the record's setpoints, then (a stopped flight) the
    ones the reference node had published ahead of the clock."""
    period = config.controller.period_steps
    instants = np.arange(0, last + 1, period, dtype=np.int64)
    values = np.empty((instants.size, record.setpoint.shape[1]))
    rows = min(len(record), instants.size)
    values[:rows] = record.setpoint[:rows]
    if instants.size > rows:
        from ea_reference.reference import SetpointTable, make_reference  # only for a stopped flight: rare

        table = SetpointTable(make_reference(config.reference, config.vehicle), config.settings.dt)
        for i in range(rows, instants.size):
            values[i] = table.at(int(instants[i]))
    stamps = instants * stamp_of_step(1, config.settings.dt)
    batches = [TopicBatch(names[REFERENCE.name], stamps, layouts()[REFERENCE.name].encode_many(stamps, values))]
    writer.write_batch(batches)
    derivation.collect_batch(batches)
