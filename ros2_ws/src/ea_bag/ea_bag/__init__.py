"""ea_bag: rosbag2 (Jazzy) MCAP bags written and read without the rosbag2 C++ stack, and fast
fixed-layout CDR codecs for the node graph's 1 kHz topics.  ROS-free: importing it imports neither
rclpy nor any message package (the codecs' layouts come from the installed ``.msg`` files under
``AMENT_PREFIX_PATH``; a writer's schemas and type hashes from rosbags' Jazzy type store, loaded on
first use).

A bag is the directory layout that ``ros2 bag record -s mcap`` produces in Jazzy::

    <bag_dir>/metadata.yaml          rosbag2_bagfile_information, version 9
    <bag_dir>/<bag_dir.name>_0.mcap  MCAP, profile "ros2"

meant to be opened by ``ros2 bag info/play``, rosbags, Foxglove/Lichtblick and the ``mcap`` CLI like a
recorded bag (tested with mcap-python + mcap-ros2-support and with rosbags).  What is written, and
where it comes from:

* MCAP header: profile ``ros2``; library :data:`LIBRARY` (this package + mcap-python version).
* One Schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data = the full message
  definition (the type, then every type it uses after a line of 80 ``=`` and ``MSG: pkg/Type``), as
  rosbags generates it from its Jazzy type store (:func:`message_definition`).
* One Channel per topic: message encoding ``cdr``; metadata ``offered_qos_profiles`` (the YAML text
  rosbag2 Jazzy serializes with yaml-cpp: a block list of profiles with string policy names) and
  ``topic_type_hash`` (``RIHS01_<sha256 hex>``, see :func:`type_description_hash`).
* Messages: CDR payload (``rclpy.serialization.serialize_message`` or caller-supplied bytes), log time
  = receive time and publish time in nanoseconds, sequence 0 (as rosbag2 Jazzy writes it).  Payloads
  are canonicalized (:func:`canonical_cdr`: padding zeroed, over-estimated tail cut; field bytes
  untouched), except bytes written to a topic added with ``canonical=True`` (already canonical, e.g.
  from :class:`FixedLayout`) and everything with ``canonicalize_payloads=False``.
* Metadata records: ``rosbag2`` with key ``serialized_metadata`` (the YAML of the bag metadata, as the
  Jazzy MCAP storage plugin writes right after opening and right before closing), and the run's
  resolved configuration under :data:`RUN_CONFIG_METADATA_NAME` (``ea_run_config``), a flat
  str -> str map, plus anything added with :meth:`BagWriter.add_metadata`.
* Chunks: zstd-compressed (level :data:`DEFAULT_COMPRESSION_LEVEL`), :data:`DEFAULT_CHUNK_SIZE` (512 KiB
  uncompressed) each, with chunk CRCs, message indexes and a full summary (schemas, channels, statistics,
  chunk and metadata indexes): the records mcap-python's writer writes, by :class:`ea_bag.mcap_writer.McapWriter`
  (byte for byte mcap-python's for the same calls, with a bulk path: :meth:`BagWriter.write_batch`).
* ``metadata.yaml`` is written when the bag is closed (like rosbag2), in yaml-cpp's block style.

Crash behaviour: records reach the operating system as soon as a chunk is complete, so a writer
that dies loses at most the chunk being filled (call :meth:`BagWriter.flush` to close a chunk
earlier), plus the schema/channel of any topic that had no message in a complete chunk yet, and
leaves a file without summary/footer and a directory without ``metadata.yaml``.  Such a file is read
up to the last complete chunk by :func:`read_bag_once` / :func:`read_bag` with
``tolerate_truncation=True``, and :func:`recover_bag` rewrites a complete file from it.

Determinism: nothing time- or host-dependent is written, so the same sequence of calls gives
byte-identical ``.mcap`` and ``metadata.yaml`` files for a fixed library string and fixed
mcap/zstandard versions.

Reading: :func:`read_bag_once` (one pass: completeness, metadata, counts, types, raw payloads of the
wanted topics) with :mod:`ea_bag.arrays` / :mod:`ea_bag.codec` to turn payloads into arrays;
:func:`read_bag` for decoded mcap-ros2-support objects.
"""

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the names, for type checkers and readers; at run time they load on first use (below)
    from ea_bag.arrays import diagnostics_arrays, topic_arrays
    from ea_bag.canonical import canonical_cdr
    from ea_bag.codec import (
        DIAGNOSTICS_TYPE,
        FixedLayout,
        clock_layout,
        decode_diagnostics,
        decode_diagnostics_many,
        encode_diagnostics,
        encode_diagnostics_many,
        imu_layout,
        odometry_layout,
        pose_with_covariance_layout,
        trajectory_point_layout,
        twist_with_covariance_layout,
        wrench_layout,
    )
    from ea_bag.constants import (
        DEFAULT_CHUNK_SIZE,
        DEFAULT_COMPRESSION_LEVEL,
        LIBRARY,
        ROSBAG2_METADATA_NAME,
        RUN_CONFIG_METADATA_NAME,
    )
    from ea_bag.errors import BagError, BagExistsError, BagNotWritableError, PayloadLayoutError
    from ea_bag.interfaces import message_definition, type_description_hash
    from ea_bag.read import (
        BagContents,
        bag_is_complete,
        read_bag,
        read_bag_metadata,
        read_bag_once,
        topic_message_counts,
    )
    from ea_bag.recover import recover_bag
    from ea_bag.write import DEFAULT_QOS_PROFILE, BagWriter, TopicBatch

