"""Every sample of every rig topic of a composed run, one MCAP chunk per block of samples
(:class:`BlockRecorder`), with the topic graph's content sample for sample, and the messages no
block holds (:class:`EventLog`); docs/design.md, "The composed rig".
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hydro_bringup.closed_loop.blocks import Block, copy_block, join_blocks
from hydro_msgs_py import bag, cdr, convert, topics
from hydro_msgs_py.bag import BagWriter
from hydro_msgs_py.chunks import ChunkBuilder, FixedMessage
from hydro_msgs_py.qos import LOCKSTEP, qos_for
from hydro_node_common import CONTROLLER_STATE_QOS, DIAGNOSTICS, DIAGNOSTICS_QOS
from hydro_plant.params import Array

PUBLISHED, COMMANDED = 2, 3  # the columns of Block.measured that say who published a sample
KEPT_BY: dict[str, int] = {topics.POSITION: PUBLISHED, topics.PRESSURE_DIFFERENCE: PUBLISHED,
                           topics.ESTIMATE: PUBLISHED, topics.COMMAND: COMMANDED}
"""Topic -> the column of Block.measured saying whether a sample has a message on it: a sample
the sensor dropped has no measurement, estimate or command (nobody answers it); a sample no
controller commanded (none active) has no command. The other topics have every sample."""

EVENT_TOPICS: tuple[tuple[str, str, Any], ...] = (
    (topics.CONTROLLER_STATE, "diagnostic_msgs/msg/DiagnosticStatus", CONTROLLER_STATE_QOS),
    (DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTICS_QOS))
"""The event topics of a composed bag: (topic, type, QoS), as the graph's recorder adds them."""


def message_counts(block: Block, recorded: Iterable[str]) -> dict[str, int]:
    """How many messages each recorded topic has in ``block``."""
    return {t: block.n if t not in KEPT_BY else int(np.count_nonzero(block.measured[:, KEPT_BY[t]]))
            for t in recorded}

Values = Callable[[Block], Array | None]
"""A topic's doubles for a block: (n, count) in the order of its layout."""


def _pressure(k: int, te_ns: int, values: Sequence[float]) -> bytes:
    return bag.serialize(convert.pressure_msg(k, te_ns, values[0]))


def _clock(k: int, te_ns: int, values: Sequence[float]) -> bytes:
    return cdr.clock_cdr(*cdr.stamp(k, te_ns))


def _estimate(k: int, te_ns: int, values: Sequence[float]) -> bytes:
    return cdr.ESTIMATE.encode(k, te_ns, (*values, 0.0))


def rig_messages(ideal: bool, S: float, sender: str) -> dict[str, tuple[FixedMessage, Values]]:
    """Topic -> (its layout, its values of a block), in the order the plant, the observer
    and the controller publish a sample's messages."""
    position = cdr.POSITION_VELOCITY if ideal else cdr.POSITION

    def measured(b: Block) -> Array:
        return np.stack((b.measured[:, 0], b.x[:, 1]), axis=1) if ideal else b.measured[:, :1]

    return {
        topics.TRUTH: (FixedMessage.of(cdr.TRUTH.encode, 3),
                       lambda b: np.stack((b.x[:, 2], b.x[:, 1], S * b.x[:, 0]), axis=1)),
        topics.CLOCK: (FixedMessage.of(_clock, 0), lambda b: None),
        topics.PRESSURE_DIFFERENCE: (FixedMessage.of(_pressure, 1), lambda b: b.measured[:, 1:2]),
        topics.POSITION: (FixedMessage.of(position.encode, 2 if ideal else 1), measured),
        topics.ESTIMATE: (FixedMessage.of(_estimate, 3), lambda b: b.z_hat[:, [2, 0, 1]]),
        topics.COMMAND: (FixedMessage.of(cdr.command_layout(sender).encode, 1),
                         lambda b: b.u[:, None]),
    }


