"""Tests of hydro_msgs_py.bag: bags that rosbags and mcap_ros2 both read, and survive a kill.

Messages are serialized by rclpy (bag.serialize: serialize_message cut to the CDR length, the
bytes a raw subscription receives). rclpy leaves CDR alignment padding uninitialised, so the
tests compare decoded values (bit for bit), never bytes.
"""

from __future__ import annotations

import os
import shutil
import signal
import struct
import subprocess
import sys
import textwrap
import time
from collections import defaultdict
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
import rclpy
import yaml
from mcap.reader import make_reader
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import serialize_message
from rosbags.interfaces import ConnectionExtRosbag2, QosDurability, QosHistory, QosReliability
from rosbags.rosbag2 import Reader
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import JointState

import hydro_msgs_py
from hydro_msgs_py import bag, convert, qos, topics
from hydro_msgs_py.bag import BagError, BagWriter

from support.bags import chunk_indexes, metadata_counts, reader_counts

TE_NS = 100_000
S = 1.1309733552923255e-3
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def bits(value: float) -> int:
    return int.from_bytes(struct.pack("<d", value), "little")


def sample_messages(count: int, seed: int = 0) -> list[tuple[str, int, Any]]:
    """(topic, k, rclpy message) for ``count`` samples of every topic, random doubles."""
    rng = np.random.default_rng(seed)
    out: list[tuple[str, int, Any]] = []
    for k in range(count):
        x = rng.standard_normal(3) * [1e6, 0.1, 0.05]
        zhat = x + rng.standard_normal(3) * [1e3, 1e-3, 1e-4]
        x2 = float(x[1]) if k % 2 else None  # with and without the ideal-sensor velocity
        out += [
            (topics.POSITION, k, convert.position_msg(k, TE_NS, float(x[2]), x2)),
            (topics.PRESSURE_DIFFERENCE, k, convert.pressure_msg(k, TE_NS, float(x[0]))),
            (topics.TRUTH, k, convert.truth_msg(k, TE_NS, x, S)),
            (topics.ESTIMATE, k, convert.estimate_msg(k, TE_NS, zhat)),
            (topics.COMMAND, k, convert.command_msg(k, TE_NS, float(rng.standard_normal()))),
            (topics.CLOCK, k, convert.clock_msg(k, TE_NS)),
        ]
    return out


def values(topic: str, msg: Any) -> tuple[Any, ...]:
    """What a message says, read through the contract's readers, floats as bit patterns."""
    if topic == topics.POSITION:
        k, x3, x2 = convert.read_position(msg, TE_NS)
        return k, bits(x3), None if x2 is None else bits(x2)
    if topic == topics.PRESSURE_DIFFERENCE:
        k, x1 = convert.read_pressure(msg, TE_NS)
        return k, bits(x1)
    if topic == topics.TRUTH:
        k, *state = convert.read_truth(msg, TE_NS)
        return k, *map(bits, state)
    if topic == topics.ESTIMATE:
        k, zhat = convert.read_estimate(msg, TE_NS)
        return k, *map(bits, zhat.tolist())
    if topic == topics.COMMAND:
        k, u = convert.read_command(msg, TE_NS)
        return k, bits(u)
    return (convert.sample_index(msg.clock, TE_NS),)


def by_topic(items: list[tuple[str, Any]]) -> dict[str, list[tuple[Any, ...]]]:
    grouped: dict[str, list[tuple[Any, ...]]] = defaultdict(list)
    for topic, msg in items:
        grouped[topic].append(values(topic, msg))
    return dict(grouped)


def write_bag(directory: Path, messages: list[tuple[str, int, Any]], **options: Any) -> BagWriter:
    """Record ``messages`` with every topic declared as the recorder declares it; not closed."""
    writer = BagWriter(directory, **options)
    for topic in topics.ALL_TOPICS:
        writer.add_topic(topic, topics.MESSAGE_TYPES[topic], [qos.qos_for(topic, qos.LOCKSTEP)])
    for topic, k, msg in messages:
        writer.write(topic, bag.serialize(msg), log_time_ns=k * TE_NS)
    return writer


class RosbagsView(NamedTuple):
    """What rosbags reads from a bag directory."""

    messages: list[tuple[str, Any]]
    message_count: int
    counts: dict[str, int]


