"""rosbag2_bagfile_information (version 9): its schema, and metadata.yaml written and read.

The same mapping goes to metadata.yaml and, serialized, to the MCAP ``rosbag2`` metadata record,
as rosbag2_storage_mcap writes it on close; both are ``yaml.safe_dump`` text (bags/README.md
says what was checked).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, TypedDict, cast

import yaml

from hydro_msgs_py.bag.layout import (
    METADATA_FILE,
    METADATA_VERSION,
    ROS_DISTRO,
    SERIALIZATION_FORMAT,
    STORAGE_ID,
    BagError,
)

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

_INFINITE: Final = {"sec": 9223372036, "nsec": 854775807}
"""RMW_DURATION_INFINITE as rosbag2 writes it: what an rmw reports for a default duration."""
NO_TIME: Final = 2**63 - 1
"""starting_time rosbag2 writes for a bag without messages (nanoseconds::max)."""


class Duration(TypedDict):
    sec: int
    nsec: int


class QosProfile(TypedDict):
    """One offered QoS profile, policy names as rmw_qos_*_to_str spells them."""

    history: str
    depth: int
    reliability: str
    durability: str
    deadline: Duration
    lifespan: Duration
    liveliness: str
    liveliness_lease_duration: Duration
    avoid_ros_namespace_conventions: bool


class TopicMetadata(TypedDict):
    name: str
    type: str
    serialization_format: str
    offered_qos_profiles: list[QosProfile]
    type_description_hash: str


class TopicInformation(TypedDict):
    topic_metadata: TopicMetadata
    message_count: int


class Nanoseconds(TypedDict):
    nanoseconds: int


class TimePoint(TypedDict):
    nanoseconds_since_epoch: int


class FileInformation(TypedDict):
    path: str
    starting_time: TimePoint
    duration: Nanoseconds
    message_count: int


class BagInfo(TypedDict):
    """rosbag2_bagfile_information, version 9, in the field order Jazzy writes."""

    version: int
    storage_identifier: str
    duration: Nanoseconds
    starting_time: TimePoint
    message_count: int
    topics_with_message_count: list[TopicInformation]
    compression_format: str
    compression_mode: str
    relative_file_paths: list[str]
    files: list[FileInformation]
    custom_data: dict[str, str] | None
    ros_distro: str


def _duration(nanoseconds: int) -> Duration:
    if nanoseconds <= 0 or nanoseconds >= _INFINITE["sec"] * 10**9 + _INFINITE["nsec"]:
        return Duration(sec=_INFINITE["sec"], nsec=_INFINITE["nsec"])
    sec, nsec = divmod(nanoseconds, 10**9)
    return Duration(sec=sec, nsec=nsec)


def qos_profile(profile: QoSProfile) -> QosProfile:
    """A QoS profile in metadata version 9 form.

    Args:
        profile: An rclpy QoS profile.

    Returns:
        Its policies lower-cased by name; a zero or infinite duration as RMW_DURATION_INFINITE.
    """
    return QosProfile(
        history=profile.history.name.lower(),
        depth=int(profile.depth),
        reliability=profile.reliability.name.lower(),
        durability=profile.durability.name.lower(),
        deadline=_duration(profile.deadline.nanoseconds),
        lifespan=_duration(profile.lifespan.nanoseconds),
        liveliness=profile.liveliness.name.lower(),
        liveliness_lease_duration=_duration(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


@dataclass
class Topic:
    """A topic of the bag: its channel and how many messages it has."""

    name: str
    type_name: str
    qos: list[QosProfile]
    type_hash: str
    channel_id: int
    count: int = 0


@dataclass
class Counts:
    """Messages per topic and the range of their log times."""

    per_topic: dict[str, int] = field(default_factory=dict)
    start: int = NO_TIME
    end: int = 0

    @property
    def total(self) -> int:
        return sum(self.per_topic.values())

    def total_span(self) -> int:
        """end - start [ns], 0 before the first message.

        Returns:
            The span of the log times [ns].
        """
        return self.end - self.start if self.end >= self.start else 0


def bag_info(files: str | Sequence[tuple[str, Counts]], topics: Sequence[Topic],
             counts: Counts) -> BagInfo:
    """The bag's rosbag2_bagfile_information.

    Args:
        files: the storage file's name (one file holding ``counts``), or each storage file's
            name and counts, in order (a split bag).
        topics: the bag's topics.
        counts: the whole bag's counts.

    Returns:
        The information, as metadata.yaml holds it.
    """
    listed = [(files, counts)] if isinstance(files, str) else list(files)
    start = counts.start if counts.total else NO_TIME
    span = counts.end - counts.start if counts.total else 0
    return BagInfo(  # no object twice: safe_dump would write it as a YAML anchor and alias
        version=METADATA_VERSION,
        storage_identifier=STORAGE_ID,
        duration=Nanoseconds(nanoseconds=span),
        starting_time=TimePoint(nanoseconds_since_epoch=start),
        message_count=counts.total,
        topics_with_message_count=[
            TopicInformation(
                topic_metadata=TopicMetadata(
                    name=t.name,
                    type=t.type_name,
                    serialization_format=SERIALIZATION_FORMAT,
                    offered_qos_profiles=t.qos,
                    type_description_hash=t.type_hash,
                ),
                message_count=counts.per_topic.get(t.name, 0),
            )
            for t in topics
        ],
        compression_format="",
        compression_mode="",
        relative_file_paths=[name for name, _ in listed],
        files=[
            FileInformation(
                path=name,
                starting_time=TimePoint(
                    nanoseconds_since_epoch=held.start if held.total else NO_TIME),
                duration=Nanoseconds(nanoseconds=held.end - held.start if held.total else 0),
                message_count=held.total,
            )
            for name, held in listed
        ],
        custom_data=None,
        ros_distro=ROS_DISTRO,
    )


_SAFE_DUMPER: Final = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
"""yaml.safe_dump's dumper with libyaml's emitter where PyYAML has it: the same text
(tests/msgs/test_bag.py compares), ~1.5 ms for a bag's metadata instead of ~10 (the recorder
writes metadata.yaml up to once a second, in its executor's thread)."""


