"""The types of a bag's metadata: ``metadata.yaml`` (rosbag2_bagfile_information, version 9) and its QoS offers.

The same shapes rosbags types its rosbag2 metadata with (``rosbags.rosbag2.metadata``), as this package
writes them (:class:`ea_bag.write.BagWriter`): the mapping :class:`BagMetadata` is dumped in field order, in
yaml-cpp's block style, to ``metadata.yaml`` and to the ``rosbag2`` MCAP metadata record. QoS policies are
written by rmw name (``reliable``, ``volatile`` ...), as rosbag2 Jazzy writes version 9.
"""

from __future__ import annotations

from typing import TypedDict


class QosTime(TypedDict):
    """A QoS duration (deadline, lifespan, liveliness lease): seconds and nanoseconds."""

    sec: int
    nsec: int


class QosProfile(TypedDict):
    """One offered QoS profile of a topic's publisher, every key rosbag2 records."""

    history: str
    depth: int
    reliability: str
    durability: str
    deadline: QosTime
    lifespan: QosTime
    liveliness: str
    liveliness_lease_duration: QosTime
    avoid_ros_namespace_conventions: bool


class Duration(TypedDict):
    """A bag's (or file's) duration."""

    nanoseconds: int


class StartingTime(TypedDict):
    """A bag's (or file's) starting time."""

    nanoseconds_since_epoch: int


class TopicMetadata(TypedDict):
    """One topic of a bag: name, type, serialization, the offers of its publishers and its type hash."""

    name: str
    type: str
    serialization_format: str
    offered_qos_profiles: list[QosProfile]
    type_description_hash: str


class TopicWithMessageCount(TypedDict):
    """A topic and how many of its messages the bag holds."""

    topic_metadata: TopicMetadata
    message_count: int


class FileInformation(TypedDict):
    """One storage file of a bag."""

    path: str
    starting_time: StartingTime
    duration: Duration
    message_count: int


class BagMetadata(TypedDict):
    """rosbag2_bagfile_information (version 9): the content of a bag's ``metadata.yaml``, in its key order."""

    version: int
    storage_identifier: str
    duration: Duration
    starting_time: StartingTime
    message_count: int
    topics_with_message_count: list[TopicWithMessageCount]
    compression_format: str
    compression_mode: str
    relative_file_paths: list[str]
    files: list[FileInformation]
    custom_data: dict[str, str] | None
    ros_distro: str


class MetadataFile(TypedDict):
    """The whole ``metadata.yaml``: the bag's information under its one key."""

    rosbag2_bagfile_information: BagMetadata
