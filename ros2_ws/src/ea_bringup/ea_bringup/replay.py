"""Replay of a recorded flight into an estimator: the plan, the configuration, the comparison (ROS-free).

A replay republishes ``clock`` and the recorded messages of some of imu, position, velocity, cmd
as the recorded CDR payloads, bit for bit, each at the step the sim delivered it: on time at its
stamp, or, for a late sample (``sensor_delay`` fault), at its stamp plus the delay of the shared
sensor schedule (:mod:`ea_model.sensor_schedule`), so the estimator sees exactly the flight's
message sequence. A left-out sample topic is simply not republished: the graph flies a
configuration with that sensor disabled (:func:`replay_config`).

:func:`run_replay` starts the replay graph (ea_estimator, ea_recorder, ea_replay of
:mod:`ea_bringup.replay_node`) and compares the re-estimated odom with the recorded one
(:func:`compare_odometry`); scripts/replay.py is its command line.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from ea_bag import BagError, read_bag_once
from ea_bag.constants import RUN_CONFIG_METADATA_NAME
from ea_flight.flight_config import (
    FlightConfig,
    check_override,
    config_from_params_text,
    parameter_specs,
    parse_override,
)
from ea_flight.record import find_recording
from ea_model.config import ConfigError
from ea_model.plant_config import PlantConfig
from ea_model.sensor_schedule import SensorSchedule, sensor_schedule
from ea_model.sensor_suite import (
    IMU_ANGULAR_VELOCITY_COVARIANCE,
    IMU_LINEAR_ACCELERATION_COVARIANCE,
    IMU_ORIENTATION_COVARIANCE,
    NOT_PROVIDED,
    Sensor,
    SensorsConfig,
)
from ea_ros.protocol import Manifest, decode_manifest, layouts, step_of_stamp
from ea_ros.topics import CLOCK, CMD, IMU, ODOM, POSITION, SIM_STEP, VELOCITY, Role, resolve

from ea_bringup.graph import run_graph

#: What a replay may republish (relative names, in their within-step publication order).
REPLAYABLE: tuple[str, ...] = (IMU.name, POSITION.name, VELOCITY.name, CMD.name)
SAMPLE_TOPICS: tuple[str, ...] = (IMU.name, POSITION.name, VELOCITY.name)
#: The sensors each sample topic carries (the imu message holds gyro, accelerometer and AHRS attitude).
SENSORS_OF: dict[str, tuple[Sensor, ...]] = {IMU.name: (Sensor.IMU, Sensor.ATTITUDE),
                                             POSITION.name: (Sensor.POSITION,), VELOCITY.name: (Sensor.VELOCITY,)}
#: The parameters that switch off the sensors of a left-out sample topic.
DISABLING: dict[str, dict[str, bool]] = {
    IMU.name: {"sensors.imu.gyro_enabled": False, "sensors.imu.accel_enabled": False,
               "sensors.attitude.enabled": False},
    POSITION.name: {"sensors.position.enabled": False},
    VELOCITY.name: {"sensors.velocity.enabled": False},
}

MAX_LOOKAHEAD = 2
"""The estimator accepts samples at most one step ahead of the step it fuses, so at most 2 (lockstep: 1)."""

_ORIENTATION_PROVIDED = IMU_ORIENTATION_COVARIANCE.start
_GYRO_PROVIDED = IMU_ANGULAR_VELOCITY_COVARIANCE.start
_ACCEL_PROVIDED = IMU_LINEAR_ACCELERATION_COVARIANCE.start


class ReplayError(ValueError):
    """The recording cannot be replayed as asked (the message says why and what is allowed)."""


# ----------------------------------------------------------------------------------------- configuration


def replay_topics(names: Sequence[str]) -> tuple[str, ...]:
    """The relative names of the topics to republish (``/imu`` or ``imu``), in publication order.

    ReplayError for an unknown topic or when ``cmd`` is missing (the estimator predicts with it).
    """
    relative = [name.strip().strip("/") for name in names]
    unknown = [name for name, rel in zip(names, relative, strict=True) if rel not in REPLAYABLE]
    if unknown:
        raise ReplayError(f"cannot replay {unknown}; replayable: {', '.join('/' + t for t in REPLAYABLE)}")
    if CMD.name not in relative:
        raise ReplayError("/cmd must be replayed: the estimator predicts with the recorded commands")
    return tuple(t for t in REPLAYABLE if t in relative)


def flight_schedule(sensors: SensorsConfig, plant: PlantConfig, dt: float) -> SensorSchedule:
    """The sensor schedule of a flight, over as many steps as the sim and the estimator compute it (steps + 1)."""
    return sensor_schedule(sensors, plant.faults, dt, round(plant.duration_s / dt) + 1)


def replay_config(recorded: FlightConfig, topics: Sequence[str], overrides: Sequence[str] | Mapping[str, object] = (),
                  source: str = "replay") -> FlightConfig:
    """The configuration the replay graph flies: the recorded one, ``overrides`` (``name:=value``, e.g.
    estimator tuning) applied, and the sensors of every left-out sample topic disabled.

    ReplayError when an override changes the step, the duration or which samples the replayed topics
    hold (their sensor schedule): the recording has no other samples to give.
    """
    items = overrides.items() if isinstance(overrides, Mapping) else (parse_override(o) for o in overrides)
    flat = recorded.to_flat()
    known = parameter_specs()
    changed: dict[str, object] = {}
    for name, value in items:
        check_override(name, value, known)
        changed[name] = value
    for name in ("dt", "sim.duration_s"):
        if name in changed and changed[name] != flat[name]:
            raise ReplayError(f"{source}: the replay cannot change {name} ({flat[name]!r} recorded, "
                              f"{changed[name]!r} asked): the recording holds the recorded steps only")
    flat.update(changed)
    for topic in SAMPLE_TOPICS:
        if topic not in topics:
            flat.update(DISABLING[topic])
    try:
        config = FlightConfig.from_flat(flat, source, preset=recorded.preset)
    except ConfigError as err:
        raise ReplayError(str(err)) from err
    before = flight_schedule(recorded.sensors, recorded.plant, recorded.settings.dt)
    after = flight_schedule(config.sensors, config.plant, config.settings.dt)
    for topic in topics:
        for sensor in SENSORS_OF.get(topic, ()):
            if not (np.array_equal(before.taken[sensor], after.taken[sensor])
                    and np.array_equal(before.delay[sensor], after.delay[sensor])):
                names = ", ".join(sorted(changed)) or "none"
                raise ReplayError(f"{source}: the overrides ({names}) change which {sensor.value} samples the "
                                  f"estimator expects on /{topic}; the recording holds the recorded ones only "
                                  "(leave sensors.* and sim.faults as recorded, or leave the topic out)")
    return config


def _run_metadata(bag_dir: Path | str) -> dict[str, str]:
    """The bag's run configuration metadata; ReplayError if the bag is incomplete."""
    probe = read_bag_once(bag_dir, (), tolerate_truncation=True)
    if not probe.complete:
        raise ReplayError(f"{bag_dir}: the bag is incomplete (its recorder did not close it); make it whole first "
                          f"with: ./scripts/repair.py {bag_dir}")
    return probe.metadata.get(RUN_CONFIG_METADATA_NAME, {})


