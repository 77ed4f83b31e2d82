"""Compressed chunks (none, lz4, zstd) and split bags: what every reader reads, and repair."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import pytest
import yaml
from mcap.reader import make_reader
from msgs.test_bag import TE_NS, by_topic, expected, read_with_rosbags, sample_messages, write_bag
from rosbags.rosbag2 import Reader

from hydro_msgs_py import bag
from hydro_msgs_py.bag import BagError
from hydro_msgs_py.bag.options import add_arguments, bag_options
from hydro_msgs_py.bag.reader import read_files
from hydro_msgs_py.bag.repair import repair

from support.bags import chunk_indexes

COMPRESSIONS = [("none", ""), ("lz4", "lz4"), ("zstd", "zstd")]


def mcap_messages(directory: Path) -> list[tuple[str, Any]]:
    """Every message of every storage file (in metadata.yaml's order), decoded by mcap_ros2
    through the mcap reader."""
    from mcap_ros2.decoder import DecoderFactory

    out = []
    for name in metadata(directory)["relative_file_paths"]:
        path = directory / name
        with path.open("rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            out += [(c.topic, m) for _, c, _, m in reader.iter_decoded_messages()]
    return out


def chunk_compressions(path: Path) -> set[str]:
    return {c.compression for c in chunk_indexes(path)}


def metadata(directory: Path) -> dict[str, Any]:
    text = (directory / "metadata.yaml").read_text()
    info: dict[str, Any] = yaml.safe_load(text)["rosbag2_bagfile_information"]
    return info


@pytest.mark.parametrize(("option", "mcap_name"), COMPRESSIONS)
def test_every_reader_reads_a_compressed_bag(tmp_path: Path, option: str,
                                             mcap_name: str) -> None:
    messages = sample_messages(400, seed=7)
    write_bag(tmp_path / "run", messages, compression=option, chunk_size=16 * 1024).close()
    assert chunk_compressions(tmp_path / "run" / "run_0.mcap") == {mcap_name}
    assert by_topic([(m.topic, m.message) for m in bag.read_messages(tmp_path / "run")]) \
        == expected(messages)
    assert by_topic(read_with_rosbags(tmp_path / "run").messages) == expected(messages)
    assert by_topic(mcap_messages(tmp_path / "run")) == expected(messages)
    bag.verify_bag(tmp_path / "run")
    info = metadata(tmp_path / "run")  # storage-level compression, as rosbag2's MCAP storage
    assert (info["compression_format"], info["compression_mode"]) == ("", "")


def test_compression_shrinks_the_bag(tmp_path: Path) -> None:
    messages = sample_messages(2000, seed=1)
    sizes = {}
    for option, _ in COMPRESSIONS:
        write_bag(tmp_path / option, messages, compression=option).close()
        sizes[option] = (tmp_path / option / f"{option}_0.mcap").stat().st_size
    assert sizes["zstd"] < sizes["none"] and sizes["lz4"] < sizes["none"]


@pytest.mark.parametrize(("option", "mcap_name"), COMPRESSIONS[1:])
def test_repair_of_a_torn_compressed_chunk_keeps_the_others(tmp_path: Path, option: str,
                                                            mcap_name: str) -> None:
    messages = sample_messages(600, seed=5)
    write_bag(tmp_path / "run", messages, compression=option, chunk_size=8 * 1024).close()
    path = tmp_path / "run" / "run_0.mcap"
    chunks = chunk_indexes(path)
    assert len(chunks) > 4, "the test needs several chunks"
    cut = chunks[3]
    with path.open("r+b") as stream:
        stream.truncate(cut.chunk_start_offset + cut.chunk_length // 2)
    with pytest.raises(BagError, match="hydro repair"):
        bag.verify_bag(tmp_path / "run")
    held = bag.repair_bag(tmp_path / "run")
    got = list(bag.read_messages(tmp_path / "run"))
    assert 0 < held == len(got) < len(messages)
    assert read_with_rosbags(tmp_path / "run").message_count == held
    assert chunk_compressions(path) == {mcap_name}  # rewritten with its compression
    # what was kept is what was written, message for message, in the first chunks
    written = [(t, k) for t, k, _ in messages]
    assert sorted((m.topic, m.log_time_ns // TE_NS) for m in got) == sorted(written[:held])


def test_a_bit_flipped_in_a_compressed_chunk_is_a_bad_chunk(tmp_path: Path) -> None:
    write_bag(tmp_path / "run", sample_messages(600, seed=4), compression="zstd",
              chunk_size=8 * 1024).close()
    path = tmp_path / "run" / "run_0.mcap"
    chunk = chunk_indexes(path)[2]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 20] ^= 0x10
    path.write_bytes(bytes(data))
    with pytest.raises(BagError, match="chunk 3"):
        bag.verify_bag(tmp_path / "run")
    repaired = repair(tmp_path / "run")
    assert repaired.rewritten and any("chunk 3" in p for p in repaired.problems)
    bag.verify_bag(tmp_path / "run")


def split_bag(directory: Path, option: str = "zstd", **limits: Any) -> list[tuple[str, int, Any]]:
    """A bag split into several files, with a metadata record and an attachment added at its
    start and a metadata record at its end."""
    messages = sample_messages(1500, seed=9)
    writer = bag.BagWriter(directory, compression=option, chunk_size=8 * 1024,
                           flush_interval_s=None, **limits)  # chunks by size alone
    writer.add_metadata("hydro_run", {"config": "fig7.yaml"})
    writer.add_attachment("fig7.yaml", b"te: 2.0e-5\n", "application/yaml")
    from hydro_msgs_py import qos, topics

    for topic in topics.ALL_TOPICS:
        writer.add_topic(topic, topics.MESSAGE_TYPES[topic], [qos.qos_for(topic, qos.LOCKSTEP)])
    for topic, k, msg in messages:
        writer.write(topic, bag.serialize(msg), log_time_ns=k * TE_NS)
    writer.add_metadata("hydro_summary", {"status": "PASSED"})
    writer.close()
    return messages


@pytest.mark.parametrize("limits", [{"max_bag_size": 40_000}, {"max_bag_duration": 0.03}])
@pytest.mark.parametrize("option", ["none", "zstd"])
def test_a_split_bag_reads_as_one_bag(tmp_path: Path, limits: dict[str, Any],
                                      option: str) -> None:
    messages = split_bag(tmp_path / "run", option, **limits)
    info = metadata(tmp_path / "run")
    names = info["relative_file_paths"]
    assert len(names) > 2 and names == [f"run_{i}.mcap" for i in range(len(names))]
    assert sorted(p.name for p in (tmp_path / "run").glob("*.mcap")) == sorted(names)
    assert [f["path"] for f in info["files"]] == names
    assert sum(f["message_count"] for f in info["files"]) == info["message_count"] \
        == len(messages)
    if "max_bag_duration" in limits:  # each file but the last spans the duration or more
        spans = [f["duration"]["nanoseconds"] for f in info["files"]]
        assert all(span >= 0.03e9 - TE_NS for span in spans[:-1])
    with Reader(tmp_path / "run") as reader:  # rosbags: one bag over every file
        assert reader.message_count == len(messages)
        assert len(list(reader.messages())) == len(messages)
    assert by_topic(read_with_rosbags(tmp_path / "run").messages) == expected(messages)
    assert by_topic(mcap_messages(tmp_path / "run")) == expected(messages)
    view = bag.read_bag(tmp_path / "run")
    assert by_topic([(m.topic, m.message) for m in view.messages]) == expected(messages)
    assert [a.name for a in view.attachments] == ["fig7.yaml"]
    assert view.metadata["hydro_run"] == {"config": "fig7.yaml"}
    assert view.metadata["hydro_summary"] == {"status": "PASSED"}
    # each file stands alone: the run's records from the start are in every one
    for name in names:
        alone = read_files([tmp_path / "run" / name])
        assert alone.metadata["hydro_run"] == {"config": "fig7.yaml"}
        assert [a.name for a in alone.attachments] == ["fig7.yaml"]
    last = read_files([tmp_path / "run" / names[-1]])
    assert last.metadata["hydro_summary"] == {"status": "PASSED"}


def test_a_split_bag_cut_in_its_last_file_is_repaired_across_files(tmp_path: Path) -> None:
    messages = split_bag(tmp_path / "run", "zstd", max_bag_size=40_000)
    info = metadata(tmp_path / "run")
    names = info["relative_file_paths"]
    assert info["files"][-1]["message_count"] > 0
    last = tmp_path / "run" / names[-1]
    chunk = chunk_indexes(last)[-1]  # cut inside its last chunk (of messages: the close's)
    last.write_bytes(last.read_bytes()[: chunk.chunk_start_offset + chunk.chunk_length // 2])
    with pytest.raises(BagError, match="hydro repair"):
        bag.verify_bag(tmp_path / "run")
    held = bag.repair_bag(tmp_path / "run")
    assert len(messages) > held > 0
    info = metadata(tmp_path / "run")
    assert info["relative_file_paths"] == names and info["message_count"] == held
    assert read_with_rosbags(tmp_path / "run").message_count == held
    assert len(bag.read_bag(tmp_path / "run").messages) == held


def test_the_writer_refuses_a_negative_limit(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="negative"):
        bag.BagWriter(tmp_path / "bad", max_bag_size=-1)


def test_the_options_parse_as_ros2_bag_record_names_them() -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert bag_options(parser.parse_args([])) == {
        "compression": "zstd", "max_bag_size": 0, "max_bag_duration": 0.0}
    given = parser.parse_args(["--compression", "lz4", "--max-bag-size", "1000000",
                               "--max-bag-duration", "30"])
    assert bag_options(given) == {"compression": "lz4", "max_bag_size": 1_000_000,
                                  "max_bag_duration": 30.0}
    with pytest.raises(SystemExit):
        parser.parse_args(["--compression", "gzip"])
