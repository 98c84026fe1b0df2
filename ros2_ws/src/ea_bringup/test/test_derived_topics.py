"""The derived topics (ea_bringup.derived_topics) from the graph's own payloads, decoded by rosbags and rclpy.

A synthetic flight feeds :meth:`DerivedTopics.derive` exactly what the recorder and the bridge receive: the
payloads the nodes publish (the graph's layouts of ea_ros.protocol, ``encode_controller_diagnostics``), in the
graph's order (the reference 64 control periods ahead of the clock, the truth every physics step, odometry and
diagnostics at control instants, and within a step sometimes the estimate before the truth).  Every output is
decoded by rosbags (and Float64MultiArray by rclpy too) and compared with the inputs through the ROS field
names of the graph's layouts, not through the deriver's own slices.

A bag's derived topics (``BagDerivation.write``, in bulk) are compared with the per-message path they replace
(``_write_sequential``: ``derive`` per collected message, ``BagWriter.write`` per derived one): the same (topic, log
time, publish time, payload) sequence and deriver state, for the graph's interleaving, for clock log times (real
time), for streams the bulk rule refuses (late estimates, repeated stamps, bad payloads), and a core flight's bag
byte for byte.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from ea_bag.codec import encode_diagnostics
from ea_bag.write import TopicBatch
from ea_bringup import derived_topics
from ea_bringup.derived_topics import (
    DERIVED,
    EA_DIAGNOSTICS,
    EA_DIAGNOSTICS_FIELDS,
    FLIGHT_ERRORS,
    FLIGHT_ERRORS_FIELDS,
    FLOAT64_ARRAY_TYPE,
    RECORDED,
    REFERENCE_PATH,
    TF,
    TF_STATIC,
    DerivedTopics,
    Float64ArrayLayout,
    ea_diagnostics_from_payload,
)
from ea_controller.diagnostics import (
    D_DELTA_NORM,
    D_DET_CORRELATION,
    D_EA,
    D_EA_CHANGE,
    D_GAIN_SCALE,
    D_RHO_VV_MEAN,
    D_RHO_WW_MAX,
    D_SATURATED,
    D_THRUST_CAPPED,
    DIAGNOSTIC_KEYS,
    DIAGNOSTICS_SIZE,
    encode_controller_diagnostics,
)
from ea_ros import frames
from ea_ros.frames import PATH_TYPE, TF_TYPE
from ea_ros.protocol import layouts
from ea_ros.topics import BY_NAME
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Float64MultiArray

STORE = get_typestore(Stores.ROS2_JAZZY)
MS = 1_000_000
PERIOD, LOOKAHEAD, STEPS = 2, 5, 40  # control period [physics steps], reference lead [periods], flight [steps]
ODOM_POSE = ("pose.pose.position.x", "pose.pose.position.y", "pose.pose.position.z", "pose.pose.orientation.x",
             "pose.pose.orientation.y", "pose.pose.orientation.z", "pose.pose.orientation.w")
REFERENCE_POSE = tuple(f"points[0].transforms[0].{f}" for f in ("translation.x", "translation.y", "translation.z",
                                                                  "rotation.x", "rotation.y", "rotation.z",
                                                                  "rotation.w"))


def _pose(layout_name: str, vector: np.ndarray) -> list[float]:
    """The pose fields of a graph vector, found by their ROS field names in the graph's layout."""
    layout = layouts()[layout_name]
    names = REFERENCE_POSE if layout_name == "reference" else ODOM_POSE
    return [float(vector[layout.index(name)]) for name in names]


Messages = list[tuple[str, int, bytes]]


