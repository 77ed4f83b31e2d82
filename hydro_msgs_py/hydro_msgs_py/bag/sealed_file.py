"""The MCAP file of a bag being written, complete and indexed on disk between chunks.

Each chunk is followed at once by a provisional summary, so a process killed between chunks
leaves a bag that opens, and a failed write puts the previous summary back (docs/interfaces.md,
"Bags after a crash"; bags/README.md, "A bag a crash left behind", "A full disk").
"""

from __future__ import annotations

import bisect
import os
import struct
import tempfile
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any, Final

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import DataEnd, Footer, Statistics, SummaryOffset
from mcap.writer import LIBRARY_IDENTIFIER, MCAP0_MAGIC, Writer

from hydro_msgs_py.bag.layout import BagError

Trailer = Callable[[], Iterable[bytes]]
"""What follows the data of a file: its parts in order, made anew at each call."""


class Summary:
    """DataEnd, the summary section (schemas, channels, statistics, chunk, attachment and
    metadata indexes, summary offsets), Footer and magic of the chunks written so far: what
    Writer.finish writes, for a file that goes on. Readers then use the indexes (rosbags needs
    them where log times are not in file order: a late message of a topic). The chunk indexes,
    the one group that grows with the run, are serialized once each into an unnamed file beside
    the bag and streamed from there, so that a long run's memory stays flat."""

    def __init__(self, writer: Writer, directory: Path) -> None:
        """Args:
            writer: The file's mcap Writer (its schemas, channels and indexes are read; its
                chunk indexes are moved out of it as they come).
            directory: Where the file of chunk indexes lives (unnamed: nothing is left).
        """
        try:
            self._state: dict[str, Any] = {name: getattr(writer, f"_Writer__{name}")
                                           for name in _WRITER_STATE}
        except AttributeError:
            raise BagError(f"{LIBRARY_IDENTIFIER} hides the writer's indexes (mcap 1.6 has "
                           "them)") from None
        self._indexes = tempfile.TemporaryFile(dir=directory, buffering=0)
        # (chunk start offset, chunks, index bytes) after each chunk a trailer may still end
        # at: from the last one before the last seal's data end on
        self._marks: list[tuple[int, int, int]] = [(-1, 0, 0)]

    def _move_indexes(self) -> None:
        """The chunk indexes the writer added since the last call, into the file (OSError: a
        write failed; they stay with the writer and are tried again)."""
        indices = self._state["chunk_indices"]
        if not indices:
            return
        builder = RecordBuilder()
        marks = []
        _, chunks, length = self._marks[-1]
        for n, index in enumerate(indices, chunks + 1):
            index.write(builder)
            marks.append((index.chunk_start_offset, n, length + builder.count))
        _pwrite_all(self._indexes.fileno(), memoryview(builder.end()), length)
        self._marks += marks
        indices.clear()

    def _last_before(self, data_end: int) -> int:
        """The index in _marks of the last chunk that starts before ``data_end``."""
        return bisect.bisect_left(self._marks, data_end, key=lambda m: m[0]) - 1

    def sealed(self, data_end: int) -> None:
        """A trailer for ``data_end`` was written: no later one ends before it.

        Args:
            data_end: The data end of that trailer.
        """
        del self._marks[:self._last_before(data_end)]

    def trailer(self, data_end: int, counts: Mapping[int, int], start: int, end: int,
                data_crc: int = 0) -> Trailer:
        """The end of a file whose data ends at ``data_end``: what Writer.finish writes there.

        Args:
            data_end: The file offset where the data section ends.
            counts: Channel id -> messages of that channel in the data.
            start: The first log time [ns] (ignored without messages).
            end: The last log time [ns] (ignored without messages).
            data_crc: The data section's CRC-32 (0: none).

        Returns:
            Its parts: DataEnd, the summary section of the chunks, attachments and metadata
            records before ``data_end``, the summary offsets, Footer and the closing magic.

        Raises:
            OSError: the chunk indexes could not be written to their file.
        """
        self._move_indexes()
        state = self._state
        _, chunks, length = self._marks[self._last_before(data_end)]
        attachments = [a for a in state["attachment_indexes"] if a.offset < data_end]
        metadata = [m for m in state["metadata_indexes"] if m.offset < data_end]
        total = sum(counts.values())
        statistics = Statistics(
            attachment_count=len(attachments),
            channel_count=len(state["channels"]), channel_message_counts=dict(counts),
            chunk_count=chunks, message_count=total,
            message_end_time=end if total else 0, message_start_time=start if total else 0,
            metadata_count=len(metadata), schema_count=len(state["schemas"]))
        before = [(Opcode.SCHEMA, records(state["schemas"].values())),
                  (Opcode.CHANNEL, records(state["channels"].values())),
                  (Opcode.STATISTICS, records([statistics]))]
        after = [(Opcode.ATTACHMENT_INDEX, records(attachments)),
                 (Opcode.METADATA_INDEX, records(metadata))]
        head = records([DataEnd(data_section_crc=data_crc)])
        summary_start = data_end + len(head)
        offsets, position = [], summary_start
        for opcode, size in [*((o, len(d)) for o, d in before), (Opcode.CHUNK_INDEX, length),
                             *((o, len(d)) for o, d in after)]:
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=position,
                                         group_length=size))
            position += size
        first = b"".join(d for _, d in before)
        last = b"".join(d for _, d in after) + records(offsets)
        fd = self._indexes.fileno()

        def parts() -> Iterator[bytes]:
            crc = zlib.crc32(first)
            yield head + first
            for offset in range(0, length, _BLOCK):
                block = os.pread(fd, min(_BLOCK, length - offset), offset)
                crc = zlib.crc32(block, crc)
                yield block
            crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, position),
                             zlib.crc32(last, crc))
            yield last + records([Footer(summary_start=summary_start,
                                         summary_offset_start=position, summary_crc=crc)])
            yield MCAP0_MAGIC

        return parts

    def release(self) -> None:
        """Close the file of chunk indexes (it disappears)."""
        self._indexes.close()