def dump(value: Any) -> str:
    """yaml.safe_dump text of ``value`` (block style, keys in their order, no final newline).

    Args:
        value: Plain data (mappings, lists, strings, numbers, booleans, None).

    Returns:
        The YAML text.

    Raises:
        yaml.representer.RepresenterError: a value safe_dump cannot represent.
    """
    return yaml.dump(value, Dumper=_SAFE_DUMPER, sort_keys=False,
                     default_flow_style=False).rstrip("\n")


def metadata_file_text(info: BagInfo) -> str:
    """The text of metadata.yaml.

    Args:
        info: The bag's rosbag2_bagfile_information.

    Returns:
        The YAML text, under ``rosbag2_bagfile_information``, with a final newline.
    """
    return dump({"rosbag2_bagfile_information": info}) + "\n"


def write_metadata_file(directory: Path, info: BagInfo) -> None:
    """Replace metadata.yaml atomically: a reader never sees half a file.

    Args:
        directory: The bag directory.
        info: The bag's rosbag2_bagfile_information.

    Raises:
        OSError: the temporary file cannot be written or renamed.
    """
    temporary = directory / f".{METADATA_FILE}.tmp"
    temporary.write_text(metadata_file_text(info), encoding="utf-8")
    os.replace(temporary, directory / METADATA_FILE)


def read_bag_info(directory: Path) -> BagInfo:
    """The rosbag2_bagfile_information of metadata.yaml (BagError naming ``hydro repair``).

    Args:
        directory: The bag directory.

    Returns:
        The mapping under ``rosbag2_bagfile_information``, not validated further.

    Raises:
        BagError: a metadata.yaml that is missing, not YAML, or without that mapping.
    """
    try:
        info = yaml.safe_load((directory / METADATA_FILE).read_text(encoding="utf-8"))
        found = info["rosbag2_bagfile_information"]
        if not isinstance(found, dict):
            raise TypeError("rosbag2_bagfile_information is not a mapping")
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(
            f"{directory}: no readable {METADATA_FILE} ({exc}); run `hydro repair "
            f"{directory}`"
        ) from None
    return cast(BagInfo, found)


def bag_files(directory: Path) -> list[Path]:
    """The storage files metadata.yaml lists.

    Args:
        directory: The bag directory.

    Returns:
        The paths in ``directory`` of the files in ``relative_file_paths``, in that order.

    Raises:
        BagError: a metadata.yaml that cannot be read or lists no storage files; the message
            names ``hydro repair``.
    """
    try:
        names = read_bag_info(directory)["relative_file_paths"]
        return [directory / Path(name).name for name in names]
    except (KeyError, TypeError) as exc:
        raise BagError(f"{directory}: {METADATA_FILE} lists no storage files ({exc}); run "
                       f"`hydro repair {directory}`") from None