#: Public name -> the module that defines it. Importing ``ea_bag`` (or one of its light modules, e.g.
#: ``ea_bag.errors`` in every node) loads nothing else: mcap, zstandard and the codecs load when a name is used.
_WHERE = {
    "diagnostics_arrays": "ea_bag.arrays",
    "topic_arrays": "ea_bag.arrays",
    "canonical_cdr": "ea_bag.canonical",
    "DIAGNOSTICS_TYPE": "ea_bag.codec",
    "FixedLayout": "ea_bag.codec",
    "clock_layout": "ea_bag.codec",
    "decode_diagnostics": "ea_bag.codec",
    "decode_diagnostics_many": "ea_bag.codec",
    "encode_diagnostics": "ea_bag.codec",
    "encode_diagnostics_many": "ea_bag.codec",
    "imu_layout": "ea_bag.codec",
    "odometry_layout": "ea_bag.codec",
    "pose_with_covariance_layout": "ea_bag.codec",
    "trajectory_point_layout": "ea_bag.codec",
    "twist_with_covariance_layout": "ea_bag.codec",
    "wrench_layout": "ea_bag.codec",
    "DEFAULT_CHUNK_SIZE": "ea_bag.constants",
    "DEFAULT_COMPRESSION_LEVEL": "ea_bag.constants",
    "LIBRARY": "ea_bag.constants",
    "ROSBAG2_METADATA_NAME": "ea_bag.constants",
    "RUN_CONFIG_METADATA_NAME": "ea_bag.constants",
    "BagError": "ea_bag.errors",
    "BagExistsError": "ea_bag.errors",
    "BagNotWritableError": "ea_bag.errors",
    "PayloadLayoutError": "ea_bag.errors",
    "message_definition": "ea_bag.interfaces",
    "type_description_hash": "ea_bag.interfaces",
    "BagContents": "ea_bag.read",
    "bag_is_complete": "ea_bag.read",
    "read_bag": "ea_bag.read",
    "read_bag_metadata": "ea_bag.read",
    "read_bag_once": "ea_bag.read",
    "topic_message_counts": "ea_bag.read",
    "recover_bag": "ea_bag.recover",
    "DEFAULT_QOS_PROFILE": "ea_bag.write",
    "BagWriter": "ea_bag.write",
    "TopicBatch": "ea_bag.write",
}


def __getattr__(name: str) -> object:
    """PEP 562: the public names load their module on first use."""
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'ea_bag' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_COMPRESSION_LEVEL",
    "DEFAULT_QOS_PROFILE",
    "DIAGNOSTICS_TYPE",
    "LIBRARY",
    "ROSBAG2_METADATA_NAME",
    "RUN_CONFIG_METADATA_NAME",
    "BagContents",
    "BagError",
    "BagExistsError",
    "BagNotWritableError",
    "BagWriter",
    "FixedLayout",
    "PayloadLayoutError",
    "TopicBatch",
    "bag_is_complete",
    "canonical_cdr",
    "clock_layout",
    "decode_diagnostics",
    "decode_diagnostics_many",
    "diagnostics_arrays",
    "encode_diagnostics",
    "encode_diagnostics_many",
    "imu_layout",
    "message_definition",
    "odometry_layout",
    "pose_with_covariance_layout",
    "read_bag",
    "read_bag_metadata",
    "read_bag_once",
    "recover_bag",
    "topic_arrays",
    "topic_message_counts",
    "trajectory_point_layout",
    "twist_with_covariance_layout",
    "type_description_hash",
    "wrench_layout",
]