def read_with_rosbags(directory: Path) -> RosbagsView:
    """Decode every message with rosbags' own Jazzy types (not with the bag's schemas)."""
    with Reader(directory) as reader:
        decoded = [
            (c.topic, TYPESTORE.deserialize_cdr(raw, c.msgtype)) for c, _, raw in reader.messages()
        ]
        return RosbagsView(
            decoded, reader.message_count, {c.topic: c.msgcount for c in reader.connections}
        )


def read_with_mcap_ros2(directory: Path) -> list[tuple[str, Any]]:
    return [(m.topic, m.message) for m in bag.read_messages(directory)]


def expected(messages: list[tuple[str, int, Any]]) -> dict[str, list[tuple[Any, ...]]]:
    return by_topic([(topic, msg) for topic, _, msg in messages])


# --- content ----------------------------------------------------------------------------


def test_both_readers_decode_what_was_recorded(tmp_path: Path) -> None:
    messages = sample_messages(300)
    write_bag(tmp_path / "run", messages).close()
    from_rosbags = read_with_rosbags(tmp_path / "run")
    from_mcap = read_with_mcap_ros2(tmp_path / "run")
    assert by_topic(from_rosbags.messages) == expected(messages)
    assert by_topic(from_mcap) == expected(messages)
    assert from_rosbags.message_count == len(messages) == 6 * 300
    assert from_rosbags.counts == dict.fromkeys(topics.ALL_TOPICS, 300)


def test_read_messages_filters_topics_and_orders_by_log_time(tmp_path: Path) -> None:
    write_bag(tmp_path / "run", sample_messages(20)).close()
    got = list(bag.read_messages(tmp_path / "run", topics=[topics.COMMAND, topics.CLOCK]))
    assert {m.topic for m in got} == {topics.COMMAND, topics.CLOCK}
    assert [m.log_time_ns for m in got] == sorted(m.log_time_ns for m in got)
    assert {m.type_name for m in got} == {"sensor_msgs/msg/JointState", "rosgraph_msgs/msg/Clock"}


def test_zstd_chunks_are_read_by_both(tmp_path: Path) -> None:
    messages = sample_messages(50, seed=2)
    write_bag(tmp_path / "run", messages, compression="zstd").close()
    assert by_topic(read_with_rosbags(tmp_path / "run").messages) == expected(messages)
    assert by_topic(read_with_mcap_ros2(tmp_path / "run")) == expected(messages)


# --- serialization -----------------------------------------------------------------------


def test_serialize_gives_the_exact_cdr_length() -> None:
    # rosbags' own serializer writes no trailing byte: its length is the CDR length.
    for topic, _, msg in sample_messages(4):
        data = bag.serialize(msg)
        msgtype = topics.MESSAGE_TYPES[topic]
        again = TYPESTORE.serialize_cdr(TYPESTORE.deserialize_cdr(data, msgtype), msgtype)
        assert len(data) == len(again) <= len(serialize_message(msg))
        assert values(topic, TYPESTORE.deserialize_cdr(data, msgtype)) == values(topic, msg)


def test_serialize_message_alone_leaves_bytes_rosbags_refuses(tmp_path: Path) -> None:
    msg = convert.position_msg(1, TE_NS, 0.5)  # empty velocity and effort arrays
    raw = serialize_message(msg)
    assert len(raw) > len(bag.serialize(msg))
    with pytest.raises(SerdeError, match="size mismatch"):
        TYPESTORE.deserialize_cdr(raw, "sensor_msgs/msg/JointState")
    with BagWriter(tmp_path / "run") as writer:  # mcap_ros2 ignores the trailing bytes
        writer.add_topic(topics.POSITION, topics.MESSAGE_TYPES[topics.POSITION])
        writer.write(topics.POSITION, raw, TE_NS)
    (got,) = bag.read_messages(tmp_path / "run")
    assert convert.read_position(got.message, TE_NS) == (1, 0.5, None)


def test_serialize_matches_what_a_raw_subscription_receives(ros_env: None) -> None:
    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("bag_serialize_check", context=context, enable_rosout=False)
        received: list[bytes] = []
        node.create_subscription(JointState, "/bag_serialize_check", received.append, 10, raw=True)
        publisher = node.create_publisher(JointState, "/bag_serialize_check", 10)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        sent = [
            convert.position_msg(1, TE_NS, 0.5),
            convert.estimate_msg(2, TE_NS, [1e6, 0.1, 0.0]),
        ]
        for msg in sent:
            publisher.publish(msg)
        while len(received) < len(sent) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert [len(r) for r in received] == [len(bag.serialize(m)) for m in sent]


