"""One MCAP chunk of messages given as CDR bytes, built in one pass (BagWriter's uncompressed
path): the Message records laid end to end and their per-channel index, the same records
mcap's ChunkBuilder writes for the same messages (docs/performance.md).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from hydro_msgs_py.chunks import MESSAGE_OPCODE, PreparedChunk

_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel id, sequence, log and publish time

Message = tuple[int, int, int, int, bytes]
"""(channel id, sequence, log time [ns], publish time [ns], CDR bytes)."""


def message_chunk(messages: Sequence[Message]) -> PreparedChunk:
    """The chunk of ``messages`` (at least one), in the order given.

    Args:
        messages: (channel id, sequence, log time [ns], publish time [ns], CDR bytes) each.

    Returns:
        The chunk's records, its first and last log time, messages per channel and the
        per-channel index of log times and record offsets.

    Raises:
        ValueError: ``messages`` is empty.
    """
    parts: list[bytes] = []
    times: dict[int, list[int]] = {}
    offsets: dict[int, list[int]] = {}
    at = 0
    pack = _HEAD.pack
    for channel, sequence, log_ns, publish_ns, data in messages:
        head = pack(MESSAGE_OPCODE, _HEAD.size - 9 + len(data), channel, sequence, log_ns,
                    publish_ns)
        parts += (head, data)
        times.setdefault(channel, []).append(log_ns)
        offsets.setdefault(channel, []).append(at)
        at += len(head) + len(data)
    logs = [m[2] for m in messages]
    index = {c: (np.array(t, dtype=np.uint64), np.array(offsets[c], dtype=np.uint64))
             for c, t in times.items()}
    return PreparedChunk(b"".join(parts), min(logs), max(logs),
                         {c: len(t) for c, t in times.items()}, index)
