"""rosbag2 (Jazzy) compatible MCAP bags, written and read without rosbag2.

A bag is a directory holding ``<name>_0.mcap`` and ``metadata.yaml``, laid out as Jazzy's
``ros2 bag record -s mcap`` lays them out, so that ``ros2 bag``, rosbags, Foxglove and
PlotJuggler read our bags without our code:

- MCAP profile ``ros2``; one schema per message type, encoding ``ros2msg``, holding the full
  .msg text with its dependencies (rosbag2_storage_mcap's message_definition_cache: each
  dependency, depth first in sorted order, after a line of 80 '=' and ``MSG: pkg/Type``);
  channels with message encoding ``cdr`` and metadata ``offered_qos_profiles`` (the YAML
  rosbag2 writes) and ``topic_type_hash`` (RIHS01); a ``rosbag2`` metadata record holding the
  serialized bag metadata, as rosbag2_storage_mcap writes it on close.
- ``metadata.yaml``: rosbag2_bagfile_information version 9, laid out as yaml-cpp emits it.

Messages are written as the CDR bytes they arrived in (a raw subscription, or
:func:`serialize` for a message built in-process): nothing is decoded and encoded again.
rclpy.serialization.serialize_message alone is not enough: it returns rmw's estimated buffer
size, not the serialized length, so a message with an empty float64 array carries up to 8
uninitialised trailing bytes. ROS and mcap_ros2 ignore them; rosbags refuses the message
("CDR message size mismatch"). :func:`serialize` cuts them off; DDS delivers the exact length.

Crash safety: a run that dies must leave a bag that opens. The writer closes a chunk when it
reaches ``chunk_size`` bytes and at least every ``flush_interval_s`` seconds; each chunk goes
to the file in one write together with a provisional summary (the chunk indexes, statistics
and footer of what is on disk, overwritten by the next chunk's), and metadata.yaml (written
before, renamed in right after) counts the same messages. A process killed between chunks
leaves a complete, indexed MCAP file that rosbags, the mcap reader and mcap_ros2 open as it
is, with the counts of metadata.yaml (an unindexed file would not do: rosbags reads one only
if its log times are in file order, and a late message breaks that). A process killed inside
that one write leaves a torn file, which ``hydro repair BAG`` (:func:`repair_bag`) turns
back into a complete bag, losing only the chunk being written. This protects against the
death of the process, not of the machine (the writer never calls fsync).
"""

from __future__ import annotations

import json
import os
import re
import struct
import sys
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Final, NamedTuple, Self, cast

import yaml
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER, MCAP0_MAGIC, CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosidl_parser.definition import (
    AbstractNestedType,
    AbstractSequence,
    AbstractString,
    BasicType,
    NamespacedType,
)

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

    from hydro_msgs_py.chunks import PreparedChunk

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
WRITE_BATCH: Final = 256
"""Messages buffered before they go to the MCAP writer (flush, close and any other record write
them at once; a killed process loses them with the chunk being built, as before)."""
"""Default longest wall-clock time [s] between two chunks reaching the disk."""