# --- the rosbag2 layout -----------------------------------------------------------------


def test_metadata_yaml_has_the_jazzy_fields_and_rosbags_parses_them(tmp_path: Path) -> None:
    messages = sample_messages(10)
    write_bag(tmp_path / "run", messages).close()
    text = (tmp_path / "run" / "metadata.yaml").read_text()
    assert text.startswith(
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n"
    )
    info = yaml.safe_load(text)["rosbag2_bagfile_information"]
    assert list(info) == [
        "version", "storage_identifier", "duration", "starting_time", "message_count",
        "topics_with_message_count", "compression_format", "compression_mode",
        "relative_file_paths", "files", "custom_data", "ros_distro",
    ]  # fmt: skip
    assert info["duration"] == {"nanoseconds": 9 * TE_NS}
    assert info["starting_time"] == {"nanoseconds_since_epoch": 0}
    assert info["message_count"] == 60
    assert info["relative_file_paths"] == ["run_0.mcap"]
    assert info["files"] == [
        {
            "path": "run_0.mcap",
            "starting_time": {"nanoseconds_since_epoch": 0},
            "duration": {"nanoseconds": 9 * TE_NS},
            "message_count": 60,
        }
    ]
    assert (info["compression_format"], info["compression_mode"]) == ("", "")
    assert (info["custom_data"], info["ros_distro"]) == (None, "jazzy")
    entry = info["topics_with_message_count"][0]
    assert entry["message_count"] == 10
    assert entry["topic_metadata"]["name"] == topics.POSITION
    assert entry["topic_metadata"]["serialization_format"] == "cdr"
    assert entry["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "reliable"

    with Reader(tmp_path / "run") as reader:
        assert (reader.message_count, reader.start_time) == (60, 0)
        assert reader.duration == 9 * TE_NS + 1  # rosbags counts the end inclusively
        assert reader.ros_distro == "jazzy"
        for connection in reader.connections:
            assert connection.digest == TYPESTORE.hash_rihs01(connection.msgtype)
            assert isinstance(connection.ext, ConnectionExtRosbag2)
            (offered,) = connection.ext.offered_qos_profiles
            profile = qos.qos_for(connection.topic, qos.LOCKSTEP)
            assert offered.history == QosHistory.KEEP_LAST
            assert offered.depth == profile.depth
            assert offered.reliability == QosReliability[profile.reliability.name]
            assert offered.durability == QosDurability.VOLATILE


def test_metadata_is_safe_dump_text_that_every_reader_opens(tmp_path: Path) -> None:
    """metadata.yaml and the rosbag2 record are yaml.safe_dump's block text (no anchors, which
    a shared object would give); rosbags, the mcap reader and mcap_ros2 read the bag with the
    counts metadata.yaml claims, and the bag's messages carry their CDR bytes."""
    messages = sample_messages(40, seed=3)
    write_bag(tmp_path / "run", messages).close()
    text = (tmp_path / "run" / "metadata.yaml").read_text()
    info = yaml.safe_load(text)
    assert text == yaml.safe_dump(info, sort_keys=False, default_flow_style=False)
    assert "&" not in text and "*" not in text
    serialized = bag.read_metadata(tmp_path / "run")["rosbag2"]["serialized_metadata"]
    assert serialized + "\n" == yaml.safe_dump(info["rosbag2_bagfile_information"],
                                               sort_keys=False, default_flow_style=False)
    claimed = metadata_counts(tmp_path / "run")
    assert claimed == dict.fromkeys(topics.ALL_TOPICS, 40)
    assert reader_counts(tmp_path / "run") == dict.fromkeys(("rosbags", "mcap", "mcap_ros2"),
                                                             claimed)
    first = next(bag.read_messages(tmp_path / "run", topics=[topics.COMMAND]))
    with Reader(tmp_path / "run") as reader:
        (command,) = [c for c in reader.connections if c.topic == topics.COMMAND]
        _, log_time, raw = next(reader.messages(connections=[command]))
    assert (first.data, first.log_time_ns, first.publish_time_ns) == (raw, log_time, log_time)


def test_schemas_hold_the_full_ros2msg_definition(tmp_path: Path) -> None:
    write_bag(tmp_path / "run", sample_messages(1)).close()
    with (tmp_path / "run" / "run_0.mcap").open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    assert summary is not None
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == set(topics.MESSAGE_TYPES.values())
    joint_state = schemas["sensor_msgs/msg/JointState"]
    assert joint_state.encoding == "ros2msg"
    text = joint_state.data.decode()
    assert text.startswith((Path(sys.prefix) / "share/sensor_msgs/msg/JointState.msg").read_text())
    delimiter = "\n" + "=" * 80 + "\n"
    assert [part.split("\n")[0] for part in text.split(delimiter)[1:]] == [
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
    ]
    for name, schema in schemas.items():  # rosbags parses each into its Jazzy types
        parsed = get_types_from_msg(schema.data.decode(), name)
        assert parsed and all(parsed[t] == TYPESTORE.fielddefs[t] for t in parsed)
        assert name in parsed
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        offered = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert offered[0]["depth"] == qos.qos_for(channel.topic, qos.LOCKSTEP).depth
        msgtype = topics.MESSAGE_TYPES[channel.topic]
        assert channel.metadata["topic_type_hash"] == TYPESTORE.hash_rihs01(msgtype)


def test_rosbag2_record_holds_the_serialized_metadata(tmp_path: Path) -> None:
    write_bag(tmp_path / "run", sample_messages(3)).close()
    serialized = bag.read_metadata(tmp_path / "run")["rosbag2"]["serialized_metadata"]
    on_disk = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())
    assert yaml.safe_load(serialized) == on_disk["rosbag2_bagfile_information"]