def recorded_config(bag_dir: Path | str) -> tuple[FlightConfig, str]:
    """(FlightConfig, namespace) of a graph run's bag, from its stored params file text."""
    run_config = _run_metadata(bag_dir)
    text = run_config.get("params_file_text", "")
    if not text:
        raise ReplayError(f"{bag_dir}: no params_file_text in the bag's {RUN_CONFIG_METADATA_NAME} metadata "
                          "(not a graph run of this stack?)")
    try:
        return config_from_params_text(text, f"{bag_dir} (recorded parameters)"), run_config.get("namespace", "")
    except ConfigError as err:
        raise ReplayError(str(err)) from err


# ----------------------------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class ReplayPlan:
    """What the replay publishes: per step k (index k), the (topic, payload) pairs in publication order."""

    steps: tuple[tuple[tuple[str, bytes], ...], ...]
    manifest: Manifest  # the recorded done manifest
    counts: dict[str, int]  # messages per published topic (relative names)

    @property
    def step_count(self) -> int:
        """Steps flown in the recording (the done manifest's count)."""
        return self.manifest.steps


def _imu_delay(schedule: SensorSchedule, j: int, values: np.ndarray) -> int:
    """The delivery delay of an imu message stamped step j: its attitude part or its gyro/accelerometer part."""
    delays = set()
    if values[_GYRO_PROVIDED] != NOT_PROVIDED or values[_ACCEL_PROVIDED] != NOT_PROVIDED:
        delays.add(int(schedule.delay[Sensor.IMU][j]))
    if values[_ORIENTATION_PROVIDED] != NOT_PROVIDED:
        delays.add(int(schedule.delay[Sensor.ATTITUDE][j]))
    if len(delays) != 1:
        raise ReplayError(f"/imu stamped step {j}: {'no part' if not delays else 'parts with different delays'} "
                          "(the sim sends delayed parts as messages of their own)")
    return delays.pop()