_LIBRARY: Final = f"hydro_msgs_py bag writer; {LIBRARY_IDENTIFIER}"
_DELIMITER: Final = "=" * 80 + "\n"
_TYPE_NAME = re.compile(r"([a-zA-Z][a-zA-Z0-9_]*)/((?:msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)")
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES: Final = frozenset(
    {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16"}
    | {"int32", "uint32", "int64", "uint64", "string", "wstring"}
)
_INFINITE: Final = {"sec": 9223372036, "nsec": 854775807}
"""RMW_DURATION_INFINITE as rosbag2 writes it: what an rmw reports for a default duration."""
_NO_TIME: Final = 2**63 - 1
"""starting_time rosbag2 writes for a bag without messages (nanoseconds::max)."""
_COMPRESSION: Final = {
    None: CompressionType.NONE,
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
}
_PLAIN = re.compile(r"[A-Za-z_/][A-Za-z0-9_./:-]*")
_YAML_WORDS: Final = frozenset({"true", "false", "yes", "no", "on", "off", "null", "y", "n"})


class BagError(RuntimeError):
    """A bag cannot be written, read or repaired; the message says which and why."""


class BagMessage(NamedTuple):
    """One decoded message of a bag."""

    topic: str
    type_name: str
    log_time_ns: int
    message: Any


# --- CDR bytes of in-process messages ------------------------------------------------------

_CDR_SIZES: Final = {
    "boolean": 1, "octet": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2,
    "int32": 4, "uint32": 4, "float": 4, "int64": 8, "uint64": 8, "double": 8,
}  # fmt: skip
"""Size and alignment [bytes] of each rosidl basic type in CDR (alignment at most 8)."""


def _aligned(offset: int, size: int) -> int:
    return offset + (-offset % size)


def _field_end(field_type: Any, value: Any, offset: int) -> int:
    """Offset just past ``value`` serialized at ``offset`` (CDR, origin after the 4-byte header)."""
    if isinstance(field_type, BasicType):
        size = _CDR_SIZES[field_type.typename]
        return _aligned(offset, size) + size
    if isinstance(field_type, AbstractString):
        return _aligned(offset, 4) + 4 + len(value.encode()) + 1
    if isinstance(field_type, NamespacedType):
        return _message_end(value, offset)
    if isinstance(field_type, AbstractNestedType):
        if isinstance(field_type, AbstractSequence):
            offset = _aligned(offset, 4) + 4
        element = field_type.value_type
        if isinstance(element, BasicType):
            size = _CDR_SIZES[element.typename]
            return _aligned(offset, size) + size * len(value) if len(value) else offset
        for item in value:
            offset = _field_end(element, item, offset)
        return offset
    raise BagError(f"cannot size a field of type {field_type} (wide strings are not supported)")


def _message_end(msg: Any, offset: int) -> int:
    for name, field_type in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES, strict=True):
        offset = _field_end(field_type, getattr(msg, name), offset)
    return offset


def serialize(msg: Any) -> bytes:
    """CDR bytes of an rclpy message, as a subscription receives them.

    rclpy.serialization.serialize_message, cut to the serialized length (4 bytes of
    encapsulation header and the CDR body), so that every bag reader accepts it.
    """
    return bytes(serialize_message(msg)[: 4 + _message_end(msg, 0)])


# --- message definitions and type hashes, from the installed interface packages -----------


def _share_directory(package: str) -> Path:
    """Return share/<package> of the first prefix whose ament index lists the package."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in [*prefixes, sys.prefix]:
        if Path(prefix, "share/ament_index/resource_index/packages", package).is_file():
            return Path(prefix, "share", package)
    raise BagError(
        f"package {package!r} is not in the ament index (AMENT_PREFIX_PATH, {sys.prefix})"
    )


def _interface_file(type_name: str, suffix: str) -> Path:
    match = _TYPE_NAME.fullmatch(type_name)
    if match is None:
        raise BagError(f"{type_name!r} is not a message type name like pkg/msg/Type")
    package, namespace, name = match.groups()
    return _share_directory(package) / (namespace or "msg/").rstrip("/") / f"{name}{suffix}"


def _dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text, package-qualified, in sorted order."""
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        type_name = match.group(1)
        if type_name not in _PRIMITIVES:
            found.add(type_name if "/" in type_name else f"{package}/{type_name}")
    return sorted(found)


def message_definition(type_name: str) -> str:
    """Return the full ros2msg definition of ``type_name`` the way rosbag2 stores it in MCAP."""
    seen: set[str] = set()

    def text_with_dependencies(name: str) -> str:
        path = _interface_file(name, ".msg")
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise BagError(f"no message definition for {name!r}: {path}: {exc.strerror}") from None
        for dependency in _dependencies(text, name.split("/")[0]):
            if dependency not in seen:
                seen.add(dependency)
                text += f"\n{_DELIMITER}MSG: {dependency}\n{text_with_dependencies(dependency)}"
        return text

    return text_with_dependencies(type_name)