def test_metadata_records_and_attachments(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "run") as writer:
        writer.add_metadata("scenario", {"name": "fig7", "Te": "1.0e-4"})
        writer.add_attachment("scenario.yaml", b"/**: {}\n", "application/yaml")
        with pytest.raises(BagError, match="reserved or taken"):
            writer.add_metadata("rosbag2", {})
        with pytest.raises(BagError, match="reserved or taken"):
            writer.add_metadata("scenario", {})
    assert bag.read_metadata(tmp_path / "run")["scenario"] == {"name": "fig7", "Te": "1.0e-4"}
    with (tmp_path / "run" / "run_0.mcap").open("rb") as stream:
        (attachment,) = make_reader(stream).iter_attachments()
    assert (attachment.name, attachment.media_type, attachment.data) == (
        "scenario.yaml",
        "application/yaml",
        b"/**: {}\n",
    )


def test_empty_bag_opens(tmp_path: Path) -> None:
    BagWriter(tmp_path / "run").close()
    info = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())
    assert info["rosbag2_bagfile_information"]["message_count"] == 0
    with Reader(tmp_path / "run") as reader:
        assert reader.message_count == 0


def test_writer_refuses_misuse(tmp_path: Path) -> None:
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(BagError, match="not empty"):
        BagWriter(tmp_path / "full")
    with pytest.raises(BagError, match="compression"):
        BagWriter(tmp_path / "bad", compression="gzip")
    writer = BagWriter(tmp_path / "run")
    writer.add_topic(topics.COMMAND, topics.MESSAGE_TYPES[topics.COMMAND])
    with pytest.raises(BagError, match="already added"):
        writer.add_topic(topics.COMMAND, topics.MESSAGE_TYPES[topics.COMMAND])
    with pytest.raises(BagError, match="was not added"):
        writer.write(topics.CLOCK, b"", 0)
    with pytest.raises(BagError, match="not a message type name"):
        writer.add_topic("/x", "JointState")
    writer.close()
    with pytest.raises(BagError, match="closed"):
        writer.write(topics.COMMAND, b"", 0)


# --- crash safety -----------------------------------------------------------------------


def test_bag_of_a_running_writer_opens_with_what_was_flushed(tmp_path: Path) -> None:
    messages = sample_messages(40)
    writer = write_bag(tmp_path / "run", messages[:120], flush_interval_s=None)
    writer.flush()
    for topic, k, msg in messages[120:]:  # still in the open chunk, not on disk
        writer.write(topic, bag.serialize(msg), k * TE_NS)
    from_rosbags = read_with_rosbags(tmp_path / "run")
    assert by_topic(from_rosbags.messages) == expected(messages[:120])
    assert from_rosbags.message_count == 120
    assert by_topic(read_with_mcap_ros2(tmp_path / "run")) == expected(messages[:120])
    writer.close()
    assert by_topic(read_with_mcap_ros2(tmp_path / "run")) == expected(messages)


def test_time_based_flush_keeps_metadata_current(tmp_path: Path) -> None:
    writer = write_bag(tmp_path / "run", sample_messages(5), flush_interval_s=0.0)
    info = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())
    assert info["rosbag2_bagfile_information"]["message_count"] == 30
    assert len(read_with_rosbags(tmp_path / "run").messages) == 30
    writer.close()