def _sample_taken(schedule: SensorSchedule, topic: str, j: int, values: np.ndarray) -> bool:
    if topic == IMU.name:
        inertial = values[_GYRO_PROVIDED] != NOT_PROVIDED or values[_ACCEL_PROVIDED] != NOT_PROVIDED
        attitude = values[_ORIENTATION_PROVIDED] != NOT_PROVIDED
        return (not inertial or bool(schedule.taken[Sensor.IMU][j])) and (
            not attitude or bool(schedule.taken[Sensor.ATTITUDE][j]))
    return bool(schedule.taken[SENSORS_OF[topic][0]][j])


def plan_replay(bag_dir: Path | str, topics: Sequence[str], *, dt: float, schedule: SensorSchedule,
                control_period: int, namespace: str | None = None) -> ReplayPlan:
    """The publication plan of a replay of ``topics`` of a recorded bag, for an estimator on step ``dt`` with
    sensor ``schedule`` and commands every ``control_period`` steps (``namespace``: of the recorded topics,
    None: from the bag's metadata).

    Each recorded sample goes to the step the sim delivered it at (its stamp, plus the schedule's
    delay for a late sample); ``cmd`` at its stamp. ReplayError (naming topic and step) if the bag
    lacks the done manifest, a clock step, a command of a control instant or a sample the schedule
    expects on time, or holds a sample the schedule does not take; ReplayError naming the file for a bag
    that cannot be read (a corrupt chunk).
    """
    topics = replay_topics(topics)
    if namespace is None:
        namespace = _run_metadata(bag_dir).get("namespace", "")
    names = {t: resolve(t, namespace) for t in (CLOCK.name, SIM_STEP.name, *topics)}
    try:
        contents = read_bag_once(bag_dir, tuple(names.values()))
    except BagError as err:  # complete but damaged (a corrupt chunk, counts that disagree with the summary)
        raise ReplayError(f"{bag_dir}: unreadable bag: {err}") from err
    manifest = None
    for _log, _pub, payload in contents.messages[names[SIM_STEP.name]]:
        manifest = decode_manifest(payload) or manifest
    if manifest is None:
        raise ReplayError(f"{bag_dir}: no done manifest on {names[SIM_STEP.name]} (the flight did not end?)")
    n = manifest.steps
    wire = layouts()
    per_step: list[list[tuple[str, bytes]]] = [[] for _ in range(n)]
    clock_steps = []
    for _log, _pub, payload in contents.messages[names[CLOCK.name]]:
        k = step_of_stamp(wire[CLOCK.name].decode(payload)[0], dt)
        if k < n:
            per_step[k].append((CLOCK.name, payload))
            clock_steps.append(k)
    if sorted(clock_steps) != list(range(n)):
        missing = sorted(set(range(n)) - set(clock_steps))
        raise ReplayError(f"{bag_dir}: {names[CLOCK.name]} has {len(clock_steps)} stamps for {n} steps "
                          f"(missing: {missing[:5]}{'...' if len(missing) > 5 else ''}; duplicates?)")
    counts = {CLOCK.name: n}
    on_time: dict[str, set[int]] = {t: set() for t in topics}
    late: list[tuple[int, str, bytes]] = []
    for topic in topics:
        layout = wire[topic]
        messages = contents.messages[names[topic]]
        stamps, values = layout.decode_many([m[2] for m in messages]) if messages else (np.zeros(0), None)
        sent = 0
        for i, (_log, _pub, payload) in enumerate(messages):
            j = step_of_stamp(int(stamps[i]), dt)
            if topic == CMD.name:
                delivery = j
            else:
                assert values is not None
                if j >= schedule.steps or not _sample_taken(schedule, topic, j, values[i]):
                    raise ReplayError(f"{bag_dir}: /{topic} stamped step {j} is a sample the sensor schedule "
                                      "does not take (recorded with other sensor parameters?)")
                delay = (_imu_delay(schedule, j, values[i]) if topic == IMU.name
                         else int(schedule.delay[SENSORS_OF[topic][0]][j]))
                delivery = j + delay
            if delivery >= n:
                continue  # the flight ended before it was due (the sim never sent it)
            if delivery == j:
                if j in on_time[topic]:
                    raise ReplayError(f"{bag_dir}: two /{topic} messages stamped step {j} delivered on time")
                on_time[topic].add(j)
                per_step[j].append((topic, payload))
            else:
                late.append((delivery, topic, payload))
            sent += 1
        counts[topic] = sent
    for delivery, topic, payload in late:  # the sim sends a step's late samples after its own
        per_step[delivery].append((topic, payload))
    for k in range(n):  # cmd last within a step
        per_step[k].sort(key=lambda item: item[0] == CMD.name)
    for topic in topics:
        if topic == CMD.name:
            expected = {k for k in range(n) if k % control_period == 0}
        else:
            expected = {k for k in range(n) if topic in schedule.topics_on_time(k)}
        missing = sorted(expected - on_time[topic])
        if missing:
            raise ReplayError(f"{bag_dir}: /{topic} lacks the samples of steps {missing[:5]}"
                              f"{'...' if len(missing) > 5 else ''} ({len(missing)} of {len(expected)}) that the "
                              "schedule of the replayed configuration expects")
    return ReplayPlan(tuple(tuple(items) for items in per_step), manifest, counts)


