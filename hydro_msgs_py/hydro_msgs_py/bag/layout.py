"""The rosbag2 (Jazzy) layout our bags keep: names, versions, encodings, and BagError."""

from __future__ import annotations

from typing import Final

from mcap.writer import CompressionType

ROS_DISTRO: Final = "jazzy"
METADATA_VERSION: Final = 9
"""rosbag2_bagfile_information version that Jazzy writes."""

STORAGE_ID: Final = "mcap"
SERIALIZATION_FORMAT: Final = "cdr"
SCHEMA_ENCODING: Final = "ros2msg"
METADATA_FILE: Final = "metadata.yaml"
ROSBAG2_RECORD: Final = "rosbag2"
"""Name of the MCAP metadata record in which rosbag2 stores the serialized bag metadata."""

CHUNK_SIZE: Final = 256 * 1024
"""Default chunk size [bytes]: at most this much is lost when a run dies mid-chunk."""

FLUSH_INTERVAL_S: Final = 1.0
"""Default longest wall-clock time [s] between two chunks reaching the disk."""

COMPRESSION: Final = {
    None: CompressionType.NONE,
    "none": CompressionType.NONE,
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
}
"""MCAP chunk compressions by rosbag2's name (None or 'none': uncompressed)."""

COMPRESSIONS: Final = ("none", "lz4", "zstd")
"""The choices of ``--compression``."""

DEFAULT_COMPRESSION: Final = "zstd"
"""``--compression``'s default (bags/README.md, "Compression")."""


class BagError(RuntimeError):
    """A bag cannot be written, read or repaired; the message says which and why."""


class BagWriteError(BagError):
    """The bag's storage refused a write (a full disk): the bag holds what its last seal
    wrote; ``errno`` is the OSError's (errno.ENOSPC for a full disk)."""

    def __init__(self, message: str, errno: int | None) -> None:
        super().__init__(message)
        self.errno = errno