KILLED_WRITER = """
import sys, time
from hydro_msgs_py import bag, convert, topics
writer = bag.BagWriter(sys.argv[1], flush_interval_s=None)
writer.add_topic(topics.COMMAND, topics.MESSAGE_TYPES[topics.COMMAND])
for k in range(int(sys.argv[2]) + 7):
    writer.write(topics.COMMAND, bag.serialize(convert.command_msg(k, 100_000, k / 8)), k)
    if k + 1 == int(sys.argv[2]):
        writer.flush()
print("ready", flush=True)
time.sleep(60)
"""


def test_killed_process_leaves_a_bag_that_opens_and_repairs(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(Path(hydro_msgs_py.__file__).parents[1]))
    child = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(KILLED_WRITER), str(tmp_path / "run"), "50"],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert child.stdout is not None and child.stdout.readline() == "ready\n"
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    # 50 messages were flushed before the kill; the 7 after them died with the process.
    from_rosbags = read_with_rosbags(tmp_path / "run")
    assert [convert.read_command(m, TE_NS) for _, m in from_rosbags.messages] == [
        (k, k / 8) for k in range(50)
    ]
    assert from_rosbags.message_count == 50
    assert bag.repair_bag(tmp_path / "run") == 50
    with (tmp_path / "run" / "run_0.mcap").open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 50
    assert len(read_with_mcap_ros2(tmp_path / "run")) == 50


def test_file_cut_mid_chunk_is_repaired_to_the_complete_chunks(tmp_path: Path) -> None:
    messages = sample_messages(400, seed=5)
    write_bag(tmp_path / "run", messages, chunk_size=8 * 1024).close()
    path = tmp_path / "run" / "run_0.mcap"
    chunks = chunk_indexes(path)
    assert len(chunks) > 4, "the test needs several chunks"
    cut = chunks[3]
    with path.open("r+b") as stream:
        stream.truncate(cut.chunk_start_offset + cut.chunk_length // 2)
    (tmp_path / "run" / "metadata.yaml").unlink()

    with pytest.raises(BagError, match=r"run `hydro repair .*run`"):
        list(bag.read_messages(tmp_path / "run"))
    kept = bag.repair_bag(tmp_path / "run")
    assert 0 < kept < len(messages)
    # The first three chunks survive whole: exactly the first `kept` messages written.
    assert by_topic(read_with_mcap_ros2(tmp_path / "run")) == expected(messages[:kept])
    from_rosbags = read_with_rosbags(tmp_path / "run")
    assert by_topic(from_rosbags.messages) == expected(messages[:kept])
    assert from_rosbags.message_count == kept
    info = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())
    counts = {
        t["topic_metadata"]["name"]: t["message_count"]
        for t in info["rosbag2_bagfile_information"]["topics_with_message_count"]
    }
    assert sum(counts.values()) == kept and list(counts) == list(topics.ALL_TOPICS)


def test_repair_of_a_complete_bag_only_rewrites_metadata(tmp_path: Path) -> None:
    write_bag(tmp_path / "run", sample_messages(10)).close()
    before = (tmp_path / "run" / "run_0.mcap").read_bytes()
    expected_yaml = (tmp_path / "run" / "metadata.yaml").read_text()
    (tmp_path / "run" / "metadata.yaml").unlink()
    assert bag.repair_bag(tmp_path / "run") == 60
    assert (tmp_path / "run" / "run_0.mcap").read_bytes() == before
    assert (tmp_path / "run" / "metadata.yaml").read_text() == expected_yaml


def test_repair_of_a_file_cut_inside_its_header_says_so(tmp_path: Path) -> None:
    write_bag(tmp_path / "run", sample_messages(1)).close()
    with (tmp_path / "run" / "run_0.mcap").open("r+b") as stream:
        stream.truncate(12)
    with pytest.raises(BagError, match="no readable MCAP header"):
        bag.repair_bag(tmp_path / "run")


