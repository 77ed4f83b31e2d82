"""BagWriter: a rosbag2 directory of MCAP files (one, or split), written as the messages come.

Messages are written as the CDR bytes they arrived in, with the schemas, channels and metadata
rosbag2_storage_mcap writes (bags/README.md, "The layout of a bag"); between chunks the file is
complete and indexed (hydro_msgs_py.bag.sealed_file).
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Final, Self, cast

from mcap.writer import LIBRARY_IDENTIFIER, Writer

from hydro_msgs_py.bag.definitions import message_definition, type_description_hash
from hydro_msgs_py.bag.layout import (
    CHUNK_SIZE,
    COMPRESSION,
    FLUSH_INTERVAL_S,
    METADATA_FILE,
    ROSBAG2_RECORD,
    SCHEMA_ENCODING,
    SERIALIZATION_FORMAT,
    BagError,
    BagWriteError,
)
from hydro_msgs_py.bag.rosbag2_metadata import (
    Counts,
    Topic,
    bag_info,
    dump,
    metadata_file_text,
    qos_profile,
    write_metadata_file,
)
from hydro_msgs_py.bag.sealed_file import SealedFile, Summary, Trailer, records

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

    from hydro_msgs_py.chunks import PreparedChunk

_LIBRARY: Final = f"hydro_msgs_py bag writer; {LIBRARY_IDENTIFIER}"


class BagWriter:
    """Writes a rosbag2 directory of MCAP files; use as a context manager. Not thread-safe:
    call it from one thread. A write the storage refuses (a full disk) raises BagWriteError
    and closes the bag, holding what its last seal wrote (bags/README.md, "A full disk")."""

    def __init__(
        self,
        directory: str | Path,
        *,
        compression: str | None = None,
        chunk_size: int = CHUNK_SIZE,
        flush_interval_s: float | None = FLUSH_INTERVAL_S,
        max_bag_size: int = 0,
        max_bag_duration: float = 0.0,
    ) -> None:
        """Create ``directory`` (absent or empty), starting ``<directory name>_0.mcap``.

        compression: None or 'none', 'zstd' or 'lz4', for MCAP chunks (storage-level, as
        rosbag2's MCAP storage: metadata.yaml's compression fields stay empty).
        flush_interval_s: longest wall-clock time between chunks, None for size only.
        max_bag_size, max_bag_duration: the chunk after the one that brings a file to this many
        bytes or this much log time [s] starts the next file (``<name>_1.mcap``, ...); 0: no
        limit (bags/README.md, "Split bags").
        """
        if compression not in COMPRESSION:
            raise BagError(f"compression must be 'none', 'zstd' or 'lz4'; got {compression!r}")
        self.directory = Path(directory)
        if self.directory.exists() and any(self.directory.iterdir()):
            raise BagError(f"{self.directory}: the bag directory exists and is not empty")
        if max_bag_size < 0 or max_bag_duration < 0:
            raise BagError("max_bag_size and max_bag_duration must not be negative")
        self.directory.mkdir(parents=True, exist_ok=True)
        self._compression_type = COMPRESSION[compression]
        self._max_size = int(max_bag_size)
        self._max_duration_ns = round(max_bag_duration * 1e9)
        self._finished: list[tuple[str, Counts]] = []  # the files before this one
        self._records: list[tuple[str, tuple[Any, ...]]] = []  # metadata and attachments
        self._chunk_size = chunk_size
        self._open_file()
        self._topics: dict[str, Topic] = {}
        self._schemas: dict[str, int] = {}
        self._metadata_names: set[str] = set()
        self._added = Counts()
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self._pending: list[tuple[Topic, bytes, int, int]] = []  # not yet given to the writer
        # pending messages become one chunk of chunk_size bytes built in one pass
        # (message_chunk), not message by message through the MCAP writer's builder
        self.compression = "" if compression in (None, "none") else str(compression)
        self._pending_bytes = 0
        self._closed = False
        self._last_seal = 0.0
        self._writes = 0
        self._base: dict[str, int] = {}  # each topic's count where this file starts
        self._file = Counts()  # this file's log time range (per_topic unused)
        self._written: tuple[dict[int, int], Counts, Counts] = ({}, Counts(), Counts())
        self._chunks_written = False  # write_chunk has written one
        self._sealed_total = 0  # messages in the file and metadata.yaml of the last seal
        # every state since the last seal that a seal could end at: (file offset, the counts
        # of _written, the data section's CRC), the last first-hand one being _written's
        self._boundaries: list[tuple[int, tuple[dict[int, int], Counts, Counts], int]] = []
        self.failure: str | None = None  # why the bag stopped taking writes (a full disk)
        self._seal()

    def _open_file(self) -> None:
        """Start storage file number len(self._finished): its header, nothing more."""
        self.file_name = f"{self.directory.name}_{len(self._finished)}.mcap"
        self._stream = SealedFile(self.directory / self.file_name)
        self._writer = Writer(
            cast(IO[Any], self._stream),
            chunk_size=self._chunk_size,
            compression=self._compression_type,
        )
        self._writer.start(profile="ros2", library=_LIBRARY)
        self._summary = Summary(self._writer, self.directory)

    @property
    def file_names(self) -> list[str]:
        """The bag's storage files so far, in order."""
        return [name for name, _ in self._finished] + [self.file_name]

    def _info(self, file_counts: Counts, total: Counts) -> Any:
        return bag_info([*self._finished, (self.file_name, file_counts)],
                        list(self._topics.values()), total)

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
        counts, in_file, written = self._written
        metadata = self._info(in_file, written)
        temporary = self.directory / f".{METADATA_FILE}.tmp"
        try:
            temporary.write_text(metadata_file_text(metadata), encoding="utf-8")
            self._stream.seal(functools.partial(self._trailer, counts=counts, written=in_file))
            os.replace(temporary, self.directory / METADATA_FILE)
        except OSError as exc:
            self._seal_what_fits(temporary)
            raise self._failed(exc, temporary) from None
        self._summary.sealed(self._stream.sealed_end)
        self._sealed_total = written.total
        self._boundaries.clear()
        self._last_seal = time.monotonic()

    def _seal_what_fits(self, temporary: Path) -> None:
        """After a failed seal: the latest state since the last seal whose chunks still fit
        (each try that fails puts the last seal back; sealed_file)."""
        try:
            room = os.statvfs(self.directory)
            free = room.f_bavail * room.f_frsize
        except OSError:
            free = 0
        for end, (counts, in_file, written), crc in reversed(self._boundaries):
            if end >= self._stream.tell() or end - self._stream.sealed_end > free:
                continue  # the state that failed, or more data than the disk has room for
            try:
                temporary.write_text(metadata_file_text(self._info(in_file, written)),
                                     encoding="utf-8")
                self._stream.seal_prefix(end, crc, functools.partial(
                    self._trailer, counts=counts, written=in_file))
                os.replace(temporary, self.directory / METADATA_FILE)
            except OSError:
                continue
            self._summary.sealed(end)
            self._sealed_total = written.total
            return

    def _trailer(self, data_end: int, data_crc: int, *, counts: dict[int, int],
                 written: Counts) -> Trailer:
        """What ends the file after ``data_end``, for a seal of these counts."""
        return self._summary.trailer(data_end, counts, written.start, written.end, data_crc)

    def _failed(self, exc: OSError, temporary: Path) -> BagWriteError:
        """The bag closed where a write failed: the file and metadata.yaml of the last seal
        (sealed_file put its trailer back), no temporary file left."""
        self._closed = True
        temporary.unlink(missing_ok=True)
        self.failure = (f"{self.directory}: cannot write the bag ({exc.strerror or exc}); it "
                        f"holds the {self._sealed_total} messages up to its last complete chunk")
        return BagWriteError(self.failure, exc.errno)

    def add_topic(self, name: str, type_name: str, offered_qos: Sequence[QoSProfile] = ()) -> None:
        """Declare a topic before its first message.

        Args:
            name: The topic name.
            type_name: The message type, like 'sensor_msgs/msg/JointState'.
            offered_qos: The publishers' profiles, recorded for ``ros2 bag play`` to offer again.
        Raises:
            BagError: a closed bag, a topic already added, a type without a definition.
            BagWriteError: a write the storage refused (the class docstring).
        """
        self._check_open()
        if name in self._topics:
            raise BagError(f"{self.directory}: topic {name!r} was already added")
        if type_name not in self._schemas:
            definition = message_definition(type_name).encode()
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING, data=definition
            )
        qos = [qos_profile(p) for p in offered_qos]
        type_hash = type_description_hash(type_name)
        channel_id = self._writer.register_channel(
            topic=name,
            message_encoding=SERIALIZATION_FORMAT,
            schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": dump(qos), "topic_type_hash": type_hash},
        )
        self._topics[name] = Topic(name, type_name, qos, type_hash, channel_id)
        self._after_write()

    def write(
        self,
        topic: str,
        serialized_cdr: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one message's CDR bytes (from a raw subscription or :func:`serialize`).

        Args:
            topic: An added topic.
            serialized_cdr: The message's CDR bytes.
            log_time_ns: When it was received [ns] (the recorder's clock); not negative.
            publish_time_ns: When it was sent [ns] (the log time when None).
        Raises:
            BagError: a closed bag, a topic not added, or a negative log time.
            BagWriteError: a write the storage refused (the class docstring).
        """
        if self._closed:  # _check_open, inline: this runs for every message of a run
            raise BagError(f"{self.directory}: the bag is closed")
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f"{self.directory}: topic {topic!r} was not added")
        if log_time_ns < 0:
            raise BagError(f"{self.directory}: log time {log_time_ns} ns is negative")
        data = serialized_cdr if type(serialized_cdr) is bytes else bytes(serialized_cdr)
        pending = self._pending
        pending.append((entry, data, log_time_ns,
                        log_time_ns if publish_time_ns is None else publish_time_ns))
        self._pending_bytes += len(data)
        if self._pending_bytes >= self._chunk_size or (
            self._flush_interval_s is not None
            and time.monotonic() - self._last_flush >= self._flush_interval_s
        ):
            self._write_pending()

    def _write_pending(self) -> None:
        """The buffered messages, in order, as one chunk (built in one pass: message_chunk)."""
        pending, self._pending = self._pending, []
        self._pending_bytes = 0
        self._write_direct(pending)

    def _write_direct(self, pending: list[tuple[Topic, bytes, int, int]]) -> None:
        """The messages as one chunk (write_chunk counts, indexes and seals it), each topic's
        sequence numbers going on from its count, as the MCAP writer's path numbers them."""
        from hydro_msgs_py.bag.message_chunk import message_chunk

        later: dict[str, int] = {}
        messages = []
        for entry, data, log_time_ns, publish_time_ns in pending:
            n = later.get(entry.name, 0)
            later[entry.name] = n + 1
            messages.append((entry.channel_id, (entry.count + n) % 2**32, log_time_ns,
                             publish_time_ns, data))
        self.write_chunk(message_chunk(messages))

    def channel_id(self, topic: str) -> int:
        """The MCAP channel id of an added topic (for :meth:`write_chunk`).

        Args:
            topic: An added topic.
        Returns:
            Its channel id.
        Raises:
            BagError: a topic not added.
        """
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f"{self.directory}: topic {topic!r} was not added")
        return entry.channel_id

    def write_chunk(self, chunk: PreparedChunk) -> None:
        """Append a chunk built outside the MCAP writer (chunks.py), as the writer's own.

        Args:
            chunk: The chunk's records, times, counts and index, on channels of added topics.
        Raises:
            BagError: a closed bag.
            BagWriteError: a write the storage refused (the class docstring).
        """
        self._check_open()
        self._close_chunk()
        if self._file_full():  # the next file begins with a chunk: none ends empty
            self._next_file()
        prefix = b""
        if not self._chunks_written:  # the schemas and channels in the data section too, as
            state = self._summary._state  # the MCAP writer's first chunk would hold them
            prefix = records(state["schemas"].values()) + records(state["channels"].values())
            self._chunks_written = True
        data, index = chunk.write(self._stream.tell(), prefix, self.compression)
        self._stream.write(data)
        self._summary._state["chunk_indices"].append(index)
        by_channel = {t.channel_id: t for t in self._topics.values()}
        if sum(chunk.counts.values()):
            self._added.start = min(self._added.start, chunk.message_start_time)
            self._added.end = max(self._added.end, chunk.message_end_time)
            self._file.start = min(self._file.start, chunk.message_start_time)
            self._file.end = max(self._file.end, chunk.message_end_time)
        for channel, count in chunk.counts.items():
            entry = by_channel[channel]
            entry.count += count
            self._added.per_topic[entry.name] = entry.count
        self._chunk_closed()
        if self._flush_interval_s is None or (
                time.monotonic() - self._last_seal >= self._flush_interval_s):
            self._seal()

    def _file_full(self) -> bool:
        """Whether this file has reached max_bag_size or max_bag_duration."""
        return bool((self._max_size and self._stream.tell() >= self._max_size) or (
            self._max_duration_ns and self._file.total_span() >= self._max_duration_ns))

    def _chunk_closed(self) -> None:
        """Every message added so far is in the data written (the chunk builder is empty):
        the counts the next seal writes."""
        self._writes = self._stream.writes
        added, base = self._added, self._base
        in_file = {t.name: t.count - base.get(t.name, 0) for t in self._topics.values()}
        self._written = ({t.channel_id: in_file[t.name] for t in self._topics.values()
                          if in_file[t.name]},
                         Counts({n: c for n, c in in_file.items() if c}, self._file.start,
                                self._file.end),
                         Counts(dict(added.per_topic), added.start, added.end))
        self._boundaries.append((self._stream.tell(), self._written, self._stream.crc))

    def _after_write(self) -> None:
        if self._stream.dirty:  # the MCAP writer closed a chunk or wrote a record
            self._seal()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add an MCAP metadata record (e.g. the scenario, the versions) named ``name``.

        Args:
            name: The record's name; not ``rosbag2`` nor one already added.
            data: Key -> value, both strings.
        Raises:
            BagError: a closed bag, a reserved or taken name, or a key or value not a string.
            BagWriteError: a write the storage refused (the class docstring).
        """
        self._check_open()
        if name == ROSBAG2_RECORD or name in self._metadata_names:
            raise BagError(f"{self.directory}: metadata name {name!r} is reserved or taken")
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
            raise BagError(f"{self.directory}: metadata {name!r} must map strings to strings")
        self._metadata_names.add(name)
        self._close_chunk()
        self._writer.add_metadata(name, dict(data))
        self._records.append(("metadata", (name, dict(data))))
        self._after_write()

    def add_attachment(self, name: str, data: bytes, media_type: str) -> None:
        """Add an MCAP attachment (e.g. the scenario file, media type 'application/yaml').

        Args:
            name: The attachment's name.
            data: Its bytes.
            media_type: Its media type.
        Raises:
            BagError: a closed bag.
            BagWriteError: a write the storage refused (the class docstring).
        """
        self._check_open()
        self._close_chunk()
        self._writer.add_attachment(
            create_time=0, log_time=0, name=name, media_type=media_type, data=bytes(data)
        )
        self._records.append(("attachment", (name, bytes(data), media_type)))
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
        """Close the current chunk and bring the file and metadata.yaml up to date on disk.
        Raises:
            BagError: a closed bag.
            BagWriteError: a write the storage refused (the class docstring).
        """
        self._check_open()
        self._close_chunk()
        self._after_write()

    def close(self) -> None:
        """Finish the MCAP file (summary, indexes) and write the final metadata.yaml; closing
        a closed bag does nothing.
        Raises:
            BagWriteError: a write the storage refused (the class docstring).
        """
        if self._closed:
            return
        if self._pending:
            self._write_pending()
        self._closed = True
        self._chunk_closed()
        metadata = self._info(self._written[1], self._added)
        temporary = self.directory / f".{METADATA_FILE}.tmp"
        try:
            self._finish_file(metadata, temporary)
            write_metadata_file(self.directory, metadata)
        except OSError as exc:
            raise self._failed(exc, temporary) from None

    def _finish_file(self, metadata: Any, temporary: Path) -> None:
        """Write rosbag2's metadata record and the file's summary (OSError as it came)."""
        counts, in_file, _ = self._written
        try:
            self._writer.add_metadata(ROSBAG2_RECORD, {"serialized_metadata": dump(metadata)})
            self._writer.flush()
            self._stream.seal(functools.partial(self._trailer, counts=counts, written=in_file))
        except OSError:
            self._seal_what_fits(temporary)
            raise
        finally:
            self._stream.release()
            self._summary.release()

    def _next_file(self) -> None:
        """Finish this storage file (complete, indexed) and go on in the next one, which
        starts with the schemas, channels, metadata records and attachments added so far;
        metadata.yaml lists it once it is sealed."""
        in_file = self._written[1]
        temporary = self.directory / f".{METADATA_FILE}.tmp"
        try:
            self._finish_file(self._info(in_file, self._written[2]), temporary)
        except OSError as exc:
            raise self._failed(exc, temporary) from None
        self._finished.append((self.file_name, in_file))
        self._open_file()
        schemas: dict[str, int] = {}
        for topic in self._topics.values():
            if topic.type_name not in schemas:
                schemas[topic.type_name] = self._writer.register_schema(
                    name=topic.type_name, encoding=SCHEMA_ENCODING,
                    data=message_definition(topic.type_name).encode())
            channel_id = self._writer.register_channel(
                topic=topic.name, message_encoding=SERIALIZATION_FORMAT,
                schema_id=schemas[topic.type_name],
                metadata={"offered_qos_profiles": dump(topic.qos),
                          "topic_type_hash": topic.type_hash})
            if channel_id != topic.channel_id or schemas[topic.type_name] != self._schemas[
                    topic.type_name]:
                raise BagError(f"{self.directory}: the next file numbers its channels anew")
        self._writer.flush()
        for kind, args in self._records:
            if kind == "metadata":
                self._writer.add_metadata(*args)
            else:
                name, data, media_type = args
                self._writer.add_attachment(create_time=0, log_time=0, name=name,
                                            media_type=media_type, data=data)
        self._chunks_written = False
        self._base = {t.name: t.count for t in self._topics.values()}
        self._file = Counts()
        self._boundaries.clear()
        self._chunk_closed()
        self._seal()

