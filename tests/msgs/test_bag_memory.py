"""A long recording's memory stays flat: the writer's per-chunk indexes (the file's summary,
which grows with the run) live in an unnamed file beside the bag, not in the process; the bag
still opens in every reader with every chunk indexed."""

from __future__ import annotations

import gc
import tracemalloc
from itertools import pairwise
from pathlib import Path

from mcap.reader import make_reader
from rosbags.rosbag2 import Reader

from hydro_msgs_py.bag import BagWriter

TOPICS = ("/a", "/b", "/c")
PAYLOAD = bytes(range(64))


def _heap_after(writer: BagWriter, chunks: int, first: int) -> int:
    for k in range(first, first + chunks):
        writer.write(TOPICS[k % len(TOPICS)], PAYLOAD, k * 1000)
        writer.flush()  # one chunk, sealed: the data buffer is empty again
    gc.collect()
    return tracemalloc.get_traced_memory()[0]


def test_the_writer_heap_does_not_grow_with_its_chunks(tmp_path: Path) -> None:
    """Over 1000 chunks (300 to 1300, or 1300 to 2300) the heap may not grow by more than 16
    bytes a chunk (the chunk indexes alone, held as mcap records and their bytes, take about
    600, in both spans). The better span is taken: a one-off resize of a process-wide table
    (the interned strings, grown by earlier tests) can fall in either, but not a slope."""
    out = tmp_path / "long"
    tracemalloc.start()
    try:
        with BagWriter(out, flush_interval_s=None) as writer:
            for topic in TOPICS:
                writer.add_topic(topic, "std_msgs/msg/String")
            marks = [_heap_after(writer, 300, 0), _heap_after(writer, 1000, 300),
                     _heap_after(writer, 1000, 1300)]
    finally:
        tracemalloc.stop()
    growth = min(b - a for a, b in pairwise(marks))
    assert growth < 16 * 1000, f"+{growth / 1000:.0f} B per chunk"
    assert list(out.iterdir()) == [out / "long_0.mcap", out / "metadata.yaml"]  # nothing left
    with (out / "long_0.mcap").open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and len(summary.chunk_indexes) == 2300
    assert summary.statistics is not None and summary.statistics.message_count == 2300
    with Reader(out) as reader:
        assert reader.message_count == 2300
        assert [t for _, t, _ in reader.messages()] == [k * 1000 for k in range(2300)]