def test_a_bag_killed_between_chunks_with_late_messages_opens_in_every_reader(
    tmp_path: Path,
) -> None:
    """Commands logged 30 samples late (as a recorder receives a slower topic): log times are
    not in file order across chunks, which rosbags reads only from an indexed file. Chunks
    close inside the writer's batches, so metadata.yaml must count the chunks, not the batch.
    The directory is copied while the writer is open: what a kill between chunks leaves."""
    messages = sample_messages(600, seed=3)
    late = [(t, k, m) for t, k, m in messages if t == topics.COMMAND]
    writer = write_bag(tmp_path / "run", [m for m in messages if m[0] != topics.COMMAND],
                       chunk_size=16 * 1024, flush_interval_s=None)
    for topic, k, msg in late:
        writer.write(topic, bag.serialize(msg), log_time_ns=k * TE_NS)
    for topic, k, msg in sample_messages(20, seed=4):  # past the last chunk: not on disk
        writer.write(topic, bag.serialize(msg), log_time_ns=(600 + k) * TE_NS)
    killed = tmp_path / "killed"
    shutil.copytree(tmp_path / "run", killed)
    writer.close()
    claimed = metadata_counts(killed)
    assert 0 < sum(claimed.values()) < len(messages) + 120
    assert reader_counts(killed) == dict.fromkeys(("rosbags", "mcap", "mcap_ros2"), claimed)
    assert reader_counts(tmp_path / "run")["rosbags"] == metadata_counts(tmp_path / "run")


# --- a full disk ----------------------------------------------------------------------------


def _disk_of(monkeypatch: pytest.MonkeyPatch, capacity: int) -> None:
    """The bag's file on a disk of ``capacity`` bytes: a write beyond it fails with ENOSPC
    (after writing what fits, as a real short write does)."""
    import errno

    from hydro_msgs_py.bag import sealed_file

    real = os.pwrite

    def pwrite(fd: int, data: Any, offset: int) -> int:
        room = capacity - offset
        if room >= len(data):
            return real(fd, data, offset)
        if room > 0:
            return real(fd, data[:room], offset)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(sealed_file.os, "pwrite", pwrite)


@pytest.mark.parametrize("flush_interval_s", [None, 1.0], ids=["seal_each_chunk", "seal_at_end"])
@pytest.mark.parametrize("fraction", [0.02, 0.3, 0.7, 0.99])
def test_a_full_disk_leaves_the_bag_of_its_last_complete_chunk(
    flush_interval_s: float | None, fraction: float, tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch
) -> None:
    """Seal by seal (flush_interval_s None) the write that fails is a chunk's; with all chunks
    waiting for one seal (a run shorter than flush_interval_s) it is the close's: either way
    BagWriteError (ENOSPC) in one line, the file the last state that fits, metadata.yaml
    counting exactly it, no .tmp."""
    import errno

    messages = sample_messages(300, seed=7)
    write_bag(tmp_path / "whole", messages, chunk_size=8 * 1024).close()
    size = (tmp_path / "whole" / "whole_0.mcap").stat().st_size
    _disk_of(monkeypatch, int(size * fraction))
    out = tmp_path / "run"
    with pytest.raises(bag.BagWriteError) as raised:
        write_bag(out, messages, chunk_size=8 * 1024, flush_interval_s=flush_interval_s).close()
    monkeypatch.undo()
    assert raised.value.errno == errno.ENOSPC
    line = str(raised.value)
    assert "\n" not in line and "No space left on device" in line
    assert sorted(p.name for p in out.iterdir()) == ["metadata.yaml", "run_0.mcap"]
    assert (out / "run_0.mcap").stat().st_size <= size * fraction
    claimed = metadata_counts(out)
    kept = sum(claimed.values())
    assert f"holds the {kept} messages" in line
    assert reader_counts(out) == dict.fromkeys(("rosbags", "mcap", "mcap_ros2"), claimed)
    bag.verify_bag(out)
    # the first messages written, in whole chunks: none lost before the last one kept
    assert by_topic(read_with_mcap_ros2(out)) == expected(messages[:kept])
    if fraction >= 0.3:
        assert kept > 0


def test_a_bag_fails_its_crc_where_one_bit_of_a_chunk_flips(tmp_path: Path) -> None:
    """The reader checks the chunk CRCs (the mcap reader alone reads the bit as data)."""
    write_bag(tmp_path / "run", sample_messages(300, seed=2), chunk_size=8 * 1024).close()
    path = tmp_path / "run" / "run_0.mcap"
    chunk = chunk_indexes(path)[2]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 1
    path.write_bytes(bytes(data))
    with pytest.raises(BagError, match=r"corrupt bag: chunk 3 \(byte \d+: CRC mismatch\)"):
        list(bag.read_messages(tmp_path / "run"))
    with pytest.raises(BagError, match="corrupt bag"):
        bag.read_metadata(tmp_path / "run")
