"""MCAP chunks built with numpy (hydro_msgs_py.chunks) are mcap's own, byte for byte."""

from __future__ import annotations

import numpy as np
import pytest
from mcap._chunk_builder import ChunkBuilder as McapChunkBuilder
from mcap.records import Message

from hydro_msgs_py import cdr
from hydro_msgs_py.chunks import ChunkBuilder, FixedMessage


def _layouts() -> list[tuple[int, FixedMessage]]:
    return [(3, FixedMessage.of(cdr.TRUTH.encode, 3)),
            (1, FixedMessage.of(lambda k, te, v: cdr.clock_cdr(*cdr.stamp(k, te)), 0)),
            (7, FixedMessage.of(cdr.command_layout("/hydro_controller").encode, 1))]


def test_a_fixed_message_is_its_encoder_s_bytes() -> None:
    """Filled with a stamp and values, the template is the encoder's output for them."""
    layout = FixedMessage.of(cdr.ESTIMATE.encode, 4)
    values = (0.1, -2.5e6, 3.25, 0.0)
    data = bytearray(layout.template)
    data[4:12] = np.array([(1, 500)], dtype="<i4,<u4").tobytes()
    for at, v in zip(layout.doubles, values, strict=True):
        data[at:at + 8] = np.float64(v).tobytes()
    assert bytes(data) == cdr.ESTIMATE.encode(10, 100_000_050, values)


def test_a_message_without_its_values_in_its_bytes_is_refused() -> None:
    with pytest.raises(ValueError, match="exactly once"):
        FixedMessage.of(lambda k, te, v: cdr.TRUTH.encode(k, te, (0.0, 0.0, 0.0)), 3)


@pytest.mark.parametrize("drop", [False, True])
def test_a_block_is_the_chunk_mcap_builds(drop: bool) -> None:
    """Records, message indexes and times of a block equal those of mcap's ChunkBuilder fed
    the same messages one by one; a dropped message is absent from both."""
    layouts = _layouts()
    n, k0, te_ns = 50, 1234, 20_000
    rng = np.random.default_rng(1)
    truth, command = rng.normal(size=(n, 3)), rng.normal(size=(n, 1))
    log_ns = (np.arange(k0, k0 + n) * te_ns).astype(np.int64)
    kept = np.ones((n, 3), dtype=bool)
    if drop:
        kept[::3, 2] = False
    builder = ChunkBuilder(layouts)
    chunk = builder.build(k0, te_ns, log_ns, [truth, None, command], [10, 0, 5],
                          kept if drop else None)
    reference = McapChunkBuilder()
    sequence = {3: 10, 1: 0, 7: 5}
    for i in range(n):
        k = k0 + i
        for j, (channel, _) in enumerate(layouts):
            if not kept[i, j]:
                continue
            data = [cdr.TRUTH.encode(k, te_ns, truth[i]), cdr.clock_cdr(*cdr.stamp(k, te_ns)),
                    cdr.command_layout("/hydro_controller").encode(k, te_ns, command[i])][j]
            reference.add_message(Message(channel_id=channel, sequence=sequence[channel],
                                          log_time=int(log_ns[i]), publish_time=int(log_ns[i]),
                                          data=data))
            sequence[channel] += 1
    assert chunk.message_start_time == reference.message_start_time
    assert chunk.message_end_time == reference.message_end_time
    assert bytes(chunk.records) == reference.end()
    for channel, index in reference.message_indices.items():
        times, offsets = chunk.index[channel]
        assert list(zip(times.tolist(), offsets.tolist(), strict=True)) == index.records
        assert chunk.counts[channel] == len(index.records)


def test_the_chunk_record_is_mcap_s() -> None:
    """PreparedChunk.write: the Chunk record (times, size, CRC, no compression) as mcap's
    records.Chunk writes it, then the MessageIndex records the ChunkIndex points at."""
    import zlib

    from mcap.data_stream import RecordBuilder
    from mcap.records import Chunk

    layouts = _layouts()
    log_ns = np.arange(5, dtype=np.int64) * 20_000
    chunk = ChunkBuilder(layouts).build(0, 20_000, log_ns, [np.ones((5, 3)), None,
                                                             np.zeros((5, 1))], [0, 0, 0])
    prefix = b"\x01" * 7
    data, index = chunk.write(1000, prefix)
    records = prefix + bytes(chunk.records)
    builder = RecordBuilder()
    Chunk(compression="", data=records, message_start_time=0, message_end_time=80_000,
          uncompressed_crc=zlib.crc32(records), uncompressed_size=len(records)).write(builder)
    expected = builder.end()
    assert data[:len(expected)] == expected and index.chunk_length == len(expected)
    assert index.message_index_length == len(data) - len(expected)
    assert min(index.message_index_offsets.values()) == 1000 + len(expected)
