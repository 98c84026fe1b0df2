"""Topics derived from the graph's payloads for outside tools: /tf, /tf_static, numeric EA diagnostics, errors, a path.

ROS-free (plain struct/numpy CDR, no message objects, no rclpy), so both the Foxglove bridge
(ea_bringup.foxglove_node, live) and the recorder (into every bag) can compute them from the CDR bytes they
already hold, off the lockstep path.  Names are relative (``tf``; a namespace ``/uav1`` gives ``/uav1/tf``,
as multi-robot ROS 2 setups remap /tf), resolved like the graph's topics:

============================== ============================= ========================================================
topic                          type                          content (computed from)
============================== ============================= ========================================================
``tf``                         tf2_msgs/msg/TFMessage        one transform per source message, stamped with its stamp:
                                                             odom → base_link (``odom``), world → base_link_truth
                                                             (``sim/ground_truth``), world → reference (``reference``);
                                                             the frame tree of ea_ros.frames (REP-105)
``tf_static``                  tf2_msgs/msg/TFMessage        world → odom, identity, stamp 0 (latched: once per bag;
                                                             the bridge re-sends it to each client that subscribes)
``controller/ea_diagnostics``  std_msgs/msg/Float64MultiArray the controller's diagnostics vector (ea_controller.
                                                             diagnostics D_* order) + 1 − det Σ̄; field order in
                                                             layout.dim[0].label (:data:`EA_DIAGNOSTICS_FIELDS`)
                                                             (``controller/diagnostics``)
``flight/errors``              std_msgs/msg/Float64MultiArray tracking error ξ_ref − ξ and estimation error ξ̂ − ξ
                                                             (world, m) and their norms at each control instant t_k
                                                             (:data:`FLIGHT_ERRORS_FIELDS`) (``reference``,
                                                             ``sim/ground_truth``, ``odom``, matched by stamp)
``reference/path``             nav_msgs/msg/Path             the reference positions seen so far (one per
                                                             ``path_spacing_ns`` of reference time, at most
                                                             ``path_max_poses``), re-sent every ``path_period_ns``:
                                                             live only (its size grows with the flight)
============================== ============================= ========================================================

Why numeric topics: controller/diagnostics carries the EA diagnostics as DiagnosticArray strings (exact
``repr`` floats), which a plot panel cannot read; Float64MultiArray is the standard numeric array (plot
``/controller/ea_diagnostics.data[1]`` for ‖Δ(η)‖, eq:EA_act; ``.data[16]`` for 1 − det Σ̄, eq:corr).
Float64MultiArray has no header: a recorder writes it at the source message's log time, the bridge logs it at
the source's stamp.  Neither array is a replacement: controller/diagnostics stays as it is.

The recorder's entry point is :meth:`DerivedTopics.derive` ``(topic, stamp_ns, payload) -> [(topic, payload)]``::

    derived = DerivedTopics(RECORDED, namespace)
    for name in RECORDED:  # canonical=True: the payloads are canonical CDR already (and ea_bag's canonicalizer
        writer.add_topic(derived.names[name], BY_NAME[name].type_name, qos, canonical=True)  # has no tf2_msgs .msg)
    ...  # per received message, after writing it at log_time:
    for name, payload in derived.derive(topic.name, log_time, data):
        writer.write(name, payload, log_time, wall_time)

A bag's recorder (and the core backend's bag) does that at the end of the flight, for the whole flight at once:
:class:`BagDerivation` collects the source messages as they are written and :meth:`BagDerivation.write` derives
them in bulk (numpy over each source's payloads, ``BagWriter.write_batch``), with the bytes, times and order of
the per-message loop above, which stays the oracle (and the fall-back for what the bulk rule does not cover).
"""

from __future__ import annotations

import math
import operator
import struct
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
from ea_bag.codec import cdr_string, decode_diagnostics
from ea_bag.write import BagWriter, TopicBatch
from ea_controller.diagnostics import (
    D_DET_CORRELATION,
    D_EA,
    DIAGNOSTIC_KEYS,
    DIAGNOSTICS_SIZE,
    FLAG_KEYS,
    diagnostics_vector,
)
from ea_ros.frames import (
    ODOM_POSE,
    PATH_TYPE,
    SETPOINT_POSE,
    TF_TYPE,
    encode_path,
    tf_from_ground_truth,
    tf_from_ground_truth_many,
    tf_from_odometry,
    tf_from_odometry_many,
    tf_from_setpoint,
    tf_from_setpoint_many,
    tf_static_payload,
)
from ea_ros.protocol import layouts
from ea_ros.topics import CONTROLLER_DIAGNOSTICS, GROUND_TRUTH, ODOM, REFERENCE, resolve

__all__ = [
    "DERIVED",
    "EA_DIAGNOSTICS",
    "EA_DIAGNOSTICS_FIELDS",
    "EA_ONE_MINUS_DET_CORRELATION",
    "FLIGHT_ERRORS",
    "FLIGHT_ERRORS_FIELDS",
    "FLOAT64_ARRAY_TYPE",
    "RECORDED",
    "REFERENCE_PATH",
    "TF",
    "TF_STATIC",
    "BagDerivation",
    "DerivedTopic",
    "DerivedTopics",
    "Float64ArrayLayout",
    "ea_diagnostics_from_payload",
    "ea_diagnostics_values",
    "encode_ea_diagnostics",
]

FLOAT64_ARRAY_TYPE = "std_msgs/msg/Float64MultiArray"

TF = "tf"
TF_STATIC = "tf_static"
EA_DIAGNOSTICS = "controller/ea_diagnostics"
FLIGHT_ERRORS = "flight/errors"
REFERENCE_PATH = "reference/path"


@dataclass(frozen=True)
class DerivedTopic:
    """A derived topic: relative name, ROS type, the graph topics it is computed from, latched or not."""

    name: str
    type_name: str
    sources: tuple[str, ...]
    latched: bool
    meaning: str