def records(items: Iterable[Any]) -> bytes:
    """The serialized bytes of MCAP records.

    Args:
        items: mcap records (anything with ``write(builder)``).

    Returns:
        Their records laid end to end, in the order given.
    """
    builder = RecordBuilder()
    for record in items:
        record.write(builder)
    return bytes(builder.end())


_WRITER_STATE: Final = ("schemas", "channels", "chunk_indices", "attachment_indexes",
                        "metadata_indexes")
"""The mcap Writer's records (its private attributes, mcap 1.6) that its summary is made of."""
_BLOCK: Final = 1 << 20
"""The chunk indexes are copied into a trailer this many bytes at a time."""


def _pwrite_all(fd: int, data: memoryview, offset: int) -> int:
    """Write all of ``data`` at ``offset``; return the offset after it. The views it makes
    are released whatever happens (a failed write's traceback must not pin the buffer)."""
    view = data
    try:
        while view:
            written = os.pwrite(fd, view, offset)
            rest = view[written:]
            view.release()
            view, offset = rest, offset + written
    finally:
        view.release()
    return offset


class SealedFile:
    """The stream the MCAP writer writes to: it keeps what the writer wrote since the last
    :meth:`seal` in memory, and a seal writes it, then a new summary and footer, at the end of
    the data, over the previous summary, so that the file is a complete, indexed MCAP between
    seals (a process killed inside those writes leaves a torn file). A seal that fails
    (OSError: a full disk) writes the previous trailer back: the file is the last seal's."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._end = 0  # data on disk (the summary after it is replaced by the next seal)
        self._size = 0  # the file's size
        self._trailer: Trailer = tuple  # what follows the data on disk (the last seal's)
        self._buffer = bytearray()
        self.dirty = False
        self.writes = 0  # how many writes the MCAP writer made (a new one: a chunk or a record)
        self.crc = 0  # CRC-32 of everything written so far (the data section, until finish)

    def write(self, data: bytes) -> int:
        """Buffer ``data`` until the next seal, adding it to the CRC-32.

        Args:
            data: Bytes the MCAP writer writes.

        Returns:
            ``len(data)``: all of it is taken.
        """
        if data:
            self._buffer += data
            self.crc = zlib.crc32(data, self.crc)
            self.dirty = True
            self.writes += 1
        return len(data)

    def tell(self) -> int:
        """The stream position: the sealed data and what is buffered after it.

        Returns:
            The file offset the next write would start at.
        """
        return self._end + len(self._buffer)

    @property
    def sealed_end(self) -> int:
        """Where the data of the last seal ends in the file."""
        return self._end

    def flush(self) -> None:
        """Nothing: what the writer wrote reaches the file with the next seal or close."""

    def _write_at_end(self, trailer: Trailer, upto: int | None = None) -> None:
        """The buffered data (up to file offset ``upto``: the rest is dropped), then the parts
        of ``trailer``, over the last trailer."""
        offset = self._end
        length = len(self._buffer) if upto is None else upto - self._end
        try:
            # the data, then the trailer: a copy of the data would cost as much as writing it
            # (tens of MB a second from the composed rig)
            with memoryview(self._buffer) as whole, whole[:length] as buffered:
                offset = _pwrite_all(self._fd, buffered, offset)
            for part in trailer():
                offset = _pwrite_all(self._fd, memoryview(part), offset)
            if offset < self._size:
                os.ftruncate(self._fd, offset)
        except OSError:
            self._restore()
            raise
        self._size = offset
        self._end += length
        self._trailer = trailer
        self._buffer.clear()
        self.dirty = False

    def _restore(self) -> None:
        """The last seal's trailer back after the data it ended (its bytes were on disk, so no
        new space is needed), the file cut there: the file of the last seal."""
        try:
            offset = self._end
            for part in self._trailer():
                offset = _pwrite_all(self._fd, memoryview(part), offset)
            os.ftruncate(self._fd, offset)
            self._size = offset
        except OSError:  # nothing more can be done: hydro repair reads what is there
            pass

    def seal(self, trailer: Callable[[int, int], Trailer]) -> None:
        """Write the buffered data followed by ``trailer(end of the data, its CRC-32)``.

        Args:
            trailer: Called with the data's end offset and CRC-32; returns what to put after
                the data (:meth:`Summary.trailer`).

        Raises:
            OSError: a write failed (a full disk); the last seal's trailer is put back and the
                buffer kept.
        """
        self._write_at_end(trailer(self.tell(), self.crc))

    def seal_prefix(self, upto: int, crc: int, trailer: Callable[[int, int], Trailer]) -> None:
        """Write the buffered data up to file offset ``upto`` (whose data section CRC-32 is
        ``crc``), followed by ``trailer(upto, crc)``, and drop the rest of the buffer: what a
        failed :meth:`seal` can still keep.

        Args:
            upto: The file offset the kept data ends at, within the buffered data.
            crc: The data section's CRC-32 up to ``upto``.
            trailer: Called with ``upto`` and ``crc``; returns what to put after the data.

        Raises:
            ValueError: ``upto`` outside the buffered data.
            OSError: a write failed; the last seal's trailer is put back.
        """
        if not self._end <= upto <= self.tell():
            raise ValueError(f"offset {upto} is outside the buffered data")
        self._write_at_end(trailer(upto, crc), upto)

    def release(self) -> None:
        """Close the file (once)."""
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            os.close(fd)
