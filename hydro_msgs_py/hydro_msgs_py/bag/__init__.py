"""rosbag2 (Jazzy) compatible MCAP bags, written and read without rosbag2.

A bag is a directory holding ``<name>_0.mcap`` and ``metadata.yaml``, laid out as Jazzy's
``ros2 bag record -s mcap`` lays them out, so that ros2 bag, rosbags, Foxglove and PlotJuggler
read it without our code (bags/README.md, "The layout of a bag").
"""

from hydro_msgs_py.bag.cdr_size import serialize
from hydro_msgs_py.bag.definitions import message_definition, type_description_hash
from hydro_msgs_py.bag.layout import (
    CHUNK_SIZE,
    FLUSH_INTERVAL_S,
    METADATA_FILE,
    METADATA_VERSION,
    ROS_DISTRO,
    ROSBAG2_RECORD,
    SCHEMA_ENCODING,
    SERIALIZATION_FORMAT,
    STORAGE_ID,
    BagError,
    BagWriteError,
)
from hydro_msgs_py.bag.reader import (
    BagAttachment,
    BagMessage,
    BagView,
    read_attachments,
    read_bag,
    read_files,
    read_messages,
    read_metadata,
    read_topics,
    verify_bag,
)
from hydro_msgs_py.bag.repair import repair_bag
from hydro_msgs_py.bag.writer import BagWriter

__all__ = [
    "CHUNK_SIZE",
    "FLUSH_INTERVAL_S",
    "METADATA_FILE",
    "METADATA_VERSION",
    "ROSBAG2_RECORD",
    "ROS_DISTRO",
    "SCHEMA_ENCODING",
    "SERIALIZATION_FORMAT",
    "STORAGE_ID",
    "BagAttachment",
    "BagError",
    "BagMessage",
    "BagView",
    "BagWriteError",
    "BagWriter",
    "message_definition",
    "read_attachments",
    "read_bag",
    "read_files",
    "read_messages",
    "read_metadata",
    "read_topics",
    "repair_bag",
    "serialize",
    "type_description_hash",
    "verify_bag",
]