DERIVED: tuple[DerivedTopic, ...] = (
    DerivedTopic(TF, TF_TYPE, (ODOM.name, GROUND_TRUTH.name, REFERENCE.name), False,
                 "odom -> base_link (estimate), world -> base_link_truth, world -> reference"),
    DerivedTopic(TF_STATIC, TF_TYPE, (), True, "world -> odom (identity)"),
    DerivedTopic(EA_DIAGNOSTICS, FLOAT64_ARRAY_TYPE, (CONTROLLER_DIAGNOSTICS.name,), False,
                 "the controller's diagnostics vector and 1 - det of the correlation matrix, as numbers"),
    DerivedTopic(FLIGHT_ERRORS, FLOAT64_ARRAY_TYPE, (REFERENCE.name, GROUND_TRUTH.name, ODOM.name), False,
                 "tracking error (reference - truth) and estimation error (estimate - truth), positions"),
    DerivedTopic(REFERENCE_PATH, PATH_TYPE, (REFERENCE.name,), False, "the reference positions so far"),
)
BY_NAME = {topic.name: topic for topic in DERIVED}
#: What a bag holds (reference/path grows with the flight, so it is live only).
RECORDED: tuple[str, ...] = (TF, TF_STATIC, EA_DIAGNOSTICS, FLIGHT_ERRORS)


# --------------------------------------------------------------------------------------------------
# std_msgs/msg/Float64MultiArray with one labelled dimension
# --------------------------------------------------------------------------------------------------

_ENCAPSULATION = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")


def _pad(offset: int, size: int) -> bytes:
    """Zeros aligning absolute ``offset`` to ``size`` (CDR alignment counts from the byte after the 4-byte header)."""
    return bytes(-(offset - 4) % size)


class Float64ArrayLayout:
    """CDR of a std_msgs/msg/Float64MultiArray of N labelled values: one dimension (label = the field names
    joined by ',', size = stride = N), data_offset 0, data = the N float64.  Everything but the data is
    constant, so :meth:`encode` is one ``bytes`` concatenation."""

    fields: tuple[str, ...]
    label: str
    size: int

    def __init__(self, fields: Sequence[str]) -> None:
        bad = [f for f in fields if not f or "," in f]
        if not fields or bad:
            raise ValueError(f"Float64ArrayLayout fields {list(fields)!r}: need at least one, each non-empty and "
                             f"without ','; offending: {bad}")
        self.fields = tuple(fields)
        self.label = ",".join(self.fields)
        self.size = len(self.fields)
        head = bytearray(_ENCAPSULATION + _U32.pack(1) + cdr_string(self.label, "layout.dim[0].label"))
        head += _pad(len(head), 4) + _U32.pack(self.size) + _U32.pack(self.size)  # size, stride
        head += _U32.pack(0) + _U32.pack(self.size)  # data_offset, data length
        head += _pad(len(head), 8)
        self._head = bytes(head)
        self.nbytes = len(self._head) + 8 * self.size

    def encode(self, values: np.ndarray) -> bytes:
        """The payload of ``values`` (shape (size,)); ValueError naming the layout for another shape."""
        array = np.asarray(values, dtype="<f8")
        if array.shape != (self.size,):
            raise ValueError(f"Float64MultiArray [{self.label}]: values of shape ({self.size},) expected, "
                             f"got {array.shape}")
        return self._head + array.tobytes()

    def encode_many(self, values: np.ndarray) -> np.ndarray:
        """(N, nbytes) uint8: N payloads at once, row k = ``encode(values[k])`` (``values`` of shape (N, size)); the
        constant head repeated, the data written through one column view."""
        array = np.ascontiguousarray(values, dtype="<f8")
        if array.ndim != 2 or array.shape[1] != self.size:
            raise ValueError(f"Float64MultiArray [{self.label}]: values of shape (N, {self.size}) expected, "
                             f"got {array.shape}")
        out = np.empty((array.shape[0], self.nbytes), dtype=np.uint8)
        out[:, :len(self._head)] = np.frombuffer(self._head, dtype=np.uint8)
        out[:, len(self._head):] = array.view(np.uint8).reshape(array.shape[0], 8 * self.size)
        return out


def _ea_diagnostics_fields() -> tuple[str, ...]:
    names = [""] * DIAGNOSTICS_SIZE
    for key, index in (*DIAGNOSTIC_KEYS, *FLAG_KEYS):
        names[index] = key
    names[D_EA] = "ea"  # controller/diagnostics carries it as its 'mode' (ea | baseline): here 1.0 | 0.0
    missing = [i for i, name in enumerate(names) if not name]
    if missing:  # pragma: no cover - a new D_* index without a key in ea_controller.diagnostics
        raise RuntimeError(f"diagnostics vector indices {missing} have no name in ea_controller.diagnostics")
    return (*names, "one_minus_det_corr")


EA_DIAGNOSTICS_FIELDS: tuple[str, ...] = _ea_diagnostics_fields()
"""Field order of controller/ea_diagnostics: the D_* indices of ea_controller.diagnostics (det_corr = det Σ̄,
delta_norm = ‖Δ(η)‖, ea = 1 in EA mode, saturated, ρ statistics, ĝ^† Δ per channel, thrust_capped, gain_scale),
then one_minus_det_corr = 1 − det Σ̄ (eq:corr)."""
EA_ONE_MINUS_DET_CORRELATION = DIAGNOSTICS_SIZE
FLIGHT_ERRORS_FIELDS: tuple[str, ...] = ("tracking_x", "tracking_y", "tracking_z", "tracking_norm",
                                         "estimation_x", "estimation_y", "estimation_z", "estimation_norm")
"""Field order of flight/errors: ξ_ref − ξ (x, y, z, norm), then ξ̂ − ξ (x, y, z, norm), world frame, metres."""

_EA_LAYOUT = Float64ArrayLayout(EA_DIAGNOSTICS_FIELDS)
_ERRORS_LAYOUT = Float64ArrayLayout(FLIGHT_ERRORS_FIELDS)


def ea_diagnostics_values(diagnostics: np.ndarray) -> np.ndarray:
    """The controller/ea_diagnostics values of a diagnostics vector (shape (DIAGNOSTICS_SIZE,))."""
    vector = np.asarray(diagnostics, dtype=np.float64)
    if vector.shape != (DIAGNOSTICS_SIZE,):
        raise ValueError(f"diagnostics vector of shape ({DIAGNOSTICS_SIZE},) expected (ea_controller.diagnostics "
                         f"D_* layout), got {vector.shape}")
    out = np.empty(DIAGNOSTICS_SIZE + 1)
    out[:DIAGNOSTICS_SIZE] = vector
    out[EA_ONE_MINUS_DET_CORRELATION] = 1.0 - vector[D_DET_CORRELATION]
    return out


def encode_ea_diagnostics(diagnostics: np.ndarray) -> bytes:
    """The controller/ea_diagnostics payload of a diagnostics vector."""
    return _EA_LAYOUT.encode(ea_diagnostics_values(diagnostics))


