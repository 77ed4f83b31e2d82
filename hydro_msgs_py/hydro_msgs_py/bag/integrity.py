"""A bag's MCAP file checked record by record: chunk CRCs, data section and summary CRCs.

:func:`walk` goes through the file once (stepping over a record whose length was corrupted to
the next chunk the summary indexes); :func:`check` turns what it found into one BagError line.
bags/README.md, "Integrity", says what is checked and what ``hydro repair`` keeps.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Final

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import breakup_chunk, get_chunk_data_stream
from mcap.writer import MCAP0_MAGIC

from hydro_msgs_py.bag.layout import BagError

_PARSERS: Final[dict[int, Any]] = {
    Opcode.ATTACHMENT: Attachment, Opcode.ATTACHMENT_INDEX: AttachmentIndex,
    Opcode.CHANNEL: Channel, Opcode.CHUNK: Chunk, Opcode.CHUNK_INDEX: ChunkIndex,
    Opcode.DATA_END: DataEnd, Opcode.FOOTER: Footer, Opcode.HEADER: Header,
    Opcode.MESSAGE: Message, Opcode.MESSAGE_INDEX: MessageIndex, Opcode.METADATA: Metadata,
    Opcode.METADATA_INDEX: MetadataIndex, Opcode.SCHEMA: Schema, Opcode.STATISTICS: Statistics,
    Opcode.SUMMARY_OFFSET: SummaryOffset,
}
_FOOTER_SIZE: Final = 1 + 8 + 8 + 8 + 4


@dataclass(frozen=True)
class BadChunk:
    """A chunk whose records cannot be trusted: its number in file order (1-based), its byte
    offset, the log times it says it holds, and why."""

    number: int
    offset: int
    start_ns: int
    end_ns: int
    why: str

    def describe(self) -> str:
        """The chunk as one phrase of a BagError line.

        Returns:
            ``chunk N (byte OFFSET: WHY)``, as :meth:`Scan.problems` lists it.
        """
        return f"chunk {self.number} (byte {self.offset}: {self.why})"


@dataclass
class Scan:
    """What one walk through an MCAP file found."""

    size: int
    header: Header | None = None
    chunks: int = 0  # chunks met, intact or not
    bad_chunks: list[BadChunk] = field(default_factory=list)
    bad_records: list[str] = field(default_factory=list)  # records outside chunks
    data_crc_ok: bool | None = None  # None: no data section CRC (or no DataEnd reached)
    summary_crc_ok: bool | None = None
    finished: bool = False  # a footer and the closing magic were read
    compression: str | None = None  # the first intact chunk's ('' for none)

    @property
    def intact(self) -> bool:
        return (self.finished and not self.bad_chunks and not self.bad_records
                and self.data_crc_ok is not False and self.summary_crc_ok is not False)

    def problems(self) -> list[str]:
        """What is wrong, in file order of kind: bad chunks, bad records, CRCs, the end.

        Returns:
            One phrase per problem; empty when the walk found none.
        """
        found = [c.describe() for c in self.bad_chunks] + list(self.bad_records)
        if self.data_crc_ok is False and not self.bad_chunks and not self.bad_records:
            found.append("the data section fails its CRC outside every chunk (a metadata "
                         "record, schema, channel or message index was altered)")
        if self.summary_crc_ok is False:
            found.append("the summary section fails its CRC")
        if not self.finished:
            found.append("the file ends without a footer (cut off)")
        return found


Item = tuple[int, Any]
"""(byte offset, record) of a record outside chunks, or of a message of an intact chunk."""


def _chunk_offsets(stream: IO[bytes]) -> list[int]:
    """The chunk offsets of a readable summary (none when it is not)."""
    try:
        summary = make_reader(stream).get_summary()
    except Exception:  # noqa: BLE001 - a file without a readable summary: walk it linearly
        return []
    finally:
        stream.seek(0)
    if summary is None:
        return []
    return sorted(index.chunk_start_offset for index in summary.chunk_indexes)


def _summary_crc_ok(stream: IO[bytes], size: int, footer: Footer) -> bool | None:
    if footer.summary_crc == 0 or footer.summary_start == 0:
        return None
    end = size - len(MCAP0_MAGIC) - 4  # the CRC covers the footer up to its own field
    if not 0 < footer.summary_start <= end:
        return False
    stream.seek(footer.summary_start)
    crc, left = 0, end - footer.summary_start
    while left > 0:
        data = stream.read(min(left, 1 << 20))
        if not data:
            return False
        crc, left = zlib.crc32(data, crc), left - len(data)
    return crc == footer.summary_crc


def walk(stream: IO[bytes], result: Scan, messages: bool = True,
         chunk_offsets: list[int] | None = None) -> Iterator[Item]:
    """Yield the records of ``stream`` outside chunks and the records of its intact chunks.

    A record whose framing is broken is stepped over to the next chunk the summary indexes, or
    ends the walk; what is corrupt is noted in ``result``.

    Args:
        stream: the MCAP file, at its start.
        result: filled in as the walk goes (its ``size`` given).
        messages: yield the records inside intact chunks too (else their CRCs are checked only).
        chunk_offsets: the chunk offsets of the file's summary, when the caller has read it
            (default: read from ``stream``; none when its summary is unreadable).

    Yields:
        (byte offset, record): the record's own offset outside chunks, its chunk's inside.
    """
    offsets = _chunk_offsets(stream) if chunk_offsets is None else sorted(chunk_offsets)
    size = result.size
    magic = stream.read(len(MCAP0_MAGIC))
    if magic != MCAP0_MAGIC:
        result.bad_records.append("no MCAP magic at the start")
        return
    crc = zlib.crc32(magic)
    offset, data_end_seen = len(magic), False
    while offset < size:
        head = stream.read(9)
        if len(head) < 9:
            break
        opcode, length = struct.unpack("<BQ", head)
        parser = _PARSERS.get(opcode)
        body = stream.read(length) if offset + 9 + length <= size else b""
        if parser is None or offset + 9 + length > size or len(body) != length:
            following = [o for o in offsets if o > offset]
            if not following:
                if offset + 9 + length > size and not offsets:
                    break  # cut off inside its last record: a torn file
                result.bad_records.append(f"a broken record at byte {offset}")
                return
            result.bad_records.append(f"a broken record at byte {offset}; read on from the "
                                      f"chunk at byte {following[0]}")
            offset = following[0]
            stream.seek(offset)
            data_end_seen = True  # the data section CRC cannot be followed any more
            result.data_crc_ok = False
            continue
        try:
            data = ReadDataStream(io.BytesIO(body))
            record = (Message.read(data, length) if opcode == Opcode.MESSAGE
                      else parser.read(data))
        except Exception as exc:  # noqa: BLE001 - a record that does not parse
            record = None
            why = f"{type(exc).__name__}"
        if isinstance(record, DataEnd):
            data_end_seen = True
            if record.data_section_crc:
                result.data_crc_ok = record.data_section_crc == crc
        if not data_end_seen:
            crc = zlib.crc32(body, zlib.crc32(head, crc))
        if record is None:
            result.bad_records.append(f"an unreadable record at byte {offset} ({why})")
        elif isinstance(record, Chunk):
            result.chunks += 1
            try:
                inner = (breakup_chunk(record, validate_crc=True) if messages
                         else _checked(record))
            except Exception as exc:  # noqa: BLE001 - CRC mismatch or a broken compression
                why = "CRC mismatch" if "crc" in str(exc).lower() else type(exc).__name__
                result.bad_chunks.append(BadChunk(result.chunks, offset,
                                                  record.message_start_time,
                                                  record.message_end_time, why))
            else:
                if result.compression is None:
                    result.compression = record.compression
                for item in inner:
                    yield offset, item
        elif isinstance(record, Footer):
            result.finished = stream.read(len(MCAP0_MAGIC)) == MCAP0_MAGIC
            result.summary_crc_ok = _summary_crc_ok(stream, size, record)
            return
        else:
            if isinstance(record, Header) and result.header is None:
                result.header = record
            yield offset, record
        offset += 9 + length


def _checked(chunk: Chunk) -> list[Any]:
    """Nothing, once the chunk's records (decompressed) match its CRC; raises otherwise."""
    get_chunk_data_stream(chunk, validate_crc=True)
    return []


def check(path: Path, result: Scan) -> None:
    """Raise BagError unless a walk through a file found it intact.

    Args:
        path: the MCAP file walked (named in the message).
        result: what the walk found.

    Raises:
        BagError: one line naming every problem and what ``hydro repair`` would keep.
    """
    if result.intact:
        return
    bad = len(result.bad_chunks)
    kept = (f"; `hydro repair {path.parent}` keeps the {result.chunks - bad} intact chunks"
            f" of {result.chunks}" if bad else f"; see `hydro repair {path.parent}`")
    raise BagError(f"{path}: corrupt bag: {'; '.join(result.problems())}{kept}")
