"""The one reader of our bags: one pass through each storage file gives everything in it.

:func:`read_bag` opens each file once, walks it once checking every CRC
(hydro_msgs_py.bag.integrity) and returns a :class:`BagView`: summary, metadata records,
attachments and messages, decoded from the bag's own schemas. bags/README.md describes a bag.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from operator import attrgetter
from pathlib import Path
from typing import IO, Any, NamedTuple

from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.summary import Summary
from mcap_ros2.decoder import DecoderFactory

from hydro_msgs_py.bag.integrity import Scan, check, walk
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


@dataclass(frozen=True)
class BagView:
    """What one pass through a bag's storage files found.

    files: the storage files, in the order read; summaries: each file's MCAP summary (None
    for a file without one); metadata: the MCAP metadata records, name -> key/value
    (rosbag2's own included; a later file's record of a name wins); attachments: in file
    order, each once (a split bag's files repeat those added before them); messages: those
    of the topics asked for, in log-time order within each file, the files one after
    another; by_topic: the same messages by topic, each in that order.
    """

    files: tuple[Path, ...]
    summaries: tuple[Summary | None, ...]
    metadata: dict[str, dict[str, str]]
    attachments: tuple[BagAttachment, ...]
    messages: tuple[BagMessage, ...]
    by_topic: Mapping[str, tuple[BagMessage, ...]]

    def topic(self, name: str) -> tuple[BagMessage, ...]:
        """The messages of topic ``name`` (none when the bag has none or they were not read).

        Args:
            name: The topic name.

        Returns:
            The topic's messages in the view's order; () when there are none.
        """
        return self.by_topic.get(name, ())


def _unreadable(path: Path, exc: BaseException) -> BagError:
    return BagError(f"{path}: not a readable MCAP file ({exc}); run `hydro repair "
                    f"{path.parent}`")


class _File:
    """One storage file's records, gathered in one walk."""

    def __init__(self) -> None:
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.messages: list[Message] = []
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[BagAttachment] = []

    def add(self, record: Any) -> None:
        if isinstance(record, Message):
            self.messages.append(record)
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            self.attachments.append(BagAttachment(record.name, record.media_type,
                                                  bytes(record.data)))

    def decoded(self, path: Path, wanted: frozenset[str] | None) -> list[BagMessage]:
        """The messages of the ``wanted`` topics (all: None), decoded, in log-time order (file
        order among equal log times, as the mcap reader orders them)."""
        factory = DecoderFactory()
        decoders: dict[int, Any] = {}
        out: list[BagMessage] = []
        try:
            for message in sorted(self.messages, key=attrgetter("log_time")):
                channel = self.channels[message.channel_id]
                if wanted is not None and channel.topic not in wanted:
                    continue
                schema = self.schemas.get(channel.schema_id)
                decoder = decoders.get(channel.id)
                if decoder is None:
                    decoder = factory.decoder_for(channel.message_encoding, schema)
                    if decoder is None:
                        raise BagError(f"no decoder for encoding {channel.message_encoding!r}")
                    decoders[channel.id] = decoder
                out.append(BagMessage(channel.topic, schema.name if schema is not None else "",
                                      message.log_time, decoder(message.data),
                                      message.publish_time, bytes(message.data)))
        except Exception as exc:  # noqa: BLE001 - a record or message that does not decode
            raise _unreadable(path, exc) from None
        return out


def _read_file(path: Path, stream: IO[bytes], wanted: frozenset[str] | None
               ) -> tuple[Summary | None, _File, list[BagMessage]]:
    try:
        summary = make_reader(stream, validate_crcs=True).get_summary()
    except Exception as exc:  # noqa: BLE001 - any failure here means the file is unfinished
        raise _unreadable(path, exc) from None
    offsets = [] if summary is None else [i.chunk_start_offset for i in summary.chunk_indexes]
    stream.seek(0, 2)
    result = Scan(size=stream.tell())
    stream.seek(0)
    items = list(walk(stream, result, messages=wanted != frozenset(), chunk_offsets=offsets))
    check(path, result)  # nothing of a file that is not intact is read
    found = _File()
    for _, record in items:
        found.add(record)
    return summary, found, found.decoded(path, wanted)


def read_files(paths: Sequence[Path], topics: Iterable[str] | None = None) -> BagView:
    """One pass through each of a bag's storage files.

    Args:
        paths: the MCAP files, in their order (a split bag has several).
        topics: decode only these topics' messages (all when None; none when empty, which
            still checks every CRC).

    Returns:
        The view of the files.

    Raises:
        BagError: one line, naming ``hydro repair``, for a file that is not a finished MCAP
            file, fails a CRC, or holds a message that does not decode.
        OSError: a file cannot be opened.
    """
    wanted = None if topics is None else frozenset(topics)
    summaries: list[Summary | None] = []
    metadata: dict[str, dict[str, str]] = {}
    attachments: list[BagAttachment] = []
    messages: list[BagMessage] = []
    for path in paths:
        with path.open("rb") as stream:
            summary, found, decoded = _read_file(path, stream, wanted)
        summaries.append(summary)
        metadata.update(found.metadata)
        attachments.extend(a for a in found.attachments if a not in attachments)
        messages.extend(decoded)
    by_topic: dict[str, list[BagMessage]] = {}
    for message in messages:
        by_topic.setdefault(message.topic, []).append(message)
    return BagView(tuple(paths), tuple(summaries), metadata, tuple(attachments),
                   tuple(messages), {t: tuple(m) for t, m in by_topic.items()})


def read_bag(directory: str | Path, topics: Iterable[str] | None = None) -> BagView:
    """One pass through the storage files a bag's metadata.yaml lists (see :func:`read_files`).

    Args:
        directory: the bag directory.
        topics: as for :func:`read_files`.

    Returns:
        The view of the bag.

    Raises:
        BagError: as :func:`read_files`; also for a metadata.yaml that cannot be read.
        OSError: a storage file cannot be opened.
    """
    return read_files(bag_files(Path(directory)), topics)


def verify_bag(directory: str | Path) -> None:
    """Check that every storage file of the bag is a finished MCAP file whose chunk, data
    section and summary CRCs all hold.

    Args:
        directory: The bag directory.

    Raises:
        BagError: a storage file that is not intact, or a metadata.yaml that cannot be read.
        OSError: a storage file cannot be opened.
    """
    read_bag(directory, topics=())


def read_messages(
    directory: str | Path, topics: Iterable[str] | None = None
) -> Iterator[BagMessage]:
    """Yield the messages of a bag in log-time order (each file's, the files in order).

    Args:
        directory: The bag directory.
        topics: Only these topics' messages (all when None).

    Yields:
        Each message as a BagMessage.

    Raises:
        BagError: as :func:`read_bag`, before the first message.
        OSError: a storage file cannot be opened.
    """
    yield from read_bag(directory, topics).messages


def read_metadata(directory: str | Path) -> dict[str, dict[str, str]]:
    """Return the bag's MCAP metadata records, name -> key/value (rosbag2's own included).

    Args:
        directory: The bag directory.

    Returns:
        Record name -> its key/value mapping (a later file's record of a name wins).

    Raises:
        BagError: as :func:`read_bag`.
        OSError: a storage file cannot be opened.
    """
    return read_bag(directory, topics=()).metadata


def read_attachments(directory: str | Path) -> list[BagAttachment]:
    """Return the bag's MCAP attachments, in file order.

    Args:
        directory: The bag directory.

    Returns:
        Each attachment once, as a BagAttachment.

    Raises:
        BagError: as :func:`read_bag`.
        OSError: a storage file cannot be opened.
    """
    return list(read_bag(directory, topics=()).attachments)


def read_topics(directory: str | Path) -> dict[str, str]:
    """Topic -> type name ('sensor_msgs/msg/JointState'), as metadata.yaml lists them.

    The storage files are not opened.

    Args:
        directory: The bag directory.

    Returns:
        Topic name -> type name.

    Raises:
        BagError: a metadata.yaml that cannot be read, or a topic entry without its name or
            type; the message names ``hydro repair``.
    """
    info = read_bag_info(Path(directory))
    try:
        return {t["topic_metadata"]["name"]: t["topic_metadata"]["type"]
                for t in info["topics_with_message_count"]}
    except (KeyError, TypeError) as exc:
        raise BagError(f"{directory}: a topic of metadata.yaml lacks {exc}; run `hydro repair "
                       f"{directory}`") from None