def ea_diagnostics_from_payload(payload: bytes) -> tuple[int, bytes]:
    """(stamp ns, controller/ea_diagnostics payload) of a controller/diagnostics payload (DiagnosticArray CDR)."""
    stamp, values = decode_diagnostics(payload)
    return stamp, encode_ea_diagnostics(diagnostics_vector(values))


# --------------------------------------------------------------------------------------------------
# The deriver
# --------------------------------------------------------------------------------------------------

_SLOTS = {REFERENCE.name: 0, GROUND_TRUTH.name: 1, ODOM.name: 2}  # the positions flight/errors pairs by stamp
_PENDING_MAX = 512  # stamps kept per source while waiting for the others (the reference runs 64 periods ahead)


class DerivedTopics:
    """Computes the derived topics from the graph's payloads, one source message at a time.

    ``outputs``: the derived topics to compute (relative names of :data:`DERIVED`; default :data:`RECORDED`, what
    a bag holds); ``namespace``: the graph's (the returned names are resolved under it).  State: /tf_static is
    returned once (with the first /tf); flight/errors waits until the reference, the truth and the estimate of
    one stamp have all been seen; reference/path accumulates.  Not thread-safe (one caller thread).
    """

    def __init__(self, outputs: Collection[str] = RECORDED, namespace: str = "", *,
                 path_spacing_ns: int = 50_000_000, path_period_ns: int = 250_000_000,
                 path_max_poses: int = 2000) -> None:
        unknown = sorted(set(outputs) - set(BY_NAME))
        if unknown:
            raise ValueError(f"derived topics {unknown} unknown; allowed: {[t.name for t in DERIVED]}")
        if path_spacing_ns < 0 or path_period_ns < 0 or path_max_poses < 1:
            raise ValueError(f"path_spacing_ns={path_spacing_ns}, path_period_ns={path_period_ns} must be >= 0 and "
                             f"path_max_poses={path_max_poses} >= 1")
        self.outputs = frozenset(outputs)
        self.namespace = namespace
        self.names = {topic.name: resolve(topic.name, namespace) for topic in DERIVED}
        wire = layouts()
        self._odometry = wire[ODOM.name]
        self._truth = wire[GROUND_TRUTH.name]
        self._reference = wire[REFERENCE.name]
        self._source = {}  # every accepted spelling of a source topic -> its relative name
        for name in (ODOM.name, GROUND_TRUTH.name, REFERENCE.name, CONTROLLER_DIAGNOSTICS.name):
            for spelling in (name, "/" + name, resolve(name, namespace)):
                self._source[spelling] = name
        self._static_sent = False
        self._positions: tuple[dict[int, np.ndarray], ...] = ({}, {}, {})
        self._path_spacing, self._path_period, self._path_max = path_spacing_ns, path_period_ns, path_max_poses
        self._path_stamps: list[int] = []
        self._path_poses: list[np.ndarray] = []
        self._path_sent_at: int | None = None

    @staticmethod
    def sources(outputs: Collection[str]) -> tuple[str, ...]:
        """The graph topics (relative names, table order) that ``outputs`` are computed from."""
        wanted = {source for name in outputs for source in BY_NAME[name].sources}
        return tuple(name for name in (ODOM.name, GROUND_TRUTH.name, REFERENCE.name, CONTROLLER_DIAGNOSTICS.name)
                     if name in wanted)

    def static_messages(self) -> list[tuple[str, bytes]]:
        """[(resolved tf_static, payload)]: the static transforms (call it once, e.g. when a bag opens)."""
        self._static_sent = True
        return [(self.names[TF_STATIC], tf_static_payload())]

    def derive(self, topic: str, stamp_ns: int, payload: bytes,
               outputs: Collection[str] | None = None) -> list[tuple[str, bytes]]:
        """The derived messages of one source message: [(resolved derived topic, CDR payload)], possibly empty.

        ``topic``: the source's name (relative, absolute or resolved under the namespace; other topics give []);
        ``stamp_ns``: the time the caller logs it at (the derived messages belong there too; it paces
        reference/path); ``payload``: its CDR bytes as published.  Transforms and errors carry the source's own
        stamp.  ``outputs`` narrows :attr:`outputs` for this call (the bridge: the channels watched now).
        Raises ea_bag's PayloadLayoutError for a payload that is not of the graph's layout.
        """
        source = self._source.get(topic)
        if source is None:
            return []
        active = self.outputs if outputs is None else self.outputs & frozenset(outputs)
        out: list[tuple[str, bytes]] = []
        if source == CONTROLLER_DIAGNOSTICS.name:
            if EA_DIAGNOSTICS in active:
                out.append((self.names[EA_DIAGNOSTICS], ea_diagnostics_from_payload(payload)[1]))
            return out
        if not active & {TF, FLIGHT_ERRORS, REFERENCE_PATH}:
            return out
        if source == ODOM.name:
            stamp, values = self._odometry.decode(payload)
            if TF in active:
                out.append((self.names[TF], tf_from_odometry(stamp, values)))
            pose = values[ODOM_POSE]
        elif source == GROUND_TRUTH.name:
            stamp, values = self._truth.decode(payload)
            if TF in active:
                out.append((self.names[TF], tf_from_ground_truth(stamp, values)))
            pose = values[ODOM_POSE]
        else:
            stamp, values = self._reference.decode(payload)
            if TF in active:
                out.append((self.names[TF], tf_from_setpoint(stamp, values)))
            pose = values[SETPOINT_POSE]
            if REFERENCE_PATH in active:
                out += self._path(stamp_ns, stamp, pose)
        if out and TF in active and TF_STATIC in active and not self._static_sent:
            out = [*self.static_messages(), *out]
        if FLIGHT_ERRORS in active:
            errors = self._errors(_SLOTS[source], stamp, pose[:3])
            if errors is not None:
                out.append((self.names[FLIGHT_ERRORS], errors))
        return out

    def _errors(self, slot: int, stamp: int, position: np.ndarray) -> bytes | None:
        """flight/errors once the reference, truth and estimate positions of ``stamp`` are all in."""
        positions = self._positions
        mine = positions[slot]
        mine[stamp] = position
        if len(mine) > _PENDING_MAX:  # each source's stamps arrive in order: the first key is the oldest
            del mine[next(iter(mine))]
        if not all(stamp in p for p in positions):
            return None
        reference, truth, estimate = (p.pop(stamp) for p in positions)
        tracking, estimation = reference - truth, estimate - truth
        return _ERRORS_LAYOUT.encode(np.array([*tracking, math.sqrt(tracking @ tracking),
                                               *estimation, math.sqrt(estimation @ estimation)]))

    def _path(self, log_ns: int, stamp: int, pose: np.ndarray) -> list[tuple[str, bytes]]:
        """reference/path: keep a pose every path_spacing_ns of reference time; send every path_period_ns."""
        if not self._path_stamps or stamp - self._path_stamps[-1] >= self._path_spacing:
            self._path_stamps.append(stamp)
            self._path_poses.append(pose.copy())
            if len(self._path_stamps) > self._path_max:
                del self._path_stamps[0], self._path_poses[0]
        if self._path_sent_at is not None and log_ns - self._path_sent_at < self._path_period:
            return []
        self._path_sent_at = log_ns
        return [(self.names[REFERENCE_PATH], encode_path(stamp, np.array(self._path_stamps),
                                                         np.array(self._path_poses)))]


