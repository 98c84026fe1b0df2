"""Names and sizes fixed by the bag format (shared by the writer, the readers and recovery)."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _dist_version


def _pkg_version(dist: str) -> str:
    """Installed version of a distribution ("0" if it is not installed as one)."""
    try:
        return _dist_version(dist)
    except PackageNotFoundError:  # pragma: no cover - depends on the installation
        return "0"


#: MCAP header ``library`` field.  Fixed per installation (part of the byte-identity guarantee).
LIBRARY = f"ea_bag/1 (mcap-python/{_pkg_version('mcap')})"
#: Uncompressed chunk size. 512 KiB: a crash loses at most this much of the newest messages, while
#: zstd still gets ~10x on odometry/IMU streams (mcap-cpp, i.e. ros2 bag record, uses 768 KiB).
DEFAULT_CHUNK_SIZE = 512 * 1024
#: zstd level of the chunks. Level 1 compresses a flight's chunks 1.8x faster than mcap-python's level 3 to within
#: 1 % of its size (2.70 vs 2.71x on a 20 s flight: float noise does not compress further).
DEFAULT_COMPRESSION_LEVEL = 1
#: MCAP metadata record holding the run's resolved configuration.
RUN_CONFIG_METADATA_NAME = "ea_run_config"
#: MCAP metadata record the rosbag2 MCAP storage plugin writes (key ``serialized_metadata``).
ROSBAG2_METADATA_NAME = "rosbag2"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
