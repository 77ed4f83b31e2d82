"""What each standard reader finds in a bag, next to what its metadata.yaml claims."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import yaml
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader


def chunk_indexes(path: Path) -> list[Any]:
    """The chunk indexes of the MCAP file ``path``'s summary, in file order."""
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None, f"{path}: no summary"
    return sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


def metadata_counts(directory: Path) -> dict[str, int]:
    """Topic -> message count, as metadata.yaml says (topics without messages left out)."""
    info = yaml.safe_load((directory / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in info["topics_with_message_count"] if t["message_count"]}
    assert sum(counts.values()) == info["message_count"]
    return counts


def reader_counts(directory: Path) -> dict[str, dict[str, int]]:
    """Topic -> messages read, by rosbags (AnyReader, over metadata.yaml), by the mcap reader
    (in log-time order) and by mcap_ros2 (decoding each message), each file metadata.yaml
    lists; a reader that refuses the bag raises."""
    info = yaml.safe_load((directory / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    files = [directory / name for name in info["relative_file_paths"]]  # a split bag: several
    with AnyReader([directory]) as reader:
        rosbags = Counter(c.topic for c, _, _ in reader.messages())
    mcap: Counter[str] = Counter()
    decoded: Counter[str] = Counter()
    for mcap_file in files:
        with mcap_file.open("rb") as stream:
            mcap.update(c.topic for _, c, _ in make_reader(stream).iter_messages(
                log_time_order=True))
        decoded.update(m.channel.topic for m in read_ros2_messages(str(mcap_file)))
    return {"rosbags": dict(rosbags), "mcap": dict(mcap), "mcap_ros2": dict(decoded)}