# --------------------------------------------------------------------------------------------------
# Into a bag: the recorder's and the core backend's
# --------------------------------------------------------------------------------------------------

#: The bag's offered QoS of the recorded derived topics (tf_static latched, as tf2's static broadcaster offers).
_BAG_QOS = {"history": "keep_all", "reliability": "reliable", "durability": "volatile"}

#: One message as :meth:`BagDerivation.collect` keeps it: (log time, source order, publish time, topic, payload).
_Single = tuple[int, int, int, str, bytes]


@dataclass(frozen=True)
class _Batch:
    """One source topic's messages of a ``BagWriter.write_batch`` call, kept as the arrays they came in (copies),
    so that :meth:`BagDerivation.collect_batch` costs a few array copies instead of a tuple per message."""

    order: int
    topic: str
    log_times: np.ndarray  # (n,) int64
    publish_times: np.ndarray  # (n,) int64
    payloads: np.ndarray | list[bytes]  # (n, size) uint8, or n bytes


_Chunk = list[_Single] | _Batch


def _batch_of(order: int, batch: TopicBatch) -> _Batch:
    """What :meth:`BagDerivation.collect_batch` keeps of ``batch``: copies (its caller may reuse the buffers)."""
    log_times = np.array(batch.log_times, dtype=np.int64).reshape(-1)
    publish_times = log_times if batch.publish_times is None else np.array(batch.publish_times, dtype=np.int64)
    payloads = batch.payloads
    kept: np.ndarray | list[bytes]
    if isinstance(payloads, np.ndarray) and payloads.ndim == 2 and payloads.dtype == np.uint8:
        kept = np.array(payloads)
    else:
        kept = [p if type(p) is bytes else bytes(p) for p in payloads]
    if not len(kept) == publish_times.size == log_times.size:
        raise ValueError(f"topic {batch.topic}: {len(kept)} payloads, {log_times.size} log times and "
                         f"{publish_times.size} publish times")
    return _Batch(order, batch.topic, log_times, publish_times, kept)


def _rows(payloads: np.ndarray | list[bytes]) -> list[bytes]:
    """The payloads as bytes (the rows of an (N, size) table)."""
    if isinstance(payloads, list):
        return payloads
    blob, width = payloads.tobytes(), payloads.shape[1]
    return [blob[i:i + width] for i in range(0, len(blob), width)] if width else [b""] * payloads.shape[0]


def _singles(chunks: Sequence[_Chunk]) -> list[_Single]:
    """Every collected message as :meth:`BagDerivation.collect` keeps one, in collection order."""
    out: list[_Single] = []
    for chunk in chunks:
        if isinstance(chunk, list):
            out += chunk
        else:
            out += [(log_time, chunk.order, publish_time, chunk.topic, payload) for log_time, publish_time, payload
                    in zip(chunk.log_times.tolist(), chunk.publish_times.tolist(), _rows(chunk.payloads), strict=True)]
    return out


def _write_sequential(derived: DerivedTopics, collected: Sequence[_Single], writer: BagWriter) -> int:
    """The per-message path: every collected message in (log time, source order, collection order) order through
    :meth:`DerivedTopics.derive`, each derived message written with ``writer.write`` at its source's log and publish
    time; how many.  The oracle of the bulk path (tests) and its fallback for what the bulk path does not do."""
    count = 0
    for log_time, _order, publish_time, topic, payload in sorted(collected, key=lambda item: item[:2]):
        for name, data in derived.derive(topic, log_time, payload):
            writer.write(name, data, log_time, publish_time)
            count += 1
    return count


# -- the bulk path: functions over a whole bag's arrays --------------------------------------------------------


@dataclass(frozen=True)
class _Events:
    """The collected messages in collection order: log and publish time and source order of each, and per source
    (by order) its payloads, in collection order."""

    log_times: np.ndarray  # (E,) int64
    publish_times: np.ndarray  # (E,) int64
    orders: np.ndarray  # (E,) int64
    payloads: tuple[list[bytes], ...]


def _events(chunks: Sequence[_Chunk], sources: int) -> _Events:
    """The :class:`_Events` of the collected chunks (OverflowError for a time beyond int64)."""
    logs: list[np.ndarray] = []
    publishes: list[np.ndarray] = []
    orders: list[np.ndarray] = []
    payloads: tuple[list[bytes], ...] = tuple([] for _ in range(sources))
    for chunk in chunks:
        if isinstance(chunk, _Batch):
            logs.append(chunk.log_times)
            publishes.append(chunk.publish_times)
            orders.append(np.full(chunk.log_times.size, chunk.order, dtype=np.int64))
            payloads[chunk.order].extend(_rows(chunk.payloads))
        elif chunk:
            n = len(chunk)
            order = np.fromiter(map(operator.itemgetter(1), chunk), dtype=np.int64, count=n)
            logs.append(np.fromiter(map(operator.itemgetter(0), chunk), dtype=np.int64, count=n))
            publishes.append(np.fromiter(map(operator.itemgetter(2), chunk), dtype=np.int64, count=n))
            orders.append(order)
            column = np.fromiter(map(operator.itemgetter(4), chunk), dtype=object, count=n)
            for k in range(sources):
                payloads[k].extend(column[order == k].tolist())
    if not logs:
        empty = np.zeros(0, dtype=np.int64)
        return _Events(empty, empty, empty, payloads)
    return _Events(np.concatenate(logs), np.concatenate(publishes), np.concatenate(orders), payloads)


