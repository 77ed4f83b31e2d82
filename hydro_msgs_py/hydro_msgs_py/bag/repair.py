"""``hydro repair BAG``: an interrupted or corrupt bag made complete again from its intact records.

bags/README.md ("Integrity", "Crash safety") says what is kept.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.writer import Writer

from hydro_msgs_py.bag.integrity import Scan, walk
from hydro_msgs_py.bag.layout import CHUNK_SIZE, COMPRESSION, ROSBAG2_RECORD, BagError
from hydro_msgs_py.bag.rosbag2_metadata import (
    Counts,
    Topic,
    bag_files,
    bag_info,
    dump,
    write_metadata_file,
)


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


def _recover(path: Path) -> tuple[_Recovered, Scan]:
    """Read every intact record: the messages of every chunk whose CRC holds, the records
    outside chunks up to the end of the file or the first broken one (integrity.walk)."""
    result = Scan(size=path.stat().st_size)
    recovered: _Recovered | None = None
    with path.open("rb") as stream:
        for _, record in walk(stream, result):
            if recovered is None:
                if not isinstance(record, Header):
                    break
                recovered = _Recovered(record)
            recovered.add(record)
    if recovered is None:
        raise BagError(f"{path}: no readable MCAP header; nothing to recover")
    if result.compression in COMPRESSION:
        recovered.compression = result.compression
    return recovered, result


def _rewrite(path: Path, recovered: _Recovered) -> None:
    """Write the recovered records as a complete MCAP file in place of ``path``."""
    temporary = path.with_name(f".{path.name}.repair.tmp")
    with temporary.open("wb") as stream:
        writer = Writer(stream, chunk_size=CHUNK_SIZE,
                        compression=COMPRESSION[recovered.compression], enable_data_crcs=True)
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
        metadata = bag_info(path.name, topics, counts)
        writer.add_metadata(ROSBAG2_RECORD, {"serialized_metadata": dump(metadata)})
        writer.finish()
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(temporary, path)


def _describe(
    schemas: Sequence[Schema], channels: Sequence[Channel], messages: Iterable[Message]
) -> tuple[list[Topic], Counts]:
    """The topics (from the channels' rosbag2 metadata) and counts of a set of records."""
    schema_names = {s.id: s.name for s in schemas}
    topics = [
        Topic(
            name=c.topic,
            type_name=schema_names.get(c.schema_id, ""),
            qos=yaml.safe_load(c.metadata.get("offered_qos_profiles", "") or "[]") or [],
            type_hash=c.metadata.get("topic_type_hash", ""),
            channel_id=c.id,
        )
        for c in channels
    ]
    by_id = {t.channel_id: t for t in topics}
    counts = Counts()
    for m in messages:
        topic = by_id.get(m.channel_id)
        if topic is not None:
            counts.per_topic[topic.name] = counts.per_topic.get(topic.name, 0) + 1
            counts.start = min(counts.start, m.log_time)
            counts.end = max(counts.end, m.log_time)
    return topics, counts


@dataclass(frozen=True)
class Repaired:
    """What ``hydro repair`` did: the messages the bag holds now, whether the MCAP file was
    rewritten, what was wrong with it (the bad chunks by number and byte offset)."""

    messages: int
    rewritten: bool
    chunks: int
    problems: tuple[str, ...]

    def describe(self) -> str:
        """One line for ``hydro repair``.

        Returns:
            The messages the bag holds and, when something was left out, what.
        """
        line = f"holds {self.messages} messages; metadata.yaml counts them"
        if self.problems:
            line += f"; rewritten without: {'; '.join(self.problems)}"
        return line


def _storage_files(directory: Path) -> list[Path]:
    """The files metadata.yaml lists and any other .mcap file of the bag (a split bag killed as
    it began a file), in the order of their numbers."""
    try:
        listed = bag_files(directory)
    except BagError:
        listed = []
    found = {p.name: p for p in [*listed, *directory.glob("*.mcap")] if p.exists()}

    def number(path: Path) -> tuple[int, str]:
        tail = path.stem.rpartition("_")[2]
        return (int(tail) if tail.isdigit() else -1, path.name)

    return sorted(found.values(), key=number)


def repair(directory: str | Path) -> Repaired:
    """Make an interrupted or corrupt bag complete again.

    Rewrites each MCAP file from its intact records when it lacks a summary (a run killed
    between chunks), is cut off (killed mid-chunk: that chunk is lost) or fails a CRC (the
    chunks that fail theirs are left out, every other chunk is kept; compressed chunks are
    written with their compression again), then rebuilds metadata.yaml from the files (a
    split bag's: every file, in order). An intact bag only gets its metadata.yaml rebuilt.

    Args:
        directory: The bag directory.

    Returns:
        What was done: messages held, whether a file was rewritten, chunks met, problems found.

    Raises:
        BagError: a directory without .mcap files, or a one-file bag whose file has no readable
            MCAP header (a split bag's such file is left out instead).
        OSError: a file cannot be read, rewritten or replaced.
    """
    directory = Path(directory)
    files = _storage_files(directory)
    if not files:
        raise BagError(f"{directory}: no .mcap file to repair")
    listed: list[tuple[str, Counts]] = []
    topics: dict[str, Topic] = {}
    total = Counts()
    rewritten, chunks, problems = False, 0, []
    for path in files:
        with path.open("rb") as stream:
            try:
                summary = make_reader(stream).get_summary()
            except Exception:  # noqa: BLE001 - no valid footer: the file was cut off
                summary = None
        try:
            recovered, result = _recover(path)
        except BagError:
            if len(files) == 1:
                raise
            problems.append(f"{path.name}: no readable MCAP header (left out)")
            continue
        rewrite = summary is None or not result.intact
        if rewrite:
            _rewrite(path, recovered)
            rewritten = True
            problems += [p if len(files) == 1 else f"{path.name}: {p}"
                         for p in result.problems()]
        found, counts = _describe(recovered.schemas, recovered.channels, recovered.messages)
        for topic in found:
            topics.setdefault(topic.name, topic)
        for name, count in counts.per_topic.items():
            total.per_topic[name] = total.per_topic.get(name, 0) + count
        if counts.total:
            total.start, total.end = min(total.start, counts.start), max(total.end, counts.end)
        listed.append((path.name, counts))
        chunks += result.chunks
    write_metadata_file(directory, bag_info(listed, list(topics.values()), total))
    return Repaired(total.total, rewritten, chunks, tuple(problems))


def repair_bag(directory: str | Path) -> int:
    """:func:`repair`; return how many messages the bag holds.

    Args:
        directory: The bag directory.

    Returns:
        The messages the repaired bag holds.

    Raises:
        BagError: as :func:`repair`.
        OSError: as :func:`repair`.
    """
    return repair(directory).messages
