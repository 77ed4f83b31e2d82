"""MCAP chunks of many fixed-layout messages, built with numpy (the composed rig's recording).

:class:`FixedMessage` locates the stamp and the doubles in one topic's CDR; :class:`ChunkBuilder`
lays out a block of samples as one MCAP chunk, byte for byte what mcap's own ChunkBuilder writes
(tests/msgs/test_chunks.py). bags/README.md describes the bag.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from mcap.opcode import Opcode
from mcap.records import ChunkIndex

Array = np.ndarray
MESSAGE_OPCODE, CHUNK_OPCODE = Opcode.MESSAGE, Opcode.CHUNK
MESSAGE_INDEX_OPCODE = Opcode.MESSAGE_INDEX  # 0x07 (0x04 is a Channel record)
_PREFIX = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel id, sequence, log and publish time
_CHUNK_HEAD = 1 + 8 + 8 + 8 + 8 + 4 + 4 + 8  # ... times, size, crc, compression '', records size
_STAMP_AT = 4  # every rig message starts with a header: its stamp follows the encapsulation
_PROBE_K, _PROBE_TE_NS = 3, 1_234_567  # a stamp whose bytes are unlikely elsewhere
NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class FixedMessage:
    """A message's CDR template and the byte offsets of its varying doubles.

    Attributes:
        template: the message's bytes with the stamp and the doubles zeroed.
        doubles: the offsets of the doubles, in the encoder's order.
    """

    template: bytes
    doubles: tuple[int, ...]

    @classmethod
    def of(cls, encode: Callable[[int, int, Sequence[float]], bytes], count: int
           ) -> FixedMessage:
        """The layout of an encoder's messages, from the contract's own encoder.

        One message is encoded with sentinel values, whose bytes are then located.

        Args:
            encode: ``encode(k, te_ns, values) -> bytes``.
            count: the number of doubles it takes.

        Returns:
            The layout.

        Raises:
            ValueError: the bytes do not show each value exactly once and the stamp at its place.
        """
        sentinels = [float.fromhex(f"0x1.{i + 1:x}3c5a7e9b1d2fp-777") for i in range(count)]
        data = encode(_PROBE_K, _PROBE_TE_NS, sentinels)
        sec, nanosec = divmod(_PROBE_K * _PROBE_TE_NS, NS_PER_S)
        if data[_STAMP_AT:_STAMP_AT + 8] != struct.pack("<iI", sec, nanosec):
            raise ValueError("the message does not start with its stamp")
        offsets = []
        for value in sentinels:
            pattern = struct.pack("<d", value)
            at = data.find(pattern)
            if at < 0 or data.find(pattern, at + 1) >= 0:
                raise ValueError("a value of the message is not in its bytes exactly once")
            offsets.append(at)
        template = bytearray(data)
        template[_STAMP_AT:_STAMP_AT + 8] = bytes(8)
        for at in offsets:
            template[at:at + 8] = bytes(8)
        return cls(bytes(template), tuple(offsets))

    @property
    def size(self) -> int:
        """The message's size in bytes."""
        return len(self.template)


@dataclass(frozen=True)
class PreparedChunk:
    """One chunk's records, and what the bag's summary needs to know of them."""

    records: Array | bytes  # the chunk's uncompressed records (Message records; uint8 array)
    message_start_time: int
    message_end_time: int
    counts: dict[int, int]  # channel id -> messages in the chunk
    index: dict[int, tuple[Array, Array]]  # channel id -> (log times, offsets in records)

    def write(self, at: int, prefix: bytes = b"", compression: str = ""
              ) -> tuple[bytes, ChunkIndex]:
        """The chunk's records as they go into the file.

        The records are copied once, into the result (uncompressed), or compressed once.

        Args:
            at: the file offset the Chunk record is written at.
            prefix: records (schemas, channels) that go in the chunk before the messages.
            compression: '' (none), 'zstd' or 'lz4' (MCAP's names); the chunk's CRC is that
                of the uncompressed records, as the MCAP specification has it.

        Returns:
            (the Chunk record and its MessageIndex records, the ChunkIndex that points at them).

        Raises:
            ValueError: an unknown compression.
        """
        records = (self.records.data if isinstance(self.records, np.ndarray)  # not copied
                   else memoryview(self.records))
        size = len(prefix) + records.nbytes
        crc = zlib.crc32(records, zlib.crc32(prefix))
        if compression:
            stored: Sequence[bytes | memoryview] = (compress(compression, prefix, records),)
        else:
            stored = (prefix, records)
        stored_size = sum(len(part) if isinstance(part, bytes) else part.nbytes
                          for part in stored)
        name = compression.encode()
        length = _CHUNK_HEAD - 9 + len(name) + stored_size
        head = (struct.pack("<BQQQQII", CHUNK_OPCODE, length, self.message_start_time,
                            self.message_end_time, size, crc, len(name))
                + name + struct.pack("<Q", stored_size))
        chunk_length = len(head) + stored_size
        indexes, offsets = bytearray(), {}
        for channel, (times, positions) in self.index.items():
            offsets[channel] = at + chunk_length + len(indexes)
            pairs = np.empty((times.size, 2), dtype="<u8")
            pairs[:, 0], pairs[:, 1] = times, positions + len(prefix)
            body = struct.pack("<HI", channel, pairs.nbytes) + pairs.tobytes()
            indexes += struct.pack("<BQ", MESSAGE_INDEX_OPCODE, len(body)) + body
        index = ChunkIndex(
            message_start_time=self.message_start_time, message_end_time=self.message_end_time,
            chunk_start_offset=at, chunk_length=chunk_length, message_index_offsets=offsets,
            message_index_length=len(indexes), compression=compression,
            compressed_size=stored_size, uncompressed_size=size)
        return b"".join((head, *stored, indexes)), index