def _positions_in_order(log_times: np.ndarray, orders: np.ndarray) -> np.ndarray:
    """(E,) the position of each message (given in collection order) in the order the per-message path takes them:
    ``sorted(key=(log time, source order))``, stable, i.e. ties in collection order."""
    sequence = np.lexsort((np.arange(log_times.size), orders, log_times))
    positions = np.empty(log_times.size, dtype=np.int64)
    positions[sequence] = np.arange(log_times.size)
    return positions


def _match_errors(stamps: Sequence[np.ndarray], at: Sequence[np.ndarray],
                  pending_max: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Which flight/errors messages :meth:`DerivedTopics._errors` emits, and where, for messages in order.

    ``stamps[s]``, ``at[s]``: the stamps of slot s (reference, truth, estimate) and their positions in the sequence,
    increasing.  Returns (the emitting positions (M,), increasing; rows (3, M): each slot's row of each message),
    or None when the per-message path could differ from this rule, which is: a stamp that all three slots hold is
    emitted once, at the position of its third message, with those three positions.  That is the per-message
    path's result when (a) no slot repeats a stamp (a repeated one updates its pending entry, or comes back after
    the pop) and (b) no entry that would be matched is evicted from its slot's pending dict first.  Eviction
    (``_PENDING_MAX`` entries per slot; the oldest goes) drops the stamps of the physics steps without an estimate
    (the truth comes every step) and never a matched one when fewer than ``pending_max`` entries of its slot come
    between it and the third message of its stamp (the dict then holds at most ``pending_max`` entries newer than
    or as old as it): in lockstep the three messages of a stamp share its log time (0 between), in real time the
    reference leads by REFERENCE_LOOKAHEAD = 64 periods (64 between).  Both conditions are checked here.
    """
    if not all(bool((np.diff(s) > 0).all()) or np.unique(s).size == s.size for s in stamps):  # increasing: unique
        return None
    _common, reference_rows, truth_rows = np.intersect1d(stamps[0], stamps[1], assume_unique=True,
                                                         return_indices=True)
    _common, pair_rows, estimate_rows = np.intersect1d(stamps[0][reference_rows], stamps[2], assume_unique=True,
                                                       return_indices=True)
    rows = np.stack([reference_rows[pair_rows], truth_rows[pair_rows], estimate_rows])
    emit = np.max(np.stack([at[s][rows[s]] for s in range(3)]), axis=0) if rows.size else np.zeros(0, np.int64)
    for s in range(3):
        between = np.searchsorted(at[s], emit) - rows[s] - 1  # slot s's entries after its own, before the emission
        if between.size and int(between.max()) >= pending_max:
            return None
    sequence = np.argsort(emit)
    return emit[sequence], rows[:, sequence]


def _pending_rows(at: np.ndarray, emit: np.ndarray, matched: np.ndarray, pending_max: int) -> np.ndarray:
    """The rows of one slot still pending after the sequence (its dict's entries, oldest first), given that
    :func:`_match_errors` accepted it: the newest of the unmatched entries, as many as the dict holds.

    Its size: +1 per entry of the slot (then, above ``pending_max``, the oldest goes: a clip), −1 per emission
    (after the clip when the emitting message is the slot's own); the clipped running sum s_k = min(s_(k−1) + d_k,
    pending_max) from 0 is C_k − max(0, max_(j≤k) (C_j − pending_max)) for the plain running sum C.  The evicted
    entries are the oldest unmatched ones (no matched one is evicted), so the survivors are the newest unmatched.
    """
    steps = np.concatenate([2 * at, 2 * emit + 1])  # a message's insertion before its emission
    delta = np.concatenate([np.ones(at.size, np.int64), -np.ones(emit.size, np.int64)])[np.argsort(steps)]
    if delta.size == 0:
        return np.zeros(0, dtype=np.int64)
    total = np.cumsum(delta)
    size = int(total[-1]) - max(0, int(total.max()) - pending_max)
    unmatched = np.ones(at.size, dtype=bool)
    unmatched[matched] = False
    rows = np.flatnonzero(unmatched)
    return rows[rows.size - size:]


def _flight_errors_values(reference: np.ndarray, truth: np.ndarray, estimate: np.ndarray) -> np.ndarray:
    """(M, 8) flight/errors values of M (reference, truth, estimate) position triples ((M, 3) each), bit for bit
    :meth:`DerivedTopics._errors`'s: its ``tracking @ tracking`` is numpy's DOUBLE_dot of 3 contiguous float64 (BLAS
    ddot), which ``np.vecdot`` calls per row too; sqrt is correctly rounded in math and numpy alike."""
    tracking, estimation = reference - truth, estimate - truth
    out = np.empty((tracking.shape[0], 8))
    out[:, 0:3] = tracking
    out[:, 3] = np.sqrt(np.vecdot(tracking, tracking))
    out[:, 4:7] = estimation
    out[:, 7] = np.sqrt(np.vecdot(estimation, estimation))
    return out


#: controller/diagnostics KeyValues as ea_controller.diagnostics.encode_controller_diagnostics lays them out (the
#: float keys, 'mode' third, the flags): the bulk decoder reads payloads of exactly these keys in this order, and
#: leaves any other payload to the per-message decoder.
_DIAGNOSTICS_KEYS: tuple[str, ...] = (*(key for key, _ in DIAGNOSTIC_KEYS[:2]), "mode",
                                      *(key for key, _ in DIAGNOSTIC_KEYS[2:]), *(key for key, _ in FLAG_KEYS))
_VALUE_KINDS = {**{key: ("float", index) for key, index in DIAGNOSTIC_KEYS},
                **{key: ("flag", index) for key, index in FLAG_KEYS}, "mode": ("mode", D_EA)}


def _align4(offset: np.ndarray) -> np.ndarray:
    """Offsets (from a payload's start) rounded up to 4 (CDR strings and lengths; the 4-byte header keeps it)."""
    return offset + (-offset & 3)


def _texts_at(words: np.ndarray, at: np.ndarray, texts: Sequence[bytes]) -> np.ndarray:
    """(N,) whether, in each row, the bytes at the 4-aligned byte offsets ``at[:, j]`` of the blob whose uint32 view
    is ``words`` begin with ``texts[j]``, for every j (offsets past the blob read its last word): one gather of
    uint32 words, the last word of each text masked to the text's bytes."""
    owner: list[int] = []
    within: list[np.ndarray] = []
    expected: list[np.ndarray] = []
    masks: list[np.ndarray] = []
    for j, text in enumerate(texts):
        count = -(-len(text) // 4)
        mask = np.full(count, 0xFFFFFFFF, dtype=np.uint32)
        if len(text) % 4:
            mask[-1] = (1 << (8 * (len(text) % 4))) - 1
        owner += [j] * count
        within.append(np.arange(count))
        expected.append(np.frombuffer(text + bytes(4 * count - len(text)), dtype="<u4"))
        masks.append(mask)
    cells = words[np.minimum((at[:, owner] >> 2) + np.concatenate(within), words.size - 1)] & np.concatenate(masks)
    return (cells == np.concatenate(expected)).all(axis=1)


def _diagnostics_values_at(blob: np.ndarray, starts: np.ndarray, ends: np.ndarray,
                           keys: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the KeyValue values of N DiagnosticArray payloads are, for those whose KeyValues are ``keys`` in order.

    ``blob``: uint8, its size a multiple of 4; payload i is ``blob[starts[i]:ends[i]]``, ``starts`` 4-aligned.  The
    field walk of ea_bag.codec.decode_diagnostics done for all payloads at once, one field at a time (encapsulation
    00 01; stamp and header.frame_id; exactly one status; its level, name, message, hardware_id; the KeyValues).
    Every length it reads sits at an offset that is a multiple of 4 (one uint32 view), and every read is followed by
    an offset at least 4 bytes further, so the last string ending inside the payload puts every read inside it (a
    payload that does not fit reads garbage, within the blob, and is refused).  Each key's length is taken as the
    expected one and checked with its bytes.  Returns (fits (N,): the walk succeeds and the keys are ``keys``;
    value starts (N, K), absolute, 4-aligned; value lengths (N, K), without the NUL, 0 where it does not fit).
    """
    words = blob.view("<u4")
    last = words.size - 1

    def read(offset: np.ndarray | int) -> np.ndarray:
        return words[np.minimum((starts + offset) >> 2, last)].astype(np.int64)

    fits = (ends - starts >= 16) & (blob[starts] == 0) & (blob[starts + 1] == 1)
    offset = _align4(16 + read(12))  # after the stamp and header.frame_id
    fits &= read(offset) == 1  # one DiagnosticStatus
    offset = offset + 5  # the count, the level byte
    for _ in range(3):  # name, message, hardware_id
        offset = _align4(offset)
        offset = offset + 4 + read(offset)
    offset = _align4(offset)
    fits &= read(offset) == len(keys)
    offset = offset + 4
    key_at = np.zeros((starts.size, len(keys)), dtype=np.int64)
    value_starts = np.zeros((starts.size, len(keys)), dtype=np.int64)
    value_lengths = np.zeros((starts.size, len(keys)), dtype=np.int64)
    for k, key in enumerate(keys):
        offset = _align4(offset)
        key_at[:, k] = starts + offset
        offset = _align4(offset + 4 + len(key) + 1)
        length = read(offset)
        fits &= length >= 1
        value_starts[:, k] = starts + offset + 4
        value_lengths[:, k] = length - 1
        offset = offset + 4 + length
    fits &= starts + offset <= ends  # the last string inside the payload
    fits &= _texts_at(words, key_at, [_U32.pack(len(key) + 1) + key for key in keys])
    value_lengths[~fits] = 0
    return fits, value_starts, value_lengths


_PADS = tuple(bytes(k) for k in range(4))

#: The values of the mode and the flags the bulk decoder reads: (the one that means 1.0, the other).
_DIAGNOSTICS_WORDS = {"mode": (b"ea", b"baseline"), "flag": (b"true", b"false")}


def _aligned_blob(payloads: Sequence[bytes], tail: int) -> tuple[bytes, np.ndarray, np.ndarray]:
    """(blob, starts, lengths): the payloads end to end, each padded with zeros to a multiple of 4 bytes, then
    ``tail`` (a multiple of 4) zero bytes; where each starts; their lengths."""
    n = len(payloads)
    lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=n)
    padded = (lengths + 3) & ~3
    parts: list[bytes] = [b""] * (2 * n + 1)
    parts[0:2 * n:2] = payloads
    parts[1:2 * n:2] = map(_PADS.__getitem__, (-lengths & 3).tolist())
    parts[-1] = bytes(tail)
    return b"".join(parts), np.cumsum(padded) - padded, lengths


_WORD_MAX = 32  # longer float values go through the per-message decoder


def _spaced_words(words: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cells (R, W) uint8: row r is string r then spaces, W its longest length rounded up to 4; clean (R,)): R
    strings of ``lengths`` bytes at the 4-aligned byte offsets ``starts`` of the blob whose uint32 view is ``words``
    (one uint32 gather).  ``clean``: non-empty, at most :data:`_WORD_MAX` bytes, all printable ASCII but the space
    (0x21-0x7E), so that ``bytes.split()`` of clean rows end to end gives back exactly their strings, and ``float``
    of such bytes is ``float`` of their text (no whitespace or non-ASCII digits that ``float(str)`` would map)."""
    width = max(min((int(lengths.max(initial=0)) + 3) & ~3, _WORD_MAX), 4)
    cells = words[np.minimum((starts >> 2)[:, None] + np.arange(width // 4), words.size - 1)].view(np.uint8)
    within = np.arange(width) < lengths[:, None]
    clean = (lengths >= 1) & (lengths <= width) & ~(((cells < 0x21) | (cells > 0x7E)) & within).any(axis=1)
    return np.where(within, cells, np.uint8(ord(" "))), clean


def _diagnostics_vectors(payloads: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray]:
    """(fits (N,), vectors (N, DIAGNOSTICS_SIZE)): ``diagnostics_vector(decode_diagnostics(payload)[1])`` of each
    controller/diagnostics payload laid out as :data:`_DIAGNOSTICS_KEYS` whose mode and flags are words of
    :data:`_DIAGNOSTICS_WORDS` and whose floats are clean (:func:`_spaced_words`) (the rows where ``fits``; the
    others are not computed).  The floats parse with ``float`` of their bytes, split out of one spaced text: what
    ``float(str)`` gives for them; ValueError for a value that is no float, as ``diagnostics_vector`` raises."""
    n = len(payloads)
    raw, starts, lengths = _aligned_blob(payloads, 8)
    blob = np.frombuffer(raw, dtype=np.uint8)
    keys = [key.encode("ascii") for key in _DIAGNOSTICS_KEYS]
    fits, value_starts, value_lengths = _diagnostics_values_at(blob, starts, starts + lengths, keys)
    words = blob.view("<u4")
    kinds = [_VALUE_KINDS[key] for key in _DIAGNOSTICS_KEYS]
    vectors = np.full((n, DIAGNOSTICS_SIZE), np.nan)
    for k, (kind, index) in enumerate(kinds):
        if kind != "float":
            one, other = _DIAGNOSTICS_WORDS[kind]
            at, size = value_starts[:, k:k + 1], value_lengths[:, k]
            is_one = (size == len(one)) & _texts_at(words, at, [one])
            fits &= is_one | ((size == len(other)) & _texts_at(words, at, [other]))
            vectors[:, index] = np.where(is_one, 1.0, 0.0)
    floats = [k for k, (kind, _) in enumerate(kinds) if kind == "float"]
    rows = np.flatnonzero(fits)
    cells, clean = _spaced_words(words, value_starts[rows][:, floats].reshape(-1),
                                 value_lengths[rows][:, floats].reshape(-1))
    clean_rows = clean.reshape(rows.size, len(floats)).all(axis=1)
    fits[rows[~clean_rows]] = False  # those go one by one
    texts = cells.reshape(rows.size, -1)[clean_rows].tobytes().split()
    rows = rows[clean_rows]
    if len(texts) != rows.size * len(floats):  # pragma: no cover - clean rows split into their values
        raise AssertionError(f"{len(texts)} float values split out of {rows.size} x {len(floats)}")
    parsed = np.fromiter(map(float, texts), dtype=np.float64, count=len(texts))
    vectors[rows[:, None], [kinds[k][1] for k in floats]] = parsed.reshape(rows.size, len(floats))
    return fits, vectors


_DIAGNOSTICS_BLOCK = 2048  # payloads decoded together: their arrays stay in the cache (~10 % faster than all at once)


def _ea_diagnostics_many(payloads: Sequence[bytes]) -> np.ndarray:
    """(N, nbytes) uint8: the controller/ea_diagnostics payload of each controller/diagnostics payload, row k =
    ``ea_diagnostics_from_payload(payloads[k])[1]``: in bulk for the controller's layout, one by one otherwise."""
    fits = np.empty(len(payloads), dtype=bool)
    vectors = np.empty((len(payloads), DIAGNOSTICS_SIZE))
    for start in range(0, len(payloads), _DIAGNOSTICS_BLOCK):
        block = slice(start, start + _DIAGNOSTICS_BLOCK)
        fits[block], vectors[block] = _diagnostics_vectors(payloads[block])
    values = np.empty((len(payloads), _EA_LAYOUT.size))
    values[:, :DIAGNOSTICS_SIZE] = vectors
    values[:, EA_ONE_MINUS_DET_CORRELATION] = 1.0 - vectors[:, D_DET_CORRELATION]
    table = _EA_LAYOUT.encode_many(values)
    for k in np.flatnonzero(~fits).tolist():
        table[k] = np.frombuffer(ea_diagnostics_from_payload(payloads[k])[1], dtype=np.uint8)
    return table


def _write_batches(kinds: np.ndarray, log_times: np.ndarray) -> list[np.ndarray]:
    """Split a message sequence (kind and log time of each, log times non-decreasing) into batches of one kind each,
    so that ``BagWriter.write_batch`` (stable by log time; ties in batch order, then within a batch) writes them in
    sequence order: the indices of each batch, in batch order.

    Within one log time, run j (a maximal stretch of one kind) goes to batch (j, kind); batches in (j, kind) order.
    Two messages of one log time are then in batches of increasing j, or in one batch in sequence order.
    """
    if kinds.size == 0:
        return []
    new_time = np.concatenate([[True], log_times[1:] != log_times[:-1]])
    new_run = new_time | np.concatenate([[True], kinds[1:] != kinds[:-1]])
    run = np.cumsum(new_run) - 1
    run_in_time = run - np.maximum.accumulate(np.where(new_time, run, 0))
    key = run_in_time * (int(kinds.max()) + 1) + kinds
    sequence = np.argsort(key, kind="stable")
    bounds = np.flatnonzero(np.diff(key[sequence])) + 1
    return np.split(sequence, bounds)


@dataclass(frozen=True)
class _Derived:
    """A bag's derived messages as the per-message path writes them, and the deriver's state after them."""

    names: tuple[str, ...]  # per kind: the resolved derived topic
    tables: tuple[np.ndarray, ...]  # per kind: (rows, size) uint8 payloads
    kinds: np.ndarray  # (M,) the kind of each derived message, in write order
    rows: np.ndarray  # (M,) its row in its kind's table
    log_times: np.ndarray  # (M,)
    publish_times: np.ndarray  # (M,)
    static_sent: bool
    pending: tuple[dict[int, np.ndarray], ...]  # DerivedTopics._positions after the sequence

    def batches(self) -> list[TopicBatch]:
        """The ``BagWriter.write_batch`` batches that write the messages in order (:func:`_write_batches`)."""
        out = []
        for index in _write_batches(self.kinds, self.log_times):
            kind = int(self.kinds[index[0]])
            out.append(TopicBatch(self.names[kind], self.log_times[index], self.tables[kind][self.rows[index]],
                                  self.publish_times[index]))
        return out


#: The pose sources: their bulk /tf encoder and their pose (translation, rotation) in the wire vector.
_POSE_SOURCES = {
    ODOM.name: (tf_from_odometry_many, ODOM_POSE),
    GROUND_TRUTH.name: (tf_from_ground_truth_many, ODOM_POSE),
    REFERENCE.name: (tf_from_setpoint_many, SETPOINT_POSE),
}


def _derive_bulk(derived: DerivedTopics, sources: Sequence[str], events: _Events) -> _Derived | None:
    """Every derived message of the collected messages, computed per source in bulk, in the per-message path's order
    and with its bytes; None where that is not guaranteed (the per-message path then runs): a deriver with pending
    errors entries or other outputs than :data:`RECORDED`, a time outside [0, 2**63), streams
    :func:`_match_errors` refuses, a payload the per-message path would refuse (it raises there)."""
    if derived.outputs != frozenset(RECORDED) or any(derived._positions):
        return None
    times = np.concatenate([events.log_times, events.publish_times])
    if times.size and int(times.min()) < 0:
        return None
    wire = layouts()
    positions = _positions_in_order(events.log_times, events.orders)
    parts: list[tuple[np.ndarray, int, int, np.ndarray]] = []  # (positions, slot in the message, kind, rows)
    names: list[str] = []
    tables: list[np.ndarray] = []

    def add(name: str, table: np.ndarray, at: np.ndarray, slot: int, rows: np.ndarray) -> None:
        parts.append((at, slot, len(tables), rows))
        names.append(derived.names[name])
        tables.append(table)

    slots: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # errors slot -> (stamps, positions, xyz)
    for order, source in enumerate(sources):
        payloads = events.payloads[order]
        if not payloads:
            continue
        mine = positions[events.orders == order]
        order_sequence = np.argsort(mine)  # its rows (collection order) in processing order
        at = mine[order_sequence]
        if source == CONTROLLER_DIAGNOSTICS.name:
            add(EA_DIAGNOSTICS, _ea_diagnostics_many(payloads), at, 1, order_sequence)
            continue
        encode, pose = _POSE_SOURCES[source]
        stamps, values = wire[source].decode_many(payloads)  # collection order (rows reordered: positions only)
        add(TF, encode(stamps, values), at, 1, order_sequence)
        slots[_SLOTS[source]] = (stamps[order_sequence], at, values[:, pose][:, :3][order_sequence])
    static_sent = derived._static_sent
    if slots and not static_sent:  # /tf_static before the first /tf
        add(TF_STATIC, np.frombuffer(tf_static_payload(), dtype=np.uint8)[None, :],
            np.array([min(int(at[0]) for _, at, _ in slots.values())]), 0, np.zeros(1, dtype=np.int64))
        static_sent = True
    empty = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, 3)))
    triple = [slots.get(s, empty) for s in range(3)]
    matched = _match_errors([t[0] for t in triple], [t[1] for t in triple], _PENDING_MAX)
    if matched is None:
        return None
    emit, rows = matched
    if emit.size:
        values = _flight_errors_values(*(triple[s][2][rows[s]] for s in range(3)))
        add(FLIGHT_ERRORS, _ERRORS_LAYOUT.encode_many(values), emit, 2, np.arange(emit.size))
    pending: list[dict[int, np.ndarray]] = []
    for s, (stamps, at, xyz) in enumerate(triple):
        kept = _pending_rows(at, emit, rows[s], _PENDING_MAX)
        pending.append(dict(zip(stamps[kept].tolist(), xyz[kept].copy(), strict=True)))
    at = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, dtype=np.int64)
    slot = np.concatenate([np.full(p[0].size, p[1]) for p in parts]) if parts else np.zeros(0, dtype=np.int64)
    kind = np.concatenate([np.full(p[0].size, p[2]) for p in parts]) if parts else np.zeros(0, dtype=np.int64)
    row = np.concatenate([p[3] for p in parts]) if parts else np.zeros(0, dtype=np.int64)
    sequence = np.lexsort((slot, at))
    at = at[sequence]
    source_of = np.empty(positions.size, dtype=np.int64)
    source_of[positions] = np.arange(positions.size)  # the collected message at each position
    return _Derived(tuple(names), tuple(tables), kind[sequence], row[sequence], events.log_times[source_of[at]],
                    events.publish_times[source_of[at]], static_sent, tuple(pending))


class BagDerivation:
    """The recorded derived topics (:data:`RECORDED`) of one bag: declared when the bag opens
    (:meth:`declare`), their sources collected while the flight's messages are written (:meth:`collect`: a list
    append; :meth:`collect_batch`: the batch's arrays copied; so the recorder's per-message cost stays flat),
    derived and written just before the bag closes (:meth:`write`), in (log time, table order) order, so that a
    graph flight's bag and the same flight's core bag hold the same derived messages in the same order.

    :meth:`write` derives in bulk (numpy over each source's payloads: :func:`_derive_bulk`) and writes with
    ``BagWriter.write_batch``: the payloads, times, order and file of the per-message path
    (:meth:`DerivedTopics.derive` per collected message, ``BagWriter.write`` per derived one:
    :func:`_write_sequential`), which it falls back to where that is not guaranteed."""

    def __init__(self, namespace: str = "") -> None:
        self.derived = DerivedTopics(RECORDED, namespace)
        self._sources = DerivedTopics.sources(RECORDED)
        self._order = {resolve(name, namespace): i for i, name in enumerate(self._sources)}
        self._collected: list[_Single] = []  # collect()'s messages since the last batch
        self._chunks: list[_Chunk] = []  # in collection order

    def declare(self, writer: BagWriter) -> None:
        """Add the recorded derived topics to ``writer`` (after the graph's own)."""
        for name in RECORDED:
            durability = "transient_local" if BY_NAME[name].latched else "volatile"
            writer.add_topic(self.derived.names[name], BY_NAME[name].type_name, {**_BAG_QOS, "durability": durability},
                             canonical=True)

    def collect(self, topic: str, log_time: int, publish_time: int, payload: bytes) -> None:
        """One message as written to the bag (resolved topic name); kept if a derived topic needs it."""
        order = self._order.get(topic)
        if order is not None:
            self._collected.append((log_time, order, publish_time, topic, bytes(payload)))

    def collect_batch(self, batches: Sequence[TopicBatch]) -> None:
        """The messages of ``BagWriter.write_batch`` batches (their arrays copied, not expanded per message)."""
        for batch in batches:
            order = self._order.get(batch.topic)
            if order is None or len(batch) == 0:
                continue
            if self._collected:
                self._chunks.append(self._collected)
                self._collected = []
            self._chunks.append(_batch_of(order, batch))

    def collected(self) -> list[_Single]:
        """Every message collected so far as :meth:`collect` keeps one, in collection order (for tests)."""
        return _singles([*self._chunks, self._collected])

    def write(self, writer: BagWriter) -> int:
        """Derive and write every derived message (each at its source's log and publish time); how many."""
        chunks = [*self._chunks, self._collected]
        try:
            derived = _derive_bulk(self.derived, self._sources, _events(chunks, len(self._sources)))
        except (ValueError, OverflowError):  # a payload or time the per-message path refuses: it raises there
            derived = None
        if derived is None:
            count = _write_sequential(self.derived, _singles(chunks), writer)
        else:
            if derived.kinds.size:
                writer.write_batch(derived.batches())
            self.derived._static_sent = derived.static_sent
            self.derived._positions = derived.pending
            count = int(derived.kinds.size)
        self._chunks.clear()
        self._collected = []
        return count
