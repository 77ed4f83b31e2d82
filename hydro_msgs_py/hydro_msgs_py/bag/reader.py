"""The one reader of our bags: messages (CDR bytes and decoded), metadata records, attachments.

Every message is decoded from the bag's own schema (mcap_ros2), so no interface package is
needed to read a bag. A file that is not a finished MCAP (a recorder killed inside a write), or
fails a CRC (hydro_msgs_py.bag.integrity), raises BagError naming ``hydro repair``.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any, NamedTuple

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from hydro_msgs_py.bag.integrity import verify
from hydro_msgs_py.bag.layout import BagError
from hydro_msgs_py.bag.rosbag2_metadata import bag_files, read_bag_info


class BagMessage(NamedTuple):
    """One message of a bag: the decoded message and the CDR bytes it was recorded as."""

    topic: str
    type_name: str
    log_time_ns: int
    message: Any
    publish_time_ns: int
    data: bytes


class BagAttachment(NamedTuple):
    """One MCAP attachment of a bag (the scenario's parameter file, say)."""

    name: str
    media_type: str
    data: bytes


def _unreadable(path: Path, exc: BaseException) -> BagError:
    return BagError(f"{path}: not a readable MCAP file ({exc}); run `hydro repair "
                    f"{path.parent}`")


def _open_reader(path: Path, stream: IO[bytes]) -> Any:
    try:
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        reader.get_summary()
    except Exception as exc:  # noqa: BLE001 - any failure here means the file is unfinished
        raise _unreadable(path, exc) from None
    verify(path)
    return reader


def verify_bag(directory: str | Path) -> None:
    """Raise BagError (one line) unless every storage file of the bag is a finished MCAP file
    whose chunk, data section and summary CRCs all hold (OSError if one cannot be opened)."""
    for path in bag_files(Path(directory)):
        with path.open("rb") as stream:
            _open_reader(path, stream)


def read_messages(
    directory: str | Path, topics: Iterable[str] | None = None
) -> Iterator[BagMessage]:
    """Yield the messages of a bag in log-time order.

    topics: only these topics (all when None). Raises BagError (one line) for a bag that cannot
    be read, or a message that cannot be decoded; OSError for a storage file that cannot be
    opened.
    """
    wanted = None if topics is None else list(topics)
    for path in bag_files(Path(directory)):
        with path.open("rb") as stream:
            reader = _open_reader(path, stream)
            try:
                for schema, channel, message, decoded in reader.iter_decoded_messages(
                    topics=wanted, log_time_order=True
                ):
                    yield BagMessage(channel.topic, schema.name if schema is not None else "",
                                     message.log_time, decoded, message.publish_time,
                                     bytes(message.data))
            except BagError:
                raise
            except Exception as exc:  # noqa: BLE001 - a record or message that does not decode
                raise _unreadable(path, exc) from None


def read_metadata(directory: str | Path) -> dict[str, dict[str, str]]:
    """Return the bag's MCAP metadata records, name -> key/value (rosbag2's own included)."""
    records: dict[str, dict[str, str]] = {}
    for path in bag_files(Path(directory)):
        with path.open("rb") as stream:
            for record in _open_reader(path, stream).iter_metadata():
                records[record.name] = dict(record.metadata)
    return records


def read_attachments(directory: str | Path) -> list[BagAttachment]:
    """Return the bag's MCAP attachments, in file order."""
    found: list[BagAttachment] = []
    for path in bag_files(Path(directory)):
        with path.open("rb") as stream:
            for a in _open_reader(path, stream).iter_attachments():
                found.append(BagAttachment(a.name, a.media_type, bytes(a.data)))
    return found


def read_topics(directory: str | Path) -> dict[str, str]:
    """Topic -> type name ('sensor_msgs/msg/JointState'), as metadata.yaml lists them."""
    info = read_bag_info(Path(directory))
    try:
        return {t["topic_metadata"]["name"]: t["topic_metadata"]["type"]
                for t in info["topics_with_message_count"]}
    except (KeyError, TypeError) as exc:
        raise BagError(f"{directory}: a topic of metadata.yaml lacks {exc}; run `hydro repair "
                       f"{directory}`") from None
