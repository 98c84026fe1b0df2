"""The flight's coordinate frames (REP-103/105) and fast CDR encoders for the transforms between them (ROS-free).

Frame tree, each link a transform parent → child (the pose of the child in the parent)::

    world                      fixed, ENU (REP-103); the header frame of every pose the graph publishes
    ├── odom                   static identity (/tf_static): the estimator's odometry frame is the world frame
    │   └── base_link          dynamic (/tf), from ``odom``: the estimate x̂ (position ξ̂^I, attitude q̂), FLU
    ├── base_link_truth        dynamic (/tf), from ``sim/ground_truth``: the true pose x (ξ^I, q)
    └── reference              dynamic (/tf), from ``reference``: the setpoint's pose (ξ_ref, q_ref)

This is REP-105's ``world``/``map`` → ``odom`` → ``base_link`` chain as robot_localization and PX4's ROS 2
bridge lay it out: a tool that follows ``base_link`` in ``odom`` sees the estimate, and the truth and the
reference are siblings hanging off ``world``, so every frame resolves to ``world``.  ``odom`` is identity
because the EKF estimates the pose in the world frame directly (no drift-corrected map frame); the graph
stamps /odom with header.frame_id ``world``, which therefore equals ``odom``.

Encoders: the graph already holds each pose as floats (the odometry vector, ODOM_* of ea_model.state; the
setpoint vector, SETPOINT_* of ea_model.reference_state; both start with position xyz, quaternion xyzw, the
7 fields of a geometry_msgs/Transform in order).  :class:`TransformLayout` lays out the CDR of a
tf2_msgs/msg/TFMessage with fixed (parent, child) links once, as ``ea_bag.codec.FixedLayout`` does for the
graph's topics, and then encodes a stamp and poses with a few ``bytes.join`` pieces (no message objects, no
per-field Python): ~4 µs per message on this machine; :meth:`TransformLayout.encode_many` encodes many
messages at once (a bag's whole /tf of one link: the template repeated, its holes filled through numpy column
views).  :func:`encode_path` does the same for nav_msgs/msg/Path (numpy, vectorized over the poses).  Encoding:
plain CDR (XCDR1) little-endian, encapsulation ``00 01 00 00``, alignment relative to the byte after it, zero
padding, nothing past the end (canonical, as ea_bag writes).

tf2_msgs is not importable here (the PyPI ROS 2 wheels have no tf2_msgs typesupport), so this module is the
only way to a /tf payload in this environment; rosbags' type store knows the type (definition and hash for a
bag or a Foxglove schema: ``ea_bag.message_definition('tf2_msgs/msg/TFMessage')``).
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from ea_bag.codec import cdr_string
from ea_model.reference_state import SETPOINT_ORIENTATION_XYZW, SETPOINT_POSITION
from ea_model.state import ODOM_ORIENTATION_XYZW, ODOM_POSITION

from ea_ros.protocol import BODY_FRAME, WORLD_FRAME
from ea_ros.topics import GROUND_TRUTH, ODOM, REFERENCE

__all__ = [
    "BASE_FRAME",
    "FRAMES",
    "FRAME_TREE",
    "ODOM_FRAME",
    "ODOM_POSE",
    "PATH_TYPE",
    "POSE_SIZE",
    "REFERENCE_FRAME",
    "SETPOINT_POSE",
    "TF_TYPE",
    "TRUTH_FRAME",
    "WORLD_FRAME",
    "FrameLink",
    "TransformLayout",
    "chain_to_root",
    "encode_path",
    "link_of",
    "stamp_bytes",
    "stamp_cells",
    "tf_from_ground_truth",
    "tf_from_ground_truth_many",
    "tf_from_odometry",
    "tf_from_odometry_many",
    "tf_from_setpoint",
    "tf_from_setpoint_many",
    "tf_static_payload",
    "transform_layout",
]

TF_TYPE = "tf2_msgs/msg/TFMessage"
PATH_TYPE = "nav_msgs/msg/Path"

ODOM_FRAME = "odom"
BASE_FRAME = BODY_FRAME  # "base_link": the estimate
TRUTH_FRAME = "base_link_truth"
REFERENCE_FRAME = "reference"


@dataclass(frozen=True)
class FrameLink:
    """One link of the frame tree: the transform parent → child (pose of ``child`` in ``parent``).

    ``source``: the graph topic (relative name, ea_ros.topics) whose pose is the transform; '' for a static link.
    """

    parent: str
    child: str
    static: bool
    source: str
    meaning: str


FRAME_TREE: tuple[FrameLink, ...] = (
    FrameLink(WORLD_FRAME, ODOM_FRAME, True, "", "identity: the EKF estimates the pose in the world frame"),
    FrameLink(ODOM_FRAME, BASE_FRAME, False, ODOM.name, "the estimate x̂: position ξ̂^I, attitude q̂ (body FLU)"),
    FrameLink(WORLD_FRAME, TRUTH_FRAME, False, GROUND_TRUTH.name, "the true pose x: ξ^I, q"),
    FrameLink(WORLD_FRAME, REFERENCE_FRAME, False, REFERENCE.name, "the setpoint's pose: ξ_ref, q_ref"),
)
"""REP-105 frame tree of a flight (module docstring)."""

FRAMES: tuple[str, ...] = (WORLD_FRAME, *(link.child for link in FRAME_TREE))

#: Position xyz and quaternion xyzw: the fields of geometry_msgs/Transform (translation, rotation), in order.
POSE_SIZE = 7
ODOM_POSE = slice(ODOM_POSITION.start, ODOM_ORIENTATION_XYZW.stop)
SETPOINT_POSE = slice(SETPOINT_POSITION.start, SETPOINT_ORIENTATION_XYZW.stop)
assert ODOM_POSITION.stop == ODOM_ORIENTATION_XYZW.start and ODOM_POSE.stop - ODOM_POSE.start == POSE_SIZE
assert SETPOINT_POSITION.stop == SETPOINT_ORIENTATION_XYZW.start and SETPOINT_POSE.stop - SETPOINT_POSE.start == 7

_IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


def link_of(child: str, links: Sequence[FrameLink] = FRAME_TREE) -> FrameLink:
    """The link whose child is ``child``; KeyError naming the frame and the known children."""
    for link in links:
        if link.child == child:
            return link
    raise KeyError(f"frame {child!r} is not a child in the frame tree; children: {[lk.child for lk in links]}")


def chain_to_root(frame: str, links: Sequence[FrameLink] = FRAME_TREE) -> tuple[str, ...]:
    """(frame, its parent, ..., the root) through ``links``; a root is a frame that is nobody's child.

    ValueError for a frame that appears nowhere in ``links`` or a chain that loops (naming the frames).
    """
    parents = {link.child: link.parent for link in links}
    known = set(parents) | set(parents.values())
    if frame not in known:
        raise ValueError(f"frame {frame!r} is not in the frame tree; frames: {sorted(known)}")
    chain = [frame]
    while chain[-1] in parents:
        parent = parents[chain[-1]]
        if parent in chain:
            raise ValueError(f"frame tree loops: {' -> '.join([*chain, parent])}")
        chain.append(parent)
    return tuple(chain)


# --------------------------------------------------------------------------------------------------
# CDR pieces
# --------------------------------------------------------------------------------------------------

_ENCAPSULATION = b"\x00\x01\x00\x00"  # plain CDR, little-endian, options 0
_HEADER = len(_ENCAPSULATION)
_NS_PER_S = 1_000_000_000
_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_POSE_BYTES = 8 * POSE_SIZE


def stamp_bytes(stamp_ns: int) -> bytes:
    """builtin_interfaces/Time of an integer ns stamp (sec = stamp_ns // 10**9); ValueError if it does not fit."""
    sec, nanosec = divmod(int(stamp_ns), _NS_PER_S)
    try:
        return _STAMP.pack(sec, nanosec)
    except struct.error as err:
        raise ValueError(f"stamp_ns={stamp_ns!r}: sec = stamp_ns // 10**9 must be in the int32 range "
                         f"[-2**31, 2**31) ({err})") from err


def _padding(offset: int, size: int) -> bytes:
    """Zeros that align absolute ``offset`` to ``size`` (alignment is relative to the byte after the header)."""
    return bytes(-(offset - _HEADER) % size)


def _poses(poses: np.ndarray, count: int, what: str) -> bytes:
    """The little-endian float64 bytes of ``count`` poses (shape (count, 7), or (7,) for one)."""
    array = np.asarray(poses, dtype="<f8")
    if array.size != count * POSE_SIZE or array.ndim not in (1, 2) or array.shape[-1] != POSE_SIZE:
        raise ValueError(f"{what}: poses of shape ({count}, {POSE_SIZE}) (translation xyz, rotation xyzw) expected, "
                         f"got {array.shape}")
    return array.tobytes()


class TransformLayout:
    """CDR of a tf2_msgs/msg/TFMessage whose transforms are fixed (parent, child) links, in that order.

    ``encode(stamp_ns, poses)``: every transform stamped ``stamp_ns`` (the message's stamp), transform i =
    pose i (translation xyz, rotation xyzw: shape (N, 7), or (7,) for one link).  Layout per
    geometry_msgs/TransformStamped: header (stamp aligned 4, frame_id), child_frame_id, then the 7 float64
    aligned to 8; the message starts with the sequence length N.
    """

    links: tuple[tuple[str, str], ...]
    nbytes: int

    def __init__(self, links: Sequence[tuple[str, str]]) -> None:
        if not links:
            raise ValueError("TransformLayout: at least one (parent, child) link is needed")
        self.links = tuple((str(parent), str(child)) for parent, child in links)
        constants: list[bytes] = []  # constants[i] precedes hole i; holes alternate stamp, pose
        buf = bytearray(_ENCAPSULATION + _U32.pack(len(self.links)))
        offset = len(buf)
        for parent, child in self.links:
            pad = _padding(offset, 4)
            buf += pad
            constants.append(bytes(buf))
            offset += len(pad) + 8  # the stamp hole
            buf = bytearray(cdr_string(parent, f"frame_id of {parent}->{child}"))
            buf += _padding(offset + len(buf), 4)
            buf += cdr_string(child, f"child_frame_id of {parent}->{child}")
            buf += _padding(offset + len(buf), 8)
            constants.append(bytes(buf))
            offset += len(buf) + _POSE_BYTES  # the pose hole
            buf = bytearray()
        self.nbytes = offset
        self._constants = tuple(constants)
        # for encode_many: the template (holes zero) and each link's (stamp offset, pose offset) in it
        holes: list[tuple[int, int]] = []
        position = 0
        for i in range(len(self.links)):
            position += len(constants[2 * i])
            stamp_at = position
            position += 8 + len(constants[2 * i + 1])
            holes.append((stamp_at, position))
            position += _POSE_BYTES
        self._holes = tuple(holes)
        self._template = b"".join(c + bytes(8 if i % 2 == 0 else _POSE_BYTES) for i, c in enumerate(constants))

    def __repr__(self) -> str:
        return f"TransformLayout({', '.join(f'{p}->{c}' for p, c in self.links)}; {self.nbytes} bytes)"

    def encode(self, stamp_ns: int, poses: np.ndarray) -> bytes:
        """The TFMessage payload: every transform stamped ``stamp_ns``, transform i = ``poses[i]``."""
        values = _poses(poses, len(self.links), repr(self))
        stamp = stamp_bytes(stamp_ns)
        c = self._constants
        if len(c) == 2:  # one link: the usual case, no loop
            return b"".join((c[0], stamp, c[1], values))
        parts: list[bytes] = []
        for i in range(len(self.links)):
            parts += (c[2 * i], stamp, c[2 * i + 1], values[_POSE_BYTES * i:_POSE_BYTES * (i + 1)])
        return b"".join(parts)

    def encode_many(self, stamps_ns: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """(N, nbytes) uint8: N TFMessage payloads at once, row k = ``encode(stamps_ns[k], poses[k])``.

        ``poses``: shape (N, links, 7), or (N, 7) for a one-link layout.  The template repeated, then the stamps
        and poses written through column views (no per-message Python): what a bag's whole /tf takes
        (``ea_bag.write.TopicBatch``).  ValueError for a stamp whose seconds do not fit int32 or poses of
        another shape.
        """
        stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        n, links = stamps.size, len(self.links)
        values = np.ascontiguousarray(poses, dtype="<f8")
        shapes = [(n, links, POSE_SIZE), *([(n, POSE_SIZE)] if links == 1 else [])]
        if values.shape not in shapes:
            raise ValueError(f"{self!r}: {n} stamps need poses of shape {' or '.join(map(str, shapes))}, "
                             f"got {values.shape}")
        out = np.empty((n, self.nbytes), dtype=np.uint8)
        out[:] = np.frombuffer(self._template, dtype=np.uint8)
        if n == 0:
            return out
        cells = stamp_cells(stamps, repr(self))
        pose_cells = values.view(np.uint8).reshape(n, links, _POSE_BYTES)
        for i, (stamp_at, pose_at) in enumerate(self._holes):
            out[:, stamp_at:stamp_at + 8] = cells
            out[:, pose_at:pose_at + _POSE_BYTES] = pose_cells[:, i]
        return out


def stamp_cells(stamps_ns: np.ndarray, what: str = "stamp") -> np.ndarray:
    """(N, 8) uint8: the builtin_interfaces/Time bytes of N int64 ns stamps, row k = ``stamp_bytes(stamps_ns[k])``
    (sec = stamp // 10**9 as int32, nanosec = the rest as uint32); ValueError naming ``what`` and the first stamp
    whose seconds do not fit int32."""
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    n = stamps.size
    sec, nanosec = np.divmod(stamps, _NS_PER_S)
    outside = (sec < -(2**31)) | (sec >= 2**31)
    if outside.any():
        raise ValueError(f"{what}: stamp_ns={int(stamps[outside][0])}: sec = stamp_ns // 10**9 must be in the "
                         "int32 range [-2**31, 2**31)")
    cells = np.empty((n, 8), dtype=np.uint8)
    cells[:, :4] = sec.astype("<i4").view(np.uint8).reshape(n, 4)
    cells[:, 4:] = nanosec.astype("<u4").view(np.uint8).reshape(n, 4)
    return cells


@functools.cache
def transform_layout(*links: tuple[str, str]) -> TransformLayout:
    """The (cached) layout of a TFMessage with these (parent, child) links."""
    return TransformLayout(links)


def _link_layout(child: str) -> TransformLayout:
    link = link_of(child)
    return transform_layout((link.parent, link.child))


def tf_from_odometry(stamp_ns: int, odometry: np.ndarray) -> bytes:
    """/tf of the estimate: odom → base_link = the pose of an odometry vector (ODOM_* of ea_model.state)."""
    return _link_layout(BASE_FRAME).encode(stamp_ns, np.asarray(odometry)[ODOM_POSE])


def tf_from_ground_truth(stamp_ns: int, odometry: np.ndarray) -> bytes:
    """/tf of the truth: world → base_link_truth = the pose of the ground truth's odometry vector."""
    return _link_layout(TRUTH_FRAME).encode(stamp_ns, np.asarray(odometry)[ODOM_POSE])


def tf_from_setpoint(stamp_ns: int, setpoint: np.ndarray) -> bytes:
    """/tf of the reference: world → reference = the pose of a setpoint vector (SETPOINT_* of reference_state)."""
    return _link_layout(REFERENCE_FRAME).encode(stamp_ns, np.asarray(setpoint)[SETPOINT_POSE])


def tf_from_odometry_many(stamps_ns: np.ndarray, odometry: np.ndarray) -> np.ndarray:
    """(N, nbytes) uint8: row k = ``tf_from_odometry(stamps_ns[k], odometry[k])`` (odometry vectors as rows)."""
    return _link_layout(BASE_FRAME).encode_many(stamps_ns, np.asarray(odometry)[:, ODOM_POSE])


def tf_from_ground_truth_many(stamps_ns: np.ndarray, odometry: np.ndarray) -> np.ndarray:
    """(N, nbytes) uint8: row k = ``tf_from_ground_truth(stamps_ns[k], odometry[k])``."""
    return _link_layout(TRUTH_FRAME).encode_many(stamps_ns, np.asarray(odometry)[:, ODOM_POSE])


def tf_from_setpoint_many(stamps_ns: np.ndarray, setpoints: np.ndarray) -> np.ndarray:
    """(N, nbytes) uint8: row k = ``tf_from_setpoint(stamps_ns[k], setpoints[k])`` (setpoint vectors as rows)."""
    return _link_layout(REFERENCE_FRAME).encode_many(stamps_ns, np.asarray(setpoints)[:, SETPOINT_POSE])


@functools.cache
def tf_static_payload(stamp_ns: int = 0) -> bytes:
    """/tf_static: every static link of the frame tree (world → odom, identity), stamped ``stamp_ns`` (default 0:
    a static transform holds at every time; tf2 ignores its stamp)."""
    static = [(link.parent, link.child) for link in FRAME_TREE if link.static]
    return transform_layout(*static).encode(stamp_ns, np.tile(_IDENTITY_POSE, (len(static), 1)))


# --------------------------------------------------------------------------------------------------
# nav_msgs/msg/Path
# --------------------------------------------------------------------------------------------------


@functools.cache
def _path_element(start: int, frame_id: str) -> tuple[bytes, int, int, int]:
    """(template, stamp offset, pose offset, size) of a geometry_msgs/PoseStamped that starts at absolute
    offset ``start`` (only ``start`` mod 8 matters; the element ends 8-aligned)."""
    pad = _padding(start, 4)
    stamp_at = len(pad)
    body = bytearray(pad + bytes(8) + cdr_string(frame_id, "Path pose header.frame_id"))
    body += _padding(start + len(body), 8)
    pose_at = len(body)
    body += bytes(_POSE_BYTES)
    return bytes(body), stamp_at, pose_at, len(body)


def encode_path(stamp_ns: int, stamps_ns: np.ndarray, poses: np.ndarray, frame_id: str = WORLD_FRAME) -> bytes:
    """nav_msgs/msg/Path stamped ``stamp_ns`` in ``frame_id``: pose i stamped ``stamps_ns[i]`` at ``poses[i]``
    (translation xyz, rotation xyzw; shape (N, 7)), each pose's header in ``frame_id`` too.  Vectorized: the
    poses are written into a numpy buffer of repeated element templates."""
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    n = stamps.size
    values = np.ascontiguousarray(poses, dtype="<f8").reshape(-1)
    if values.size != n * POSE_SIZE:
        raise ValueError(f"encode_path: {n} stamps need poses of shape ({n}, {POSE_SIZE}), got {np.shape(poses)}")
    head = bytearray(_ENCAPSULATION + stamp_bytes(stamp_ns) + cdr_string(frame_id, "Path header.frame_id"))
    head += _padding(len(head), 4) + _U32.pack(n)
    if n == 0:
        return bytes(head)
    sec, nanosec = np.divmod(stamps, _NS_PER_S)
    if sec.min() < -(2**31) or sec.max() >= 2**31:
        raise ValueError(f"encode_path: stamp {int(stamps[(sec < -(2**31)) | (sec >= 2**31)][0])} ns does not fit "
                         "builtin_interfaces/Time (int32 seconds)")
    first, first_stamp, first_pose, first_size = _path_element(len(head), frame_id)
    rest, stamp_at, pose_at, size = _path_element(len(head) + first_size, frame_id)
    out = np.empty(first_size + (n - 1) * size, dtype=np.uint8)
    out[:first_size] = np.frombuffer(first, dtype=np.uint8)
    table = out[first_size:].reshape(n - 1, size)
    table[:] = np.frombuffer(rest, dtype=np.uint8)
    stamp_cells = np.empty((n, 8), dtype=np.uint8)
    stamp_cells[:, :4] = sec.astype("<i4").view(np.uint8).reshape(n, 4)
    stamp_cells[:, 4:] = nanosec.astype("<u4").view(np.uint8).reshape(n, 4)
    pose_cells = values.view(np.uint8).reshape(n, _POSE_BYTES)
    out[first_stamp:first_stamp + 8] = stamp_cells[0]
    out[first_pose:first_pose + _POSE_BYTES] = pose_cells[0]
    table[:, stamp_at:stamp_at + 8] = stamp_cells[1:]
    table[:, pose_at:pose_at + _POSE_BYTES] = pose_cells[1:]
    return bytes(head) + out.tobytes()