def _flight(rng: np.random.Generator, steps: int = STEPS,
            diagnostics: np.ndarray | None = None) -> tuple[Messages, dict[str, dict[int, np.ndarray]]]:
    """(messages in graph order as (topic, stamp, payload), the vectors by topic and stamp); ``diagnostics``: the
    controller's vectors to cycle through (default: uniform in [0, 1))."""
    wire = layouts()
    vectors: dict[str, dict[int, np.ndarray]] = {"odom": {}, "sim/ground_truth": {}, "reference": {},
                                                 "controller/diagnostics": {}}
    messages: list[tuple[str, int, bytes]] = []

    def send(topic: str, stamp: int, vector: np.ndarray) -> None:
        vectors[topic][stamp] = vector
        payload = (encode_controller_diagnostics(stamp, vector) if topic == "controller/diagnostics"
                   else wire[topic].encode(stamp, vector))
        messages.append((topic, stamp, payload))

    for k in range(steps):
        for j in (range(0, LOOKAHEAD * PERIOD + 1, PERIOD) if k == 0 else
                  [k + LOOKAHEAD * PERIOD] if k % PERIOD == 0 else []):
            send("reference", j * MS, rng.normal(size=19))  # reference(t_j) goes out ahead of the clock
        truth, odom = rng.normal(size=85), rng.normal(size=85)
        control = k % PERIOD == 0
        if control and k % 3 == 0:  # the estimate's reader may see it before the truth's
            send("odom", k * MS, odom)
        send("sim/ground_truth", k * MS, truth)
        if control and k % 3 != 0:
            send("odom", k * MS, odom)
        if control:
            send("controller/diagnostics", k * MS, rng.uniform(0, 1, DIAGNOSTICS_SIZE) if diagnostics is None
                 else diagnostics[(k // PERIOD) % len(diagnostics)])
    return messages, vectors


def _tf(payload: bytes) -> list[tuple[str, str, int, list[float]]]:
    msg = STORE.deserialize_cdr(payload, TF_TYPE)
    return [(t.header.frame_id, t.child_frame_id, t.header.stamp.sec * 10**9 + t.header.stamp.nanosec,
             [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z,
              t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w])
            for t in msg.transforms]


def _array(payload: bytes) -> tuple[str, list[float]]:
    """(dim[0].label, data) by rosbags; rclpy must read the same."""
    msg = STORE.deserialize_cdr(payload, FLOAT64_ARRAY_TYPE)
    ros = deserialize_message(payload, Float64MultiArray)
    assert len(msg.layout.dim) == len(ros.layout.dim) == 1
    dim = msg.layout.dim[0]
    assert (dim.size, dim.stride, msg.layout.data_offset) == (len(msg.data), len(msg.data), 0)
    assert ros.layout.dim[0].label == dim.label
    np.testing.assert_array_equal(np.array(ros.data), msg.data)
    return dim.label, list(msg.data)


def test_table_of_derived_topics() -> None:
    names = [t.name for t in DERIVED]
    assert names == [TF, TF_STATIC, EA_DIAGNOSTICS, FLIGHT_ERRORS, REFERENCE_PATH]
    assert not set(names) & set(BY_NAME)  # never a graph topic's name
    assert set(RECORDED) <= set(names) and REFERENCE_PATH not in RECORDED
    for topic in DERIVED:
        for source in topic.sources:
            assert source in BY_NAME, source
    assert [t.latched for t in DERIVED] == [False, True, False, False, False]
    assert DerivedTopics.sources([TF, EA_DIAGNOSTICS]) == ("odom", "sim/ground_truth", "reference",
                                                           "controller/diagnostics")
    with pytest.raises(ValueError, match=r"\['nope'\] unknown"):
        DerivedTopics(["tf", "nope"])
    with pytest.raises(ValueError, match="path_max_poses=0"):
        DerivedTopics(path_max_poses=0)


def test_a_flight_derives_tf_static_tf_and_errors_under_its_namespace() -> None:
    messages, vectors = _flight(np.random.default_rng(1))
    deriver = DerivedTopics(RECORDED, "/uav1")
    out = [(topic, stamp, name, payload) for topic, stamp, data in messages
           for name, payload in deriver.derive(f"/uav1/{topic}", stamp, data)]
    names = [name for _, _, name, _ in out]
    assert names[0] == "/uav1/tf_static" and names.count("/uav1/tf_static") == 1
    assert set(names) == {"/uav1/tf_static", "/uav1/tf", "/uav1/flight/errors", "/uav1/controller/ea_diagnostics"}

    links: set[tuple[str, str]] = set()
    expected_link = {"odom": ("odom", "base_link"), "sim/ground_truth": ("world", "base_link_truth"),
                     "reference": ("world", "reference")}
    for topic, stamp, name, payload in out:
        if name == "/uav1/tf_static":
            assert _tf(payload) == [("world", "odom", 0, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])]
            links.add(("world", "odom"))
        elif name == "/uav1/tf":
            [(parent, child, tf_stamp, pose)] = _tf(payload)
            assert (parent, child) == expected_link[topic] and tf_stamp == stamp
            assert pose == _pose(topic, vectors[topic][stamp])
            links.add((parent, child))
    tf_count = sum(name == "/uav1/tf" for name in names)
    assert tf_count == sum(topic in expected_link for topic, _, _ in messages)
    parents = dict((child, parent) for parent, child in links)  # every frame of /tf resolves to world
    for frame in parents:
        chain = [frame]
        while chain[-1] in parents:
            chain.append(parents[chain[-1]])
        assert chain[-1] == "world", chain

    errors = [(stamp, payload) for _, stamp, name, payload in out if name == "/uav1/flight/errors"]
    complete = sorted(set(vectors["odom"]) & set(vectors["reference"]) & set(vectors["sim/ground_truth"]))
    assert [stamp for stamp, _ in errors] == complete == sorted(vectors["odom"])  # each control instant, once
    assert len(errors) == STEPS // PERIOD
    for stamp, payload in errors:
        label, data = _array(payload)
        assert label == ",".join(FLIGHT_ERRORS_FIELDS)
        reference = np.array(_pose("reference", vectors["reference"][stamp])[:3])
        truth = np.array(_pose("sim/ground_truth", vectors["sim/ground_truth"][stamp])[:3])
        estimate = np.array(_pose("odom", vectors["odom"][stamp])[:3])
        row = dict(zip(FLIGHT_ERRORS_FIELDS, data, strict=True))
        assert [row["tracking_x"], row["tracking_y"], row["tracking_z"]] == (reference - truth).tolist()
        assert [row["estimation_x"], row["estimation_y"], row["estimation_z"]] == (estimate - truth).tolist()
        assert row["tracking_norm"] == pytest.approx(math.dist(reference, truth), rel=1e-15)
        assert row["estimation_norm"] == pytest.approx(math.dist(estimate, truth), rel=1e-15)

    # a second deriver asked for /tf only; names of other graphs and topics give nothing
    only_tf = DerivedTopics([TF])
    topic, stamp, data = next(m for m in messages if m[0] == "odom")
    assert [name for name, _ in only_tf.derive(topic, stamp, data)] == ["/tf"]
    assert [name for name, _ in only_tf.derive("/odom", stamp, data)] == ["/tf"]
    assert only_tf.derive("/uav2/odom", stamp, data) == []
    assert only_tf.derive("imu", stamp, data) == []
    assert DerivedTopics(RECORDED).derive(topic, stamp, data, outputs=[EA_DIAGNOSTICS]) == []


def test_ea_diagnostics_are_the_controller_diagnostics_as_numbers() -> None:
    rng = np.random.default_rng(2)
    by_field = {"det_corr": D_DET_CORRELATION, "delta_norm": D_DELTA_NORM, "rho_vv_mean": D_RHO_VV_MEAN,
                "rho_ww_max": D_RHO_WW_MAX, "ea_change_thrust": D_EA_CHANGE, "ea_change_tau_z": D_EA_CHANGE + 3,
                "gain_scale": D_GAIN_SCALE}
    flags = {"ea": D_EA, "saturated": D_SATURATED, "thrust_capped": D_THRUST_CAPPED}
    assert EA_DIAGNOSTICS_FIELDS[:4] == ("det_corr", "delta_norm", "ea", "saturated")
    assert EA_DIAGNOSTICS_FIELDS[-2:] == ("gain_scale", "one_minus_det_corr")
    assert len(EA_DIAGNOSTICS_FIELDS) == DIAGNOSTICS_SIZE + 1 == len(set(EA_DIAGNOSTICS_FIELDS))
    deriver = DerivedTopics([EA_DIAGNOSTICS])
    for trial in range(6):
        vector = rng.uniform(-2, 2, DIAGNOSTICS_SIZE)
        vector[[D_EA, D_SATURATED, D_THRUST_CAPPED]] = (trial % 2, 1 - trial % 2, trial % 3 == 0)
        if trial == 5:
            vector[D_DET_CORRELATION] = np.nan  # no valid covariance: NaN on the wire, NaN here
        payload = encode_controller_diagnostics(123 * MS + trial, vector)
        stamp, derived = ea_diagnostics_from_payload(payload)
        assert stamp == 123 * MS + trial
        [(name, same)] = deriver.derive("controller/diagnostics", stamp, payload)
        assert (name, same) == ("/controller/ea_diagnostics", derived)
        label, data = _array(derived)
        assert label.split(",") == list(EA_DIAGNOSTICS_FIELDS)
        row = dict(zip(EA_DIAGNOSTICS_FIELDS, data, strict=True))
        for field, index in by_field.items():
            np.testing.assert_equal(row[field], vector[index], err_msg=field)
        for field, index in flags.items():
            assert row[field] == float(vector[index] > 0.5), field
        np.testing.assert_equal(row["one_minus_det_corr"], 1.0 - vector[D_DET_CORRELATION])


def test_reference_path_keeps_a_pose_per_spacing_and_is_resent_per_period() -> None:
    wire = layouts()["reference"]
    deriver = DerivedTopics([REFERENCE_PATH], path_spacing_ns=3 * MS, path_period_ns=4 * MS, path_max_poses=3)
    setpoints = {k * MS: np.random.default_rng(k).normal(size=19) for k in range(12)}
    sent = []
    for stamp, setpoint in setpoints.items():
        for name, payload in deriver.derive("reference", stamp, wire.encode(stamp, setpoint)):
            assert name == "/reference/path"
            sent.append((stamp, STORE.deserialize_cdr(payload, PATH_TYPE)))
    assert [stamp for stamp, _ in sent] == [0, 4 * MS, 8 * MS]  # every 4 ms of log time
    kept = {0: [0], 4 * MS: [0, 3], 8 * MS: [0, 3, 6]}  # one pose per 3 ms, the newest 3 at most
    for stamp, path in sent:
        assert path.header.frame_id == "world"
        assert [p.header.stamp.nanosec // MS for p in path.poses] == kept[stamp]
        for pose in path.poses:
            p, q = pose.pose.position, pose.pose.orientation
            assert [p.x, p.y, p.z, q.x, q.y, q.z, q.w] == _pose("reference", setpoints[pose.header.stamp.nanosec])
    resent = []
    for stamp in (12 * MS, 16 * MS):  # beyond path_max_poses the oldest go
        [(_, payload)] = deriver.derive("reference", stamp, wire.encode(stamp, setpoints[0]))
        resent.append([p.header.stamp.nanosec // MS for p in STORE.deserialize_cdr(payload, PATH_TYPE).poses])
    assert resent == [[6, 9, 12], [9, 12, 16]]


@pytest.mark.parametrize("fields", [("a",), ("ab", "c"), ("abc",), ("abcd", "e", "f"), ("x",) * 9])
def test_float64_array_layout_round_trips_through_rclpy(fields: tuple[str, ...]) -> None:
    layout = Float64ArrayLayout([f"{f}{i}" for i, f in enumerate(fields)])  # label lengths: every alignment
    values = np.random.default_rng(len(fields)).normal(size=len(fields))
    payload = layout.encode(values)
    assert len(payload) == layout.nbytes
    assert bytes(STORE.serialize_cdr(STORE.deserialize_cdr(payload, FLOAT64_ARRAY_TYPE), FLOAT64_ARRAY_TYPE)) == payload
    label, data = _array(payload)
    assert label == ",".join(f"{f}{i}" for i, f in enumerate(fields))
    assert data == values.tolist()
    with pytest.raises(ValueError, match=rf"shape \({len(fields)},\) expected"):
        layout.encode(np.zeros(len(fields) + 1))
    with pytest.raises(ValueError, match="without ','"):
        Float64ArrayLayout(["a,b"])
    with pytest.raises(ValueError, match="at least one"):
        Float64ArrayLayout([])


def test_derived_topics_module_is_ros_free() -> None:
    probe = ("import sys, ea_bringup.derived_topics\n"
             "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'builtin_interfaces') "
             "or m.split('.')[0].endswith('_msgs')))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


# --------------------------------------------------------------------------------------------------
# BagDerivation.write: the bulk path against the per-message one (its oracle, _write_sequential)
# --------------------------------------------------------------------------------------------------

WALL_CLOCK = 1_700_000_000_000_000_000  # publish times: a wall clock, unlike the log times


class _Recorder:
    """A stand-in BagWriter: the (topic, log time, publish time, payload) sequence that a bag would hold, in file
    order (``write_batch`` as BagWriter orders it: stably by log time over the batches in order)."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, int, int, bytes]] = []
        self.batch_calls = 0

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int) -> None:
        self.messages.append((topic, log_time, publish_time, bytes(data)))

    def write_batch(self, batches: list) -> None:
        self.batch_calls += 1
        items = [(int(b.log_times[i]), (b.topic, int(b.log_times[i]), int(b.publish_times[i]), bytes(b.payloads[i])))
                 for b in batches for i in range(len(b))]
        order = np.argsort(np.array([t for t, _ in items], dtype=np.int64), kind="stable")
        self.messages += [items[i][1] for i in order]


def _derivations(messages: list[tuple[str, int, int, bytes]], namespace: str = "") -> tuple:
    """Two BagDerivations that collected ``messages`` ((resolved topic, log time, publish time, payload)) one by one,
    as the graph's recorder does."""
    pair = (derived_topics.BagDerivation(namespace), derived_topics.BagDerivation(namespace))
    for derivation in pair:
        for topic, log_time, publish_time, payload in messages:
            derivation.collect(topic, log_time, publish_time, payload)
    return pair


def _both_ways(messages: list[tuple[str, int, int, bytes]], namespace: str = "") -> tuple[_Recorder, _Recorder, tuple]:
    """(the bulk write's recorder, the per-message write's recorder, the two derivations afterwards)."""
    bulk, oracle = _derivations(messages, namespace)
    bulk_out, oracle_out = _Recorder(), _Recorder()
    count = bulk.write(bulk_out)
    assert derived_topics._write_sequential(oracle.derived, oracle.collected(), oracle_out) == count
    assert count == len(bulk_out.messages)
    return bulk_out, oracle_out, (bulk, oracle)


def _same_state(a: DerivedTopics, b: DerivedTopics) -> None:
    """Both derivers would go on alike: /tf_static sent or not, the same pending errors entries in the same order."""
    assert a._static_sent == b._static_sent
    for mine, theirs in zip(a._positions, b._positions, strict=True):
        assert list(mine) == list(theirs)
        for stamp in mine:
            np.testing.assert_array_equal(mine[stamp], theirs[stamp])


def _graph_order(messages: list[tuple[str, int, bytes]], namespace: str = "") -> list[tuple[str, int, int, bytes]]:
    """The lockstep recorder's collection: arrival order, log time = the stamp, publish time = its wall clock."""
    prefix = f"{namespace}/" if namespace else "/"
    return [(prefix + topic, stamp, WALL_CLOCK + 7 * i, payload) for i, (topic, stamp, payload) in enumerate(messages)]


def _special_diagnostics(rng: np.random.Generator, count: int) -> np.ndarray:
    """Controller diagnostics vectors with what repr writes in every form: NaN, ±inf, ±0, subnormals, huge and tiny
    magnitudes (exponent forms), integers, both modes and every flag."""
    vectors = rng.normal(size=(count, DIAGNOSTICS_SIZE)) * 10.0 ** rng.integers(-30, 30, (count, DIAGNOSTICS_SIZE))
    specials = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324, 1.7976931348623157e308, 1e16, 1e-5, 0.1, 3.0])
    picks = rng.random((count, DIAGNOSTICS_SIZE)) < 0.2
    vectors[picks] = rng.choice(specials, int(picks.sum()))
    vectors[:, [D_EA, D_SATURATED, D_THRUST_CAPPED]] = rng.integers(0, 2, (count, 3))
    return vectors


def test_bulk_write_is_the_per_message_write_in_graph_order() -> None:
    """The graph recorder's interleaving (reference ahead, the estimate sometimes before the truth), long enough for
    the truth's pending stamps to pass _PENDING_MAX, with every form of diagnostics value: the same messages, times,
    order, and end state."""
    rng = np.random.default_rng(11)
    messages, _ = _flight(rng, 1500, _special_diagnostics(rng, 400))
    bulk, oracle, (a, b) = _both_ways(_graph_order(messages, "/uav1"), "/uav1")
    assert bulk.batch_calls == 1 and not oracle.batch_calls  # the bulk path ran (no fall-back)
    assert bulk.messages == oracle.messages
    names = [m[0] for m in bulk.messages]
    assert names[0] == "/uav1/tf_static" and names.count("/uav1/flight/errors") == 1500 // PERIOD
    assert len(b.derived._positions[1]) == derived_topics._PENDING_MAX  # truth stamps without an estimate: evicted
    _same_state(a.derived, b.derived)


def test_bulk_write_is_the_per_message_write_with_clock_log_times() -> None:
    """Real-time logging: log time = the clock, shared by many messages (ties in collection order), the reference
    published 64 periods ahead, estimates a step late, duplicated log times across sources, and a second write
    with what the first left pending."""
    rng = np.random.default_rng(12)
    wire = layouts()
    period, lead = 4, 64
    messages: list[tuple[str, int, int, bytes]] = []
    diagnostics = _special_diagnostics(rng, 64)
    for k in range(2000):
        clock = (k // 3) * 3 * MS  # the recorder's clock moves in steps of 3 ms
        if k % period == 0:
            j = k + lead * period
            setpoint = wire["reference"].encode(j * MS, rng.normal(size=19))
            messages.append(("/reference", clock, WALL_CLOCK + k, setpoint))
        messages.append(("/sim/ground_truth", clock, WALL_CLOCK + k, wire["sim/ground_truth"].encode(
            k * MS, rng.normal(size=85))))
        if k % period == 1:  # the estimate of the previous control instant
            stamp = (k - 1) * MS
            messages.append(("/odom", clock, WALL_CLOCK + k, wire["odom"].encode(stamp, rng.normal(size=85))))
            messages.append(("/controller/diagnostics", clock, WALL_CLOCK + k, encode_controller_diagnostics(
                stamp, diagnostics[k % len(diagnostics)])))
    first, second = messages[:3001], messages[3001:]
    bulk, oracle = derived_topics.BagDerivation(), derived_topics.BagDerivation()
    outputs = (_Recorder(), _Recorder())
    for part in (first, second):
        for derivation in (bulk, oracle):
            for message in part:
                derivation.collect(*message)
        bulk.write(outputs[0])
        derived_topics._write_sequential(oracle.derived, oracle.collected(), outputs[1])
        oracle._collected = []
        assert outputs[0].messages == outputs[1].messages
        _same_state(bulk.derived, oracle.derived)
    assert outputs[0].batch_calls == 1  # the second write had entries pending: the per-message path took it
    assert sum(m[0] == "/flight/errors" for m in outputs[0].messages) > 400


@pytest.mark.parametrize("delay", [300, 512, 513, 600])
def test_bulk_write_falls_back_where_eviction_or_repeats_matter(delay: int) -> None:
    """Streams the bulk rule does not cover go the per-message way, with its result.  Estimates ``delay`` steps after
    their truth and reference: up to 512 (_PENDING_MAX) the truth and the reference wait and are matched, the bulk
    rule holds; from 513 on they are evicted first (no errors message), and the bulk path refuses the stream.  And
    a repeated stamp."""
    wire = layouts()
    rng = np.random.default_rng(13)
    late: list[tuple[str, int, int, bytes]] = []
    for k in range(700):
        late.append(("/sim/ground_truth", k * MS, k, wire["sim/ground_truth"].encode(k * MS, rng.normal(size=85))))
        late.append(("/reference", k * MS, k, wire["reference"].encode(k * MS, rng.normal(size=19))))
        if k >= delay:
            late.append(("/odom", k * MS, k, wire["odom"].encode((k - delay) * MS, rng.normal(size=85))))
    bulk, oracle, (a, b) = _both_ways(late)
    assert bulk.messages == oracle.messages
    assert bulk.batch_calls == (delay <= derived_topics._PENDING_MAX)
    errors = sum(m[0] == "/flight/errors" for m in bulk.messages)
    assert errors == (700 - delay if delay <= derived_topics._PENDING_MAX else 0)
    _same_state(a.derived, b.derived)

    repeated = [*late[:30], late[4], *late[30:]]  # the truth of stamp 2 once more
    bulk, oracle, _ = _both_ways(repeated)
    assert bulk.batch_calls == 0 and bulk.messages == oracle.messages


def _controller_payload(stamp: int, vector: np.ndarray, **texts: str) -> bytes:
    """controller/diagnostics laid out as the controller does, some values replaced by ``texts`` (by key)."""
    keys = [key for key, _ in DIAGNOSTIC_KEYS]
    keys.insert(2, "mode")
    values = {key: repr(float(vector[index])) for key, index in DIAGNOSTIC_KEYS}
    values.update(mode="baseline", saturated="false", thrust_capped="true")
    values.update(texts)
    pairs = [(key, values[key]) for key in (*keys, "saturated", "thrust_capped")]
    return encode_diagnostics(stamp, "controller", values["mode"], "ea_controller", 0, pairs)


def test_bulk_write_raises_where_the_per_message_write_raises() -> None:
    """A payload the per-message path refuses: the bulk path derives nothing itself, the per-message path writes up
    to it and raises there."""
    messages, _ = _flight(np.random.default_rng(14), 60)
    collected = _graph_order(messages)
    bad = next(i for i, m in enumerate(collected) if m[0] == "/odom" and i > 40)
    for broken in (collected[bad][3][:-9], collected[bad][3].replace(b"base_link", b"base_lonk")):
        stream = [*collected[:bad], (*collected[bad][:3], broken), *collected[bad + 1:]]
        bulk, oracle = _derivations(stream)
        outputs = (_Recorder(), _Recorder())
        with pytest.raises(ValueError, match="nav_msgs/msg/Odometry payload") as bulk_error:
            bulk.write(outputs[0])
        with pytest.raises(ValueError, match="nav_msgs/msg/Odometry payload") as oracle_error:
            derived_topics._write_sequential(oracle.derived, oracle.collected(), outputs[1])
        assert str(bulk_error.value) == str(oracle_error.value)
        assert outputs[0].messages == outputs[1].messages and outputs[0].messages
    diagnostics = [i for i, m in enumerate(collected) if m[0] == "/controller/diagnostics"]
    stream = list(collected)
    for k, text in ((diagnostics[3], {"saturated": "yes"}), (diagnostics[5], {"rho_vv_max": "１２"})):
        stream[k] = (*collected[k][:3], _controller_payload(collected[k][1], np.full(DIAGNOSTICS_SIZE, 0.25), **text))
    bulk, oracle, _ = _both_ways(stream)  # a flag neither true nor false, full-width digits: decoded one by one
    assert bulk.batch_calls == 1 and bulk.messages == oracle.messages
    stream[diagnostics[7]] = (*collected[diagnostics[7]][:3], _controller_payload(0, np.zeros(DIAGNOSTICS_SIZE),
                                                                                   det_corr="abc"))
    bulk, oracle = _derivations(stream)
    outputs = (_Recorder(), _Recorder())
    with pytest.raises(ValueError, match="could not convert string to float: 'abc'"):
        bulk.write(outputs[0])
    with pytest.raises(ValueError, match="could not convert string to float: 'abc'"):
        derived_topics._write_sequential(oracle.derived, oracle.collected(), outputs[1])
    assert outputs[0].messages == outputs[1].messages and outputs[0].messages


def test_bulk_ea_diagnostics_are_the_per_message_ones() -> None:
    """controller/ea_diagnostics of controller/diagnostics payloads in bulk, bit for bit, for the controller's layout
    (every form of float) and for other layouts and values, decoded one by one; a value no float raises."""
    rng = np.random.default_rng(15)
    payloads = [encode_controller_diagnostics(k * MS, vector) for k, vector in
                enumerate(_special_diagnostics(rng, 3000))]
    pairs = [("det_corr", "0.5"), ("delta_norm", "1.25"), ("mode", "ea"), ("saturated", "true")]
    others = [  # other layouts (the per-message decoder reads any keys) and values float() reads its own way
        encode_diagnostics(5, "controller", "ea", "ea_controller", 0, pairs),
        encode_diagnostics(5, "controller", "ea", "ea_controller", 0, pairs[::-1]),
        encode_diagnostics(5, "controller", "ea", "ea_controller", 0, [*pairs, ("det_corr", "0.75")]),
        encode_diagnostics(5, "", "", "", 1, [], frame_id="world"),
        _controller_payload(6, rng.normal(size=DIAGNOSTICS_SIZE), mode="ea", saturated="True"),
        _controller_payload(6, rng.normal(size=DIAGNOSTICS_SIZE), mode="EA", thrust_capped="false"),
    ]
    for text in (" 1.5", "1.5 ", "\t2", "1_0.5", "+2", ".5", "5.", "1E5", "infinity", "-NaN", "１２",
                 "1" * 40, "1" * 31):
        others.append(_controller_payload(9, rng.normal(size=DIAGNOSTICS_SIZE), rho_vv_max=text))
    mixed = [*payloads[:1000], *others, *payloads[1000:]]
    table = derived_topics._ea_diagnostics_many(mixed)
    assert [bytes(row) for row in table] == [ea_diagnostics_from_payload(p)[1] for p in mixed]
    fits, _ = derived_topics._diagnostics_vectors(mixed)
    assert fits[:1000].all() and fits[-2000:].all() and fits[1000:1000 + len(others)].tolist() == [
        False] * 6 + [False] * 3 + [True] * 7 + [False, False, True]  # what goes one by one
    for text in ("abc", "", "1.5.5", "0x1p3", "\u00e9", "1.5\x1c"):
        broken = _controller_payload(9, np.zeros(DIAGNOSTICS_SIZE), gain_scale=text)
        with pytest.raises(ValueError):
            ea_diagnostics_from_payload(broken)
        with pytest.raises(ValueError):
            derived_topics._ea_diagnostics_many([*payloads[:5], broken])


def test_bulk_encoders_are_the_per_message_encoders() -> None:
    rng = np.random.default_rng(16)
    stamps = rng.integers(-(2**31) * 10**9, 2**31 * 10**9 - 1, 300)
    odometry, setpoints = rng.normal(size=(300, 85)), rng.normal(size=(300, 19))
    odometry[0, :7] = np.nan
    for many, one, vectors in ((frames.tf_from_odometry_many, frames.tf_from_odometry, odometry),
                               (frames.tf_from_ground_truth_many, frames.tf_from_ground_truth, odometry),
                               (frames.tf_from_setpoint_many, frames.tf_from_setpoint, setpoints)):
        table = many(stamps, vectors)
        assert [bytes(row) for row in table] == [one(int(t), v) for t, v in zip(stamps, vectors, strict=True)]
    three = frames.transform_layout(("a", "bc"), ("def", "g"), ("world", "xyzzy"))
    poses = rng.normal(size=(300, 3, 7))
    assert [bytes(r) for r in three.encode_many(stamps, poses)] == [three.encode(int(t), p) for t, p in
                                                                     zip(stamps, poses, strict=True)]
    with pytest.raises(ValueError, match="int32 range"):
        frames.tf_from_odometry_many(np.array([2**31 * 10**9]), odometry[:1])
    with pytest.raises(ValueError, match="poses of shape"):
        three.encode_many(stamps, poses[:, :2])
    for fields in (("a",), ("ab", "c"), ("abc",), ("abcd", "e", "f")):
        layout = Float64ArrayLayout([f"{f}{i}" for i, f in enumerate(fields)])
        values = rng.normal(size=(50, len(fields)))
        assert [bytes(r) for r in layout.encode_many(values)] == [layout.encode(v) for v in values]


def test_write_batches_keep_the_sequence_order() -> None:
    """Batches of one kind each that BagWriter.write_batch (stable by log time, ties in batch order) writes in the
    sequence's order, for sequences with many ties."""
    rng = np.random.default_rng(17)
    for _ in range(50):
        log_times = np.sort(rng.integers(0, 8, 200))
        kinds = rng.integers(0, 4, 200)
        batches = derived_topics._write_batches(kinds, log_times)
        assert all(np.unique(kinds[index]).size == 1 for index in batches)
        concatenated = np.concatenate(batches)
        written = concatenated[np.argsort(log_times[concatenated], kind="stable")]
        np.testing.assert_array_equal(written, np.arange(200))


def test_collect_batch_keeps_what_collect_keeps() -> None:
    """collect_batch keeps copies of a batch's arrays (its caller reuses them): the messages collect() would keep."""
    wire = layouts()
    stamps = np.arange(5, dtype=np.int64) * MS
    truth = wire["sim/ground_truth"].encode_many(stamps, np.random.default_rng(18).normal(size=(5, 85)))
    diagnostics = [encode_controller_diagnostics(int(t), np.zeros(DIAGNOSTICS_SIZE)) for t in stamps]
    batches = [TopicBatch("/sim/ground_truth", stamps, truth), TopicBatch("/imu", stamps, truth),
               TopicBatch("/controller/diagnostics", stamps, diagnostics, stamps + 3)]
    one_by_one, batched = derived_topics.BagDerivation(), derived_topics.BagDerivation()
    one_by_one.collect("/odom", 7, 8, b"x")
    batched.collect("/odom", 7, 8, b"x")
    for batch in batches:
        publish = batch.log_times if batch.publish_times is None else batch.publish_times
        for i in range(len(batch)):
            one_by_one.collect(batch.topic, int(batch.log_times[i]), int(publish[i]), bytes(batch.payloads[i]))
    batched.collect_batch(batches)
    truth[:] = 0
    stamps[:] = -1
    assert batched.collected() == one_by_one.collected()


@pytest.fixture(scope="module")
def core_flight() -> object:
    """A 2 s EA core flight (its record): control every second step, odometry every step, a delayed position fix."""
    from ea_bringup.flight import fly
    from ea_flight.flight_config import flight_config

    config = flight_config("paper_text", {"controller.mode": "ea", "controller.period_steps": 2,
                                          "estimator.period_steps": 1,
                                          "sim.faults": "sensor_delay:0.1-0.3:0.02:position"})
    result = fly(config, 2.0, "core")
    assert result.record is not None
    return result


def test_core_bag_is_the_per_message_bag_byte_for_byte(core_flight: object, tmp_path: object,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """A core flight's bag (record_to_bag: the sources collected by collect_batch) written with the bulk path and
    with the per-message one: the same MCAP file, byte for byte; and its messages, collected one by one in file
    order as the graph's recorder collects them, give the same derived messages again."""
    from pathlib import Path

    from ea_bringup import flight
    from mcap.reader import make_reader

    bags = {}
    oracle = derived_topics.BagDerivation.write
    fallbacks = []
    sequential_write = derived_topics._write_sequential
    monkeypatch.setattr(derived_topics, "_write_sequential",
                        lambda *args: fallbacks.append(1) or sequential_write(*args))
    for kind in ("bulk", "oracle"):
        if kind == "oracle":
            def sequential(self: derived_topics.BagDerivation, writer: object) -> int:
                count = derived_topics._write_sequential(self.derived, self.collected(), writer)
                self._chunks.clear()
                self._collected = []
                return count
            monkeypatch.setattr(derived_topics.BagDerivation, "write", sequential)
        bags[kind] = flight.record_to_bag(core_flight.record, Path(tmp_path) / kind / "bag", core_flight.config)
        assert len(fallbacks) == (kind == "oracle")  # the bulk path wrote the first bag itself
    monkeypatch.setattr(derived_topics.BagDerivation, "write", oracle)
    monkeypatch.setattr(derived_topics, "_write_sequential", sequential_write)
    files = {kind: next(bag.glob("*.mcap")).read_bytes() for kind, bag in bags.items()}
    with open(next(bags["bulk"].glob("*.mcap")), "rb") as stream:
        in_file = [(channel.topic, message.log_time, message.publish_time, bytes(message.data))
                   for _schema, channel, message in make_reader(stream).iter_messages(log_time_order=False)]
    with open(next(bags["oracle"].glob("*.mcap")), "rb") as stream:
        in_oracle = [(channel.topic, message.log_time, message.publish_time, bytes(message.data))
                     for _schema, channel, message in make_reader(stream).iter_messages(log_time_order=False)]
    assert in_file == in_oracle
    assert files["bulk"] == files["oracle"]
    derived = {"/" + name for name in RECORDED}
    assert {m[0] for m in in_file} >= derived
    source = [m for m in in_file if m[0] not in derived]
    bulk, sequential, _ = _both_ways(source)
    assert bulk.batch_calls == 1 and bulk.messages == sequential.messages
    assert bulk.messages == [m for m in in_file if m[0] in derived]
    diagnostics = [np.array(_array(m[3])[1]) for m in bulk.messages if m[0] == "/controller/ea_diagnostics"]
    assert len(diagnostics) == 1000 and np.any(np.array(diagnostics)[:, D_DELTA_NORM] > 0)  # EA acts
    assert all(row[D_EA] == 1.0 for row in diagnostics)