# ----------------------------------------------------------------------------------------- comparison


@dataclass(frozen=True)
class OdomComparison:
    """Per-stamp comparison of two bags' odom: steps compared, max |Δ| over all 85 values, identical payloads."""

    steps: int
    max_abs_diff: float
    identical_payloads: int
    only_recorded: tuple[int, ...]  # stamps [ns]
    only_replayed: tuple[int, ...]


def _odom_payloads(bag_dir: Path | str) -> dict[int, bytes]:
    probe = read_bag_once(bag_dir, (), tolerate_truncation=True)
    name = resolve(ODOM.name, probe.metadata.get(RUN_CONFIG_METADATA_NAME, {}).get("namespace", ""))
    messages = read_bag_once(bag_dir, (name,)).messages[name]
    stamps, _ = layouts()[ODOM.name].decode_many([m[2] for m in messages]) if messages else (np.zeros(0), None)
    return {int(s): m[2] for s, m in zip(stamps, messages, strict=True)}


def compare_odometry(recorded_bag: Path | str, replayed_bag: Path | str) -> OdomComparison:
    """Compare odom of two bags stamp by stamp (NaN equals NaN; NaN against a number counts as infinite)."""
    recorded, replayed = _odom_payloads(recorded_bag), _odom_payloads(replayed_bag)
    common = sorted(set(recorded) & set(replayed))
    layout = layouts()[ODOM.name]
    largest = 0.0
    if common:
        _, a = layout.decode_many([recorded[s] for s in common])
        _, b = layout.decode_many([replayed[s] for s in common])
        both_nan = np.isnan(a) & np.isnan(b)
        diff = np.where(both_nan, 0.0, np.abs(a - b))
        largest = float(np.max(np.where(np.isnan(diff), np.inf, diff)))
    return OdomComparison(steps=len(common), max_abs_diff=largest,
                          identical_payloads=sum(recorded[s] == replayed[s] for s in common),
                          only_recorded=tuple(sorted(set(recorded) - set(replayed))),
                          only_replayed=tuple(sorted(set(replayed) - set(recorded))))


# ----------------------------------------------------------------------------------------- the run


def run_replay(source: Path | str, out: Path, domain_id: int, topics: Sequence[str] = REPLAYABLE,
               overrides: Sequence[str] | Mapping[str, object] = (), lookahead: int = 1) -> tuple[Path, OdomComparison]:
    """Replay ``topics`` of a recorded graph run (run dir or bag dir) into a fresh estimator, recorded to
    ``out``/bag; return (new bag dir, recorded vs re-estimated odom).

    Everything that can be checked without processes (topics, overrides, the publication plan) is
    checked first: ReplayError before any node starts.
    """
    if not 1 <= lookahead <= MAX_LOOKAHEAD:
        raise ReplayError(f"lookahead {lookahead}: allowed 1..{MAX_LOOKAHEAD} (the estimator accepts samples at "
                          "most one step ahead)")
    relative = replay_topics(topics)
    bag_dir = find_recording(source)
    if bag_dir.suffix in (".npz", ".zip"):
        raise ReplayError(f"{source}: a core run's {bag_dir.name} has no messages to replay; replay a graph "
                          "run's bag")
    recorded, namespace = recorded_config(bag_dir)
    config = replay_config(recorded, relative, overrides, f"replay of {bag_dir}")
    plan_replay(bag_dir, relative, dt=config.settings.dt, control_period=config.controller.period_steps,
                schedule=flight_schedule(config.sensors, config.plant, config.settings.dt), namespace=namespace)
    new_bag = run_graph(
        config, out, domain_id, roles=(Role.ESTIMATOR, Role.RECORDER, Role.REPLAY), namespace=namespace,
        node_parameters={Role.REPLAY: [f"source_bag:={Path(bag_dir).resolve()}", f"topics:={_ros_list(relative)}",
                                       f"lookahead:={int(lookahead)}"]})
    return new_bag, compare_odometry(bag_dir, new_bag)


def _ros_list(items: Sequence[str]) -> str:
    return "[" + ", ".join(f"'{item}'" for item in items) + "]"
