"""A split, zstd-compressed bag of the composed rig: rosbags reads it as one bag, and hydro
report, replay and --from-bag take it as they take the same run in one file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from rosbags.rosbag2 import Reader

from hydro_bringup import cli
from hydro_bringup.analysis import report
from hydro_bringup.analysis.bagdata import load_bag
from hydro_bringup.running.rerun import rerun_config
from hydro_msgs_py import bag, topics

CONFIG = Path(__file__).resolve().parents[3] / "config" / "fig7.yaml"
RUN = ["run", str(CONFIG), "--composed", "--duration", "0.3", "--quiet"]


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The same lockstep run in one file and split by size (both zstd)."""
    root = tmp_path_factory.mktemp("split")
    one, split = root / "one", root / "split"
    assert cli.main([*RUN, "--out", str(one)]) == cli.EXIT_OK
    assert cli.main([*RUN, "--out", str(split), "--max-bag-size", "100000"]) == cli.EXIT_OK
    return one, split


def _files(directory: Path) -> list[str]:
    info = yaml.safe_load((directory / "metadata.yaml").read_text())
    return list(info["rosbag2_bagfile_information"]["relative_file_paths"])


def test_rosbags_reads_the_split_bag_as_one(bags: tuple[Path, Path]) -> None:
    one, split = bags
    assert len(_files(one)) == 1 and len(_files(split)) > 2
    with Reader(one) as whole, Reader(split) as parts:
        assert parts.message_count == whole.message_count > 0
        rig = set(topics.ALL_TOPICS)  # the loop's, bit for bit (the faces' are not)
        got = [(c.topic, t, raw) for c, t, raw in parts.messages() if c.topic in rig]
        assert got == [(c.topic, t, raw) for c, t, raw in whole.messages() if c.topic in rig]
        assert len(got) > 15_000


def test_hydro_report_of_the_split_bag_equals_that_of_one_file(
    bags: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    one, split = bags
    got = {}
    for directory in bags:
        assert report.main([str(directory), "--out", str(tmp_path / directory.name),
                            "--no-plots"]) == 0, capsys.readouterr().err
        got[directory.name] = json.loads((tmp_path / directory.name / "metrics.json")
                                         .read_text())
    assert got["split"]["metrics"] == got["one"]["metrics"]
    assert load_bag(split).status == load_bag(one).status == "OK"


def test_replay_and_from_bag_read_the_split_bag(bags: tuple[Path, Path],
                                                tmp_path: Path) -> None:
    one, split = bags
    names = [topics.POSITION, topics.COMMAND]
    assert ([(m.topic, m.data) for m in bag.read_messages(split, names)]
            == [(m.topic, m.data) for m in bag.read_messages(one, names)])  # replay's reading
    from_one = rerun_config(one, tmp_path / "one.yaml")
    from_split = rerun_config(split, tmp_path / "split.yaml")
    assert (tmp_path / "split.yaml").read_text() == (tmp_path / "one.yaml").read_text()
    assert (from_split.timing, from_split.duration) == (from_one.timing, from_one.duration)