def type_description_hash(type_name: str) -> str:
    """Return the RIHS01 type hash of ``type_name`` from its installed .json description."""
    package, _, name = type_name.partition("/")
    qualified = f"{package}/msg/{name.split('/')[-1]}"
    try:
        description = json.loads(_interface_file(type_name, ".json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ""
    return next(
        (
            h["hash_string"]
            for h in description.get("type_hashes", [])
            if h["type_name"] == qualified
        ),
        "",
    )


# --- the YAML rosbag2 writes ---------------------------------------------------------------


def _duration(nanoseconds: int) -> dict[str, int]:
    if nanoseconds <= 0 or nanoseconds >= _INFINITE["sec"] * 10**9 + _INFINITE["nsec"]:
        return dict(_INFINITE)
    sec, nsec = divmod(nanoseconds, 10**9)
    return {"sec": sec, "nsec": nsec}


def _qos_dict(profile: QoSProfile) -> dict[str, Any]:
    """A QoS profile in metadata version 9 form (policy names as rmw_qos_*_to_str spells them)."""
    return {
        "history": profile.history.name.lower(),
        "depth": int(profile.depth),
        "reliability": profile.reliability.name.lower(),
        "durability": profile.durability.name.lower(),
        "deadline": _duration(profile.deadline.nanoseconds),
        "lifespan": _duration(profile.lifespan.nanoseconds),
        "liveliness": profile.liveliness.name.lower(),
        "liveliness_lease_duration": _duration(profile.liveliness_lease_duration.nanoseconds),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def _scalar(value: Any) -> str:
    if value is None:
        return "~"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, (dict, list)):
        return "{}" if isinstance(value, dict) else "[]"
    text = str(value)
    if _PLAIN.fullmatch(text) and text.lower() not in _YAML_WORDS:
        return text
    return json.dumps(text)


def _yaml_lines(value: Any, indent: int) -> list[str]:
    """Block YAML in yaml-cpp's layout: sequences indented under their key, '~' for null."""
    pad = " " * indent
    lines: list[str] = []
    if isinstance(value, dict):
        for key, item in value.items():
            if isinstance(item, (dict, list)) and item:
                lines.append(f"{pad}{key}:")
                lines += _yaml_lines(item, indent + 2)
            else:
                lines.append(f"{pad}{key}: {_scalar(item)}")
        return lines
    for item in value:
        inner = (
            _yaml_lines(item, indent + 2)
            if isinstance(item, (dict, list)) and item
            else [f"{pad}  {_scalar(item)}"]
        )
        lines.append(f"{pad}- {inner[0][indent + 2 :]}")
        lines += inner[1:]
    return lines


def _yaml_dump(value: Any) -> str:
    """What YAML::Dump gives for ``value`` (no final newline)."""
    if isinstance(value, (dict, list)) and not value:
        return _scalar(value)
    return "\n".join(_yaml_lines(value, 0))


@dataclass
class _Topic:
    name: str
    type_name: str
    qos: list[dict[str, Any]]
    type_hash: str
    channel_id: int
    count: int = 0


@dataclass
class _Counts:
    """Messages per topic and the range of their log times."""

    per_topic: dict[str, int] = field(default_factory=dict)
    start: int = _NO_TIME
    end: int = 0

    @property
    def total(self) -> int:
        return sum(self.per_topic.values())


def _bag_metadata(file_name: str, topics: Sequence[_Topic], counts: _Counts) -> dict[str, Any]:
    """rosbag2_bagfile_information, version 9, in the field order Jazzy writes."""
    start = counts.start if counts.total else _NO_TIME
    duration = {"nanoseconds": counts.end - counts.start if counts.total else 0}
    return {
        "version": METADATA_VERSION,
        "storage_identifier": STORAGE_ID,
        "duration": duration,
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": counts.total,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type_name,
                    "serialization_format": SERIALIZATION_FORMAT,
                    "offered_qos_profiles": t.qos,
                    "type_description_hash": t.type_hash,
                },
                "message_count": counts.per_topic.get(t.name, 0),
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": duration,
                "message_count": counts.total,
            }
        ],
        "custom_data": None,
        "ros_distro": ROS_DISTRO,
    }


def _metadata_file_text(metadata: Mapping[str, Any]) -> str:
    return "rosbag2_bagfile_information:\n" + "\n".join(_yaml_lines(metadata, 2))


def _write_metadata_file(directory: Path, metadata: Mapping[str, Any]) -> None:
    """Replace metadata.yaml atomically: a reader never sees half a file."""
    temporary = directory / f".{METADATA_FILE}.tmp"
    temporary.write_text(_metadata_file_text(metadata), encoding="utf-8")
    os.replace(temporary, directory / METADATA_FILE)


# --- writing -------------------------------------------------------------------------------