_ZSTD_LEVEL = 1  # zstd's fast end: the bag process keeps up with a realtime rig
_COMPRESSORS: dict[str, Callable[[bytes], bytes]] = {}


def compressor(name: str) -> Callable[[bytes], bytes]:
    """The compress function of MCAP compression ``name`` ('zstd', 'lz4'); one per process.

    Raises:
        ValueError: an unknown name.
    """
    found = _COMPRESSORS.get(name)
    if found is None:
        if name == "zstd":
            import zstandard

            found = zstandard.ZstdCompressor(level=_ZSTD_LEVEL).compress
        elif name == "lz4":
            import lz4.frame

            found = lz4.frame.compress
        else:
            raise ValueError(f"compression must be '', 'zstd' or 'lz4'; got {name!r}")
        _COMPRESSORS[name] = found
    return found


def compress(name: str, prefix: bytes, records: memoryview) -> bytes:
    """``prefix`` and ``records`` as one compressed frame (MCAP compression ``name``).

    Args:
        name: The MCAP compression, 'zstd' or 'lz4'.
        prefix: Bytes to put before ``records`` (b"" for none).
        records: The chunk's uncompressed records.

    Returns:
        The compressed frame.

    Raises:
        ValueError: an unknown compression name (also '').
    """
    data: bytes | memoryview = records if not prefix else prefix + records.tobytes()
    return compressor(name)(data)  # type: ignore[arg-type]


class ChunkBuilder:
    """Blocks of samples as MCAP chunks, one message per topic per sample in ``topics``' order.

    A template row of Message records is repeated, the sequence numbers, log times, stamps and
    doubles written into it as numpy columns; a message a sample does not have (a dropped
    measurement) is cut out of the rows. :meth:`hydro_msgs_py.bag.BagWriter.write_chunk` puts a
    chunk in a bag.

    Args:
        topics: (channel id, layout) in the order of a sample's messages.
    """

    def __init__(self, topics: Sequence[tuple[int, FixedMessage]]) -> None:
        self.channels = [channel for channel, _ in topics]
        self.messages = [message for _, message in topics]
        sizes = [_PREFIX + m.size for m in self.messages]
        self.sizes = np.array(sizes, dtype=np.int64)
        self.starts = np.concatenate(([0], np.cumsum(self.sizes)[:-1]))
        self.row = int(self.sizes.sum())
        template = bytearray()
        for channel, message, size in zip(self.channels, self.messages, sizes, strict=True):
            template += struct.pack("<BQHIQQ", MESSAGE_OPCODE, size - 9, channel, 0, 0, 0)
            template += message.template
        self.template = np.frombuffer(bytes(template), dtype=np.uint8)

    def _column(self, rows: Array, at: int, dtype: str) -> Array:
        """A column of the rows at byte offset ``at`` viewed as ``dtype`` (unaligned)."""
        width = np.dtype(dtype).itemsize
        return rows[:, at:at + width].view(dtype)[:, 0]

    def build(self, k0: int, te_ns: int, log_ns: Array, values: Sequence[Array | None],
              sequences: Sequence[int], kept: Array | None = None) -> PreparedChunk:
        """The chunk of samples k0 .. k0 + n - 1 (n = log_ns.size).

        Args:
            k0: the first sample.
            te_ns: the sample period [ns].
            log_ns: (n,) int64 log and publish time of each sample's messages.
            values: topic i's doubles, (n, len(doubles)); None for a topic without doubles.
            sequences: the sequence number of each topic's first message here.
            kept: (n, topics) bool, False for a message not recorded; None keeps all.

        Returns:
            The prepared chunk.
        """
        n = int(log_ns.size)
        rows = np.empty((n, self.row), dtype=np.uint8)
        rows[:] = self.template
        k = np.arange(k0, k0 + n, dtype=np.int64)
        sec, nanosec = np.divmod(k * te_ns, NS_PER_S)
        keep = np.ones((n, len(self.messages)), dtype=bool) if kept is None else kept
        for i, (start, message) in enumerate(zip(self.starts, self.messages, strict=True)):
            before = keep[:, i].cumsum() - keep[:, i]
            self._column(rows, start + 11, "<u4")[:] = (sequences[i] + before) % (1 << 32)
            self._column(rows, start + 15, "<u8")[:] = log_ns
            self._column(rows, start + 23, "<u8")[:] = log_ns
            data = start + _PREFIX
            self._column(rows, data + _STAMP_AT, "<i4")[:] = sec
            self._column(rows, data + _STAMP_AT + 4, "<u4")[:] = nanosec
            given = values[i]
            for j, at in enumerate(message.doubles):
                assert given is not None
                self._column(rows, data + at, "<f8")[:] = given[:, j]
        flat = rows.reshape(-1)
        sizes = np.broadcast_to(self.sizes, keep.shape)
        if not keep.all():
            flat = flat[np.repeat(keep.reshape(-1), sizes.reshape(-1))]
        kept_sizes = np.where(keep, sizes, 0).reshape(-1)
        offsets = (np.cumsum(kept_sizes) - kept_sizes).reshape(keep.shape)
        index, counts = {}, {}
        for i, channel in enumerate(self.channels):
            mask = keep[:, i]
            if mask.any():
                index[channel] = (log_ns[mask], offsets[mask, i])
                counts[channel] = int(mask.sum())
        return PreparedChunk(flat, int(log_ns.min()), int(log_ns.max()), counts, index)
