"""One pass through a bag (hydro_msgs_py.bag.read_bag): each storage file opened once, and the
view holds what the mcap reader reads from it (messages in its log-time order, metadata records,
attachments, summary); a list of files reads as one bag, file after file."""

from __future__ import annotations

import builtins
import io
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from hydro_msgs_py import bag, convert, qos, topics
from hydro_msgs_py.bag import BagError, BagWriter

from support.bags import chunk_indexes

TE_NS = 100_000


def _write(directory: Path, samples: int, late: int = 0, first: int = 0) -> None:
    """A bag of position and command messages, the commands logged ``late`` samples late
    (log times out of file order across chunks), with a metadata record and an attachment."""
    with BagWriter(directory, chunk_size=4 * 1024) as writer:
        for topic in (topics.POSITION, topics.COMMAND):
            writer.add_topic(topic, topics.MESSAGE_TYPES[topic], [qos.qos_for(topic, qos.LOCKSTEP)])
        writer.add_metadata("scenario", {"name": directory.name})
        writer.add_attachment(f"{directory.name}.yaml", b"/**: {}\n", "application/yaml")
        for k in range(first, first + samples):
            writer.write(topics.POSITION, bag.serialize(convert.position_msg(k, TE_NS, k / 8)),
                         log_time_ns=k * TE_NS)
            j = k - late
            if j >= first:
                writer.write(topics.COMMAND, bag.serialize(convert.command_msg(j, TE_NS, j / 4)),
                             log_time_ns=j * TE_NS)


def _with_mcap(path: Path) -> tuple[list[tuple[str, int, bytes]], dict[str, dict[str, str]],
                                    list[tuple[str, str, bytes]]]:
    """(topic, log time, data) of every message in the mcap reader's log-time order, the
    metadata records and the attachments, as the mcap reader reads them."""
    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        messages = [(c.topic, m.log_time, bytes(m.data))
                    for _, c, m, _ in reader.iter_decoded_messages(log_time_order=True)]
        metadata = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
        attachments = [(a.name, a.media_type, bytes(a.data)) for a in reader.iter_attachments()]
    return messages, metadata, attachments


def test_the_view_holds_what_the_mcap_reader_reads(tmp_path: Path) -> None:
    _write(tmp_path / "run", 400, late=30)
    view = bag.read_bag(tmp_path / "run")
    messages, metadata, attachments = _with_mcap(tmp_path / "run" / "run_0.mcap")
    assert len(messages) == 400 + 370
    assert [(m.topic, m.log_time_ns, m.data) for m in view.messages] == messages
    assert view.metadata == metadata and view.metadata["scenario"] == {"name": "run"}
    assert [tuple(a) for a in view.attachments] == attachments
    assert view.files == (tmp_path / "run" / "run_0.mcap",)
    (summary,) = view.summaries
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(messages)
    for topic in (topics.POSITION, topics.COMMAND):
        assert view.topic(topic) == tuple(m for m in view.messages if m.topic == topic)
    assert [convert.read_command(m.message, TE_NS) for m in view.topic(topics.COMMAND)] == [
        (j, j / 4) for j in range(370)]
    assert view.topic("/no/such/topic") == ()


def test_topics_pick_the_messages_decoded_and_none_still_checks_every_crc(
    tmp_path: Path,
) -> None:
    _write(tmp_path / "run", 100)
    commands = bag.read_bag(tmp_path / "run", topics=[topics.COMMAND])
    assert {m.topic for m in commands.messages} == {topics.COMMAND}
    assert len(commands.messages) == 100
    bare = bag.read_bag(tmp_path / "run", topics=())
    assert bare.messages == () and bare.metadata == commands.metadata
    path = tmp_path / "run" / "run_0.mcap"
    chunk = chunk_indexes(path)[1]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 1
    path.write_bytes(bytes(data))
    for wanted in (None, ()):
        with pytest.raises(BagError, match=r"corrupt bag: chunk 2 \(byte \d+: CRC mismatch\)"):
            bag.read_bag(tmp_path / "run", topics=wanted)


def test_each_storage_file_is_opened_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                          ) -> None:
    _write(tmp_path / "run", 200, late=3)
    opened: list[str] = []
    real_open, real_io_open = builtins.open, io.open

    def counting(real: Any) -> Any:
        def open_(file: Any, *args: Any, **kwargs: Any) -> Any:
            if str(file).endswith(".mcap"):
                opened.append(str(file))
            return real(file, *args, **kwargs)
        return open_

    monkeypatch.setattr(builtins, "open", counting(real_open))
    monkeypatch.setattr(io, "open", counting(real_io_open))
    view = bag.read_bag(tmp_path / "run")
    assert opened == [str(tmp_path / "run" / "run_0.mcap")]
    assert len(view.messages) == 200 + 197


def test_a_list_of_files_reads_as_one_bag_file_after_file(tmp_path: Path) -> None:
    _write(tmp_path / "a", 50)
    _write(tmp_path / "b", 30, first=50)
    files = [tmp_path / "a" / "a_0.mcap", tmp_path / "b" / "b_0.mcap"]
    view = bag.read_files(files)
    assert view.files == tuple(files) and len(view.summaries) == 2
    first, second = (bag.read_bag(tmp_path / name) for name in ("a", "b"))
    def seen(messages: tuple[bag.BagMessage, ...]) -> list[tuple[str, int, bytes]]:
        return [(m.topic, m.log_time_ns, m.data) for m in messages]

    assert seen(view.messages) == seen(first.messages) + seen(second.messages)
    assert view.metadata["scenario"] == {"name": "b"}  # the later file's record wins
    assert view.attachments == first.attachments + second.attachments
    assert [m.log_time_ns for m in view.topic(topics.POSITION)] == [
        k * TE_NS for k in range(80)]
