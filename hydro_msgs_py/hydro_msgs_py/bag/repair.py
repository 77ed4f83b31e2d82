"""``hydro repair BAG``: an interrupted bag made complete again from its readable records."""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import Writer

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
                    if recovered.compression is None and record.compression in COMPRESSION:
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
            stream, chunk_size=CHUNK_SIZE, compression=COMPRESSION[recovered.compression]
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


def repair_bag(directory: str | Path) -> int:
    """Make an interrupted bag complete again; return how many messages it holds.

    Rewrites the MCAP file from its readable records when it lacks a summary (a run killed
    between chunks) or is cut off (killed mid-chunk: that chunk is lost), then rebuilds
    metadata.yaml from the file. A complete bag only gets its metadata.yaml rebuilt.
    """
    directory = Path(directory)
    try:
        files = bag_files(directory)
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
    write_metadata_file(directory, bag_info(path.name, topics, counts))
    return counts.total