class _Summary:
    """DataEnd, the summary section (schemas, channels, statistics, chunk, attachment and
    metadata indexes, summary offsets), Footer and magic of the chunks written so far: what
    Writer.finish writes, for a file that goes on. Readers then use the indexes (rosbags needs
    them where log times are not in file order: a late message of a topic). The chunk indexes,
    the one group that grows with the run, are serialized once each."""

    def __init__(self, writer: Writer) -> None:
        try:
            self._state: dict[str, Any] = {name: getattr(writer, f"_Writer__{name}")
                                           for name in _WRITER_STATE}
        except AttributeError:
            raise BagError(f"{LIBRARY_IDENTIFIER} hides the writer's indexes (mcap 1.6 has "
                           "them)") from None
        self._chunk_indexes = bytearray()
        self._chunks = 0

    def trailer(self, data_end: int, counts: Mapping[int, int], start: int, end: int) -> bytes:
        """The end of a file whose data ends at ``data_end``, holding ``counts`` messages per
        channel logged from ``start`` to ``end``."""
        state = self._state
        chunk_indices = state["chunk_indices"]
        if self._chunks < len(chunk_indices):
            builder = RecordBuilder()
            for index in chunk_indices[self._chunks :]:
                index.write(builder)
            self._chunk_indexes += builder.end()
            self._chunks = len(chunk_indices)
        total = sum(counts.values())
        statistics = Statistics(
            attachment_count=len(state["attachment_indexes"]),
            channel_count=len(state["channels"]), channel_message_counts=dict(counts),
            chunk_count=self._chunks, message_count=total,
            message_end_time=end if total else 0, message_start_time=start if total else 0,
            metadata_count=len(state["metadata_indexes"]), schema_count=len(state["schemas"]))
        groups: list[tuple[Opcode, bytes]] = [
            (Opcode.SCHEMA, _records(state["schemas"].values())),
            (Opcode.CHANNEL, _records(state["channels"].values())),
            (Opcode.STATISTICS, _records([statistics])),
            (Opcode.CHUNK_INDEX, bytes(self._chunk_indexes)),
            (Opcode.ATTACHMENT_INDEX, _records(state["attachment_indexes"])),
            (Opcode.METADATA_INDEX, _records(state["metadata_indexes"])),
        ]
        head = _records([DataEnd(data_section_crc=0)])
        summary_start = data_end + len(head)
        offsets, position = [], summary_start
        for opcode, data in groups:
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=position,
                                         group_length=len(data)))
            position += len(data)
        summary = b"".join(data for _, data in groups) + _records(offsets)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, position),
                         zlib.crc32(summary))
        footer = _records([Footer(summary_start=summary_start, summary_offset_start=position,
                                  summary_crc=crc)])
        return head + summary + footer + MCAP0_MAGIC


def _records(records: Iterable[Any]) -> bytes:
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    return bytes(builder.end())


_WRITER_STATE: Final = ("schemas", "channels", "chunk_indices", "attachment_indexes",
                        "metadata_indexes")
"""The mcap Writer's records (its private attributes, mcap 1.6) that its summary is made of."""