class BlockRecorder:
    """Writes each block of the composed loop to ``writer`` as one chunk of the rig topics."""

    def __init__(self, writer: BagWriter, recorded: Mapping[str, str], timing: str, te: float,
                 ideal: bool, S: float, sender: str = topics.DEFAULT_CONTROLLER,
                 namespace: str = "", chunk_samples: int = 1, events: bool = False) -> None:
        """``recorded``: topic -> type, the topology's recorded topics (added to the bag);
        ``events``: /diagnostics and /hydro/controller/state too (:meth:`write_event`)."""
        self.writer, self.te_ns, self.timing = writer, convert.period_ns(te), timing
        self.recorded = dict(recorded)
        self.ideal, self.S, self.namespace = ideal, S, namespace
        self.names = {t: topics.namespaced(t, namespace) for t in recorded}
        for topic, type_name in recorded.items():
            writer.add_topic(self.names[topic], type_name, [qos_for(topic, timing)])
        self.counts = dict.fromkeys(recorded, 0)
        self.chunk_samples = chunk_samples
        if events:  # the graph recorder's channels
            for topic, type_name, qos in EVENT_TOPICS:
                self.names[topic] = topics.namespaced(topic, namespace)
                writer.add_topic(self.names[topic], type_name, [qos])
        self._pending: list[tuple[Block, Array]] = []
        self._pending_n = 0
        self.sender = ""
        self.set_sender(sender)

    def set_sender(self, sender: str) -> None:
        """The controller whose name the commands carry from the next block on (a switch)."""
        if sender == self.sender:
            return
        if self.sender:
            self.flush()  # the samples so far under the name they were computed under
        self.sender = sender
        messages = rig_messages(self.ideal, self.S, sender)
        self._order = [t for t in messages if t in self.recorded]  # the plant's order first
        self._values = [messages[t][1] for t in self._order]
        self._kept_by = [(i, KEPT_BY[t]) for i, t in enumerate(self._order) if t in KEPT_BY]
        self._builder = ChunkBuilder([(self.writer.channel_id(self.names[t]), messages[t][0])
                                      for t in self._order])

    def write_event(self, topic: str, data: bytes, log_ns: int) -> None:
        """A message of ``topic`` (its CDR bytes) at ``log_ns``: an event topic's, or a
        foreign command (dropped where the command topic is not recorded)."""
        name = self.names.get(topic)
        if name is not None:
            self.writer.write(name, data, log_ns)

    def record(self, block: Block, log_ns: Array | None = None) -> None:
        """Block ``block``, in the next chunk; ``log_ns``: its samples' log times (realtime; t_k
        by default, the lockstep recorder's). A chunk is written once it holds chunk_samples
        (a realtime tick's few samples wait for more: a chunk costs ~100 us of its own)."""
        if block.n == 0:
            return
        if log_ns is None:
            log_ns = np.arange(block.k0, block.k0 + block.n, dtype=np.int64) * self.te_ns
        times = np.asarray(log_ns, dtype=np.int64)
        if not self._pending and block.n >= self.chunk_samples:
            self._write(block, times)  # nothing waits: the loop's buffers, no copy
            return
        self._pending.append((copy_block(block), times))
        self._pending_n += block.n
        if self._pending_n >= self.chunk_samples:
            self.flush()

    def flush(self) -> None:
        """Write what waits as one chunk."""
        if not self._pending:
            return
        block = join_blocks([b for b, _ in self._pending])
        log_ns = np.concatenate([t for _, t in self._pending])
        self._pending, self._pending_n = [], 0
        self._write(block, log_ns)

    def _write(self, block: Block, log_ns: Array) -> None:
        kept = None
        if not np.all(block.measured[:, PUBLISHED:COMMANDED + 1]):
            kept = np.ones((block.n, len(self._order)), dtype=bool)
            for i, column in self._kept_by:
                kept[:, i] = block.measured[:, column] != 0.0
        chunk = self._builder.build(block.k0, self.te_ns, log_ns,
                                    [values(block) for values in self._values],
                                    [self.counts[t] for t in self._order], kept)
        self.writer.write_chunk(chunk)
        for i, topic in enumerate(self._order):
            self.counts[topic] += block.n if kept is None else int(kept[:, i].sum())


RECORDER_CALLS = ("set_sender", "write_event")
"""The bags' calls that go to the BlockRecorder (the others to its BagWriter)."""


class EventLog:
    """The messages no block holds on their way to the bag: added by the ROS threads and the
    loop's (:meth:`add`, the faces' Recorder), taken by the loop's thread, which alone writes
    the bag (a BagWriter is not thread-safe; the bag process's pipe has one writer). Log time
    as the graph's recorder gives it: in lockstep an event's the latest sample's time
    (``sample()``: the loop's next sample) and a command's its own stamp, in realtime the
    system clock when it was published or received."""

    def __init__(self, timing: str, te_ns: int, sample: Callable[[], int]) -> None:
        self._lockstep, self._te_ns, self._sample = timing == LOCKSTEP, te_ns, sample
        self._queue: deque[tuple[str, bytes, int]] = deque()

    def add(self, topic: str, data: bytes) -> None:
        """A message of ``topic`` (rig name): an event topic's or a foreign command."""
        if not self._lockstep:
            log_ns = time.time_ns()
        elif topic == topics.COMMAND:
            log_ns = max(cdr.stamp_ns(data) if len(data) >= 12 else -1, 0)
        else:
            log_ns = max(self._sample() - 1, 0) * self._te_ns
        self._queue.append((topic, data, log_ns))

    def take(self) -> list[tuple[str, bytes, int]]:
        """The messages added since the last call, in order."""
        out = []
        while self._queue:
            out.append(self._queue.popleft())
        return out


class LocalBag:
    """The bag in this process (lockstep): a BagWriter and its BlockRecorder."""

    def __init__(self, directory: Path, recorder: dict[str, Any],
                 events: EventLog | None = None,
                 bag_options: Mapping[str, Any] | None = None) -> None:
        """``recorder``: BlockRecorder's arguments but the writer; ``events``: the messages
        no block holds, written with each block and at the end; ``bag_options``: BagWriter's
        keyword arguments (compression, split limits)."""
        self.writer = BagWriter(directory, **(bag_options or {}))
        self.recorder = BlockRecorder(self.writer, **recorder, events=events is not None)
        self.events = events

    def call(self, name: str, *args: Any) -> None:
        """BagWriter.<name>(*args), or the recorder's (RECORDER_CALLS)."""
        target = self.recorder if name in RECORDER_CALLS else self.writer
        getattr(target, name)(*args)

    def _write_events(self) -> None:
        if self.events is not None:
            for topic, data, log_ns in self.events.take():
                self.recorder.write_event(topic, data, log_ns)

    def record(self, block: Block, log_ns: Any) -> None:
        self._write_events()
        self.recorder.record(block, log_ns)

    def close(self) -> None:
        if self.writer.failure is not None:  # closed at its last complete chunk already
            return
        try:
            self._write_events()
            self.recorder.flush()
        finally:
            self.writer.close()