class _SealedFile:
    """The stream the MCAP writer writes to: it keeps what the writer wrote since the last
    :meth:`seal` in memory, and a seal writes it with a new summary and footer in one write at
    the end of the data, over the previous summary, so that the file is a complete, indexed
    MCAP between seals (a process killed inside that one write leaves a torn file)."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._end = 0  # data on disk (the summary after it is replaced by the next seal)
        self._size = 0  # the file's size
        self._buffer = bytearray()
        self.dirty = False
        self.writes = 0  # how many writes the MCAP writer made (a new one: a chunk or a record)

    def write(self, data: bytes) -> int:
        if data:
            self._buffer += data
            self.dirty = True
            self.writes += 1
        return len(data)

    def tell(self) -> int:
        return self._end + len(self._buffer)

    def flush(self) -> None:
        """Nothing: what the writer wrote reaches the file with the next seal or close."""

    def _write_at_end(self, trailer: bytes) -> None:
        data = memoryview(bytes(self._buffer) + trailer)
        offset = self._end
        while data:
            written = os.pwrite(self._fd, data, offset)
            data, offset = data[written:], offset + written
        if offset < self._size:
            os.ftruncate(self._fd, offset)
        self._size = offset
        self._end += len(self._buffer)
        self._buffer.clear()
        self.dirty = False

    def seal(self, trailer: Callable[[int], bytes]) -> None:
        """Write the buffered data followed by ``trailer(end of the data)``."""
        self._write_at_end(trailer(self.tell()))

    def close(self) -> None:
        """Write what is buffered (Writer.finish's own summary and footer) and close."""
        try:
            self._write_at_end(b"")
        finally:
            os.close(self._fd)


class BagWriter:
    """Writes a rosbag2 directory with one MCAP file; use as a context manager.

    Not thread-safe: call it from one thread (the recorder's executor thread).
    """

    def __init__(
        self,
        directory: str | Path,
        *,
        compression: str | None = None,
        chunk_size: int = CHUNK_SIZE,
        flush_interval_s: float | None = FLUSH_INTERVAL_S,
    ) -> None:
        """Create ``directory`` (absent or empty) and start ``<directory name>_0.mcap`` in it.

        compression: None, 'zstd' or 'lz4', for MCAP chunks (rosbag2's storage-level compression;
        metadata.yaml's compression fields stay empty, as with ``ros2 bag record -s mcap``).
        flush_interval_s: longest wall-clock time between chunks, None for size only.
        """
        if compression not in _COMPRESSION:
            raise BagError(f"compression must be None, 'zstd' or 'lz4'; got {compression!r}")
        self.directory = Path(directory)
        if self.directory.exists() and any(self.directory.iterdir()):
            raise BagError(f"{self.directory}: the bag directory exists and is not empty")
        self.directory.mkdir(parents=True, exist_ok=True)
        self.file_name = f"{self.directory.name}_0.mcap"
        self._stream = _SealedFile(self.directory / self.file_name)
        self._writer = Writer(
            cast(IO[Any], self._stream),
            chunk_size=chunk_size,
            compression=_COMPRESSION[compression],
        )
        self._writer.start(profile="ros2", library=_LIBRARY)
        self._summary = _Summary(self._writer)
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._metadata_names: set[str] = set()
        self._added = _Counts()
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self._pending: list[tuple[_Topic, bytes, int, int]] = []  # not yet given to the writer
        self._closed = False
        self._last_seal = 0.0
        self._writes = 0
        self._written: tuple[dict[int, int], _Counts] = ({}, _Counts())
        self._chunks_written = False  # write_chunk has written one
        self._seal()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"{self.directory}: the bag is closed")

    def _seal(self) -> None:
        """Write what the MCAP writer wrote with a summary of it, then metadata.yaml with the
        same counts (those of the last chunk closed: _chunk_closed). The new metadata.yaml is
        ready before the file is written and replaces the old one right after, so that both
        describe the file but for one rename's time. A chunk closed by size less than
        flush_interval_s after the last seal waits for the next one (a long run has thousands
        of chunks, and each seal writes all their indexes)."""
        counts, written = self._written
        metadata = _bag_metadata(self.file_name, list(self._topics.values()), written)
        temporary = self.directory / f".{METADATA_FILE}.tmp"
        temporary.write_text(_metadata_file_text(metadata), encoding="utf-8")
        self._stream.seal(lambda data_end: self._summary.trailer(
            data_end, counts, written.start, written.end))
        os.replace(temporary, self.directory / METADATA_FILE)
        self._last_seal = time.monotonic()

    def add_topic(self, name: str, type_name: str, offered_qos: Sequence[QoSProfile] = ()) -> None:
        """Declare a topic before its first message.

        ``type_name`` is like 'sensor_msgs/msg/JointState'.

        offered_qos: the publishers' profiles, recorded for ``ros2 bag play`` to offer again.
        """
        self._check_open()
        if name in self._topics:
            raise BagError(f"{self.directory}: topic {name!r} was already added")
        if type_name not in self._schemas:
            definition = message_definition(type_name).encode()
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING, data=definition
            )
        qos = [_qos_dict(p) for p in offered_qos]
        type_hash = type_description_hash(type_name)
        channel_id = self._writer.register_channel(
            topic=name,
            message_encoding=SERIALIZATION_FORMAT,
            schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": _yaml_dump(qos), "topic_type_hash": type_hash},
        )
        self._topics[name] = _Topic(name, type_name, qos, type_hash, channel_id)
        self._after_write()

    def write(
        self,
        topic: str,
        serialized_cdr: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one message's CDR bytes (from a raw subscription or :func:`serialize`).

        log time: when it was received (the recorder's clock); publish time: when it was sent
        (the log time unless given).
        """
        self._check_open()
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f"{self.directory}: topic {topic!r} was not added")
        if log_time_ns < 0:
            raise BagError(f"{self.directory}: log time {log_time_ns} ns is negative")
        self._pending.append((entry, bytes(serialized_cdr), log_time_ns,
                              log_time_ns if publish_time_ns is None else publish_time_ns))
        if len(self._pending) >= WRITE_BATCH or (
            self._flush_interval_s is not None
            and time.monotonic() - self._last_flush >= self._flush_interval_s
        ):
            self._write_pending()

    def _write_pending(self) -> None:
        """Hand the buffered messages to the MCAP writer, in order (a batch runs the writer's
        code hot: half the time per message of one call at a time, between DDS callbacks)."""
        pending, self._pending = self._pending, []
        added, add = self._added, self._writer.add_message
        stream = self._stream
        for entry, data, log_time_ns, publish_time_ns in pending:
            add(channel_id=entry.channel_id, log_time=log_time_ns, data=data,
                publish_time=publish_time_ns, sequence=entry.count % 2**32)
            entry.count += 1
            added.per_topic[entry.name] = entry.count
            added.start = min(added.start, log_time_ns)
            added.end = max(added.end, log_time_ns)
            if stream.writes != self._writes:  # this message closed a chunk
                self._chunk_closed()
                if self._flush_interval_s is None or (
                        time.monotonic() - self._last_seal >= self._flush_interval_s):
                    self._seal()
        if (
            self._flush_interval_s is not None
            and time.monotonic() - self._last_flush >= self._flush_interval_s
        ):
            self.flush()

    def channel_id(self, topic: str) -> int:
        """The MCAP channel id of an added topic (for :meth:`write_chunk`)."""
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f"{self.directory}: topic {topic!r} was not added")
        return entry.channel_id

    def write_chunk(self, chunk: PreparedChunk) -> None:
        """Append a chunk of messages built outside the MCAP writer (hydro_msgs_py.chunks),
        counted, indexed and sealed as the writer's own chunks."""
        self._check_open()
        self._close_chunk()
        prefix = b""
        if not self._chunks_written:  # the schemas and channels in the data section too, as
            state = self._summary._state  # the MCAP writer's first chunk would hold them
            prefix = _records(state["schemas"].values()) + _records(state["channels"].values())
            self._chunks_written = True
        data, index = chunk.write(self._stream.tell(), prefix)
        self._stream.write(data)
        self._summary._state["chunk_indices"].append(index)
        stats = self._writer._Writer__statistics  # type: ignore[attr-defined]
        by_channel = {t.channel_id: t for t in self._topics.values()}
        total = sum(chunk.counts.values())
        if total:
            first = stats.message_count == 0
            stats.message_start_time = chunk.message_start_time if first else min(
                stats.message_start_time, chunk.message_start_time)
            stats.message_end_time = max(stats.message_end_time, chunk.message_end_time)
            self._added.start = min(self._added.start, chunk.message_start_time)
            self._added.end = max(self._added.end, chunk.message_end_time)
        stats.message_count += total
        stats.chunk_count += 1
        for channel, count in chunk.counts.items():
            entry = by_channel[channel]
            stats.channel_message_counts[channel] += count
            entry.count += count
            self._added.per_topic[entry.name] = entry.count
        self._chunk_closed()
        if self._flush_interval_s is None or (
                time.monotonic() - self._last_seal >= self._flush_interval_s):
            self._seal()

    def _chunk_closed(self) -> None:
        """Every message added so far is in the data written (the chunk builder is empty):
        the counts the next seal writes."""
        self._writes = self._stream.writes
        added = self._added
        self._written = ({t.channel_id: t.count for t in self._topics.values() if t.count},
                         _Counts(dict(added.per_topic), added.start, added.end))

    def _after_write(self) -> None:
        if self._stream.dirty:  # the MCAP writer closed a chunk or wrote a record
            self._seal()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add an MCAP metadata record (e.g. the scenario, the versions) named ``name``."""
        self._check_open()
        if name == ROSBAG2_RECORD or name in self._metadata_names:
            raise BagError(f"{self.directory}: metadata name {name!r} is reserved or taken")
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
            raise BagError(f"{self.directory}: metadata {name!r} must map strings to strings")
        self._metadata_names.add(name)
        self._close_chunk()
        self._writer.add_metadata(name, dict(data))
        self._after_write()

    def add_attachment(self, name: str, data: bytes, media_type: str) -> None:
        """Add an MCAP attachment (e.g. the scenario file, media type 'application/yaml')."""
        self._check_open()
        self._close_chunk()
        self._writer.add_attachment(
            create_time=0, log_time=0, name=name, media_type=media_type, data=bytes(data)
        )
        self._after_write()

    def _close_chunk(self) -> None:
        """Write the messages so far as a chunk (before a record outside chunks, so that a
        seal never counts messages still in the chunk builder)."""
        if self._pending:
            self._write_pending()
        self._writer.flush()
        self._chunk_closed()
        self._last_flush = time.monotonic()

    def flush(self) -> None:
        """Close the current chunk and bring the file and metadata.yaml up to date on disk."""
        self._check_open()
        self._close_chunk()
        self._after_write()

    def close(self) -> None:
        """Finish the MCAP file (summary, indexes) and write the final metadata.yaml."""
        if self._closed:
            return
        if self._pending:
            self._write_pending()
        self._closed = True
        topics = list(self._topics.values())
        metadata = _bag_metadata(self.file_name, topics, self._added)
        try:
            self._writer.add_metadata(ROSBAG2_RECORD, {"serialized_metadata": _yaml_dump(metadata)})
            self._writer.finish()
        finally:
            self._stream.close()
        _write_metadata_file(self.directory, metadata)


# --- reading and repairing -----------------------------------------------------------------


def _bag_files(directory: Path) -> list[Path]:
    """The storage files metadata.yaml lists."""
    try:
        info = yaml.safe_load((directory / METADATA_FILE).read_text(encoding="utf-8"))
        names = info["rosbag2_bagfile_information"]["relative_file_paths"]
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(
            f"{directory}: no readable {METADATA_FILE} ({exc}); run `hydro repair "
            f"{directory}`"
        ) from None
    return [directory / Path(name).name for name in names]


def _open_reader(path: Path, stream: IO[bytes]) -> Any:
    try:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        reader.get_summary()
    except Exception as exc:  # noqa: BLE001 - any failure here means the file is unfinished
        raise BagError(f"{path}: not a readable MCAP file ({exc}); run `hydro repair "
                       f"{path.parent}`") from None
    return reader


def read_messages(
    directory: str | Path, topics: Iterable[str] | None = None
) -> Iterator[BagMessage]:
    """Yield the messages of a bag in log-time order, decoded with mcap_ros2.

    topics: only these topics (all when None). Each message is decoded from the bag's own
    schema, so no interface package is needed to read it.
    """
    wanted = None if topics is None else list(topics)
    for path in _bag_files(Path(directory)):
        with path.open("rb") as stream:
            reader = _open_reader(path, stream)
            for schema, channel, message, decoded in reader.iter_decoded_messages(
                topics=wanted, log_time_order=True
            ):
                yield BagMessage(channel.topic, schema.name, message.log_time, decoded)


def read_metadata(directory: str | Path) -> dict[str, dict[str, str]]:
    """Return the bag's MCAP metadata records, name -> key/value (rosbag2's own included)."""
    records: dict[str, dict[str, str]] = {}
    for path in _bag_files(Path(directory)):
        with path.open("rb") as stream:
            for record in _open_reader(path, stream).iter_metadata():
                records[record.name] = dict(record.metadata)
    return records


@dataclass
class _Recovered:
    """The records read back from the readable prefix of an MCAP file."""

    header: Header
    compression: str | None = None
    schemas: list[Schema] = field(default_factory=list)
    channels: list[Channel] = field(default_factory=list)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)

    def add(self, record: Any) -> None:
        if isinstance(record, Schema) and record.id not in {s.id for s in self.schemas}:
            self.schemas.append(record)
        elif isinstance(record, Channel) and record.id not in {c.id for c in self.channels}:
            self.channels.append(record)
        elif isinstance(record, Message):
            self.messages.append(record)
        elif isinstance(record, Metadata) and record.name != ROSBAG2_RECORD:
            self.metadata.append(record)
        elif isinstance(record, Attachment):
            self.attachments.append(record)


def _recover(path: Path) -> _Recovered:
    """Read every whole record up to the first one that is cut off or corrupt."""
    with path.open("rb") as stream:
        records = StreamReader(stream, emit_chunks=True, validate_crcs=False).records
        try:
            header = next(records)
        except Exception:  # noqa: BLE001 - cut off before the header ends
            header = None
        if not isinstance(header, Header):
            raise BagError(f"{path}: no readable MCAP header; nothing to recover")
        recovered = _Recovered(header)
        try:
            for record in records:
                if isinstance(record, Chunk):
                    inner = breakup_chunk(record, validate_crc=True)
                    if recovered.compression is None and record.compression in _COMPRESSION:
                        recovered.compression = record.compression
                    for item in inner:
                        recovered.add(item)
                else:
                    recovered.add(record)
        except Exception:  # noqa: BLE001, S110 - the first bad record ends the readable part
            pass
    return recovered


def _rewrite(path: Path, recovered: _Recovered) -> None:
    """Write the recovered records as a complete MCAP file in place of ``path``."""
    temporary = path.with_name(f".{path.name}.repair.tmp")
    with temporary.open("wb") as stream:
        writer = Writer(
            stream, chunk_size=CHUNK_SIZE, compression=_COMPRESSION[recovered.compression]
        )
        writer.start(profile=recovered.header.profile, library=recovered.header.library)
        schema_ids = {
            s.id: writer.register_schema(name=s.name, encoding=s.encoding, data=s.data)
            for s in recovered.schemas
        }
        channel_ids = {
            c.id: writer.register_channel(
                topic=c.topic,
                message_encoding=c.message_encoding,
                schema_id=schema_ids.get(c.schema_id, 0),
                metadata=dict(c.metadata),
            )
            for c in recovered.channels
        }
        for m in recovered.messages:
            if m.channel_id in channel_ids:
                writer.add_message(
                    channel_id=channel_ids[m.channel_id],
                    log_time=m.log_time,
                    data=m.data,
                    publish_time=m.publish_time,
                    sequence=m.sequence,
                )
        for record in recovered.metadata:
            writer.add_metadata(record.name, dict(record.metadata))
        for a in recovered.attachments:
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        topics, counts = _describe(recovered.schemas, recovered.channels, recovered.messages)
        metadata = _bag_metadata(path.name, topics, counts)
        writer.add_metadata(ROSBAG2_RECORD, {"serialized_metadata": _yaml_dump(metadata)})
        writer.finish()
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(temporary, path)


def _describe(
    schemas: Sequence[Schema], channels: Sequence[Channel], messages: Iterable[Message]
) -> tuple[list[_Topic], _Counts]:
    """The topics (from the channels' rosbag2 metadata) and counts of a set of records."""
    schema_names = {s.id: s.name for s in schemas}
    topics = [
        _Topic(
            name=c.topic,
            type_name=schema_names.get(c.schema_id, ""),
            qos=yaml.safe_load(c.metadata.get("offered_qos_profiles", "") or "[]") or [],
            type_hash=c.metadata.get("topic_type_hash", ""),
            channel_id=c.id,
        )
        for c in channels
    ]
    by_id = {t.channel_id: t for t in topics}
    counts = _Counts()
    for m in messages:
        topic = by_id.get(m.channel_id)
        if topic is not None:
            counts.per_topic[topic.name] = counts.per_topic.get(topic.name, 0) + 1
            counts.start = min(counts.start, m.log_time)
            counts.end = max(counts.end, m.log_time)
    return topics, counts


def repair_bag(directory: str | Path) -> int:
    """Make an interrupted bag complete again; return how many messages it holds.

    Rewrites the MCAP file from its readable records when it lacks a summary (a run killed
    between chunks) or is cut off (killed mid-chunk: that chunk is lost), then rebuilds
    metadata.yaml from the file. A complete bag only gets its metadata.yaml rebuilt.
    """
    directory = Path(directory)
    try:
        files = _bag_files(directory)
    except BagError:
        files = sorted(directory.glob("*.mcap"))
    if len(files) != 1:
        raise BagError(f"{directory}: expected one .mcap file, found {[f.name for f in files]}")
    path = files[0]
    with path.open("rb") as stream:
        try:
            summary = make_reader(stream).get_summary()
        except Exception:  # noqa: BLE001 - no valid footer: the file was cut off
            summary = None
    recovered = _recover(path)
    if summary is None:
        _rewrite(path, recovered)
    topics, counts = _describe(recovered.schemas, recovered.channels, recovered.messages)
    _write_metadata_file(directory, _bag_metadata(path.name, topics, counts))
    return counts.total
