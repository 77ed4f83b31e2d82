"""The reference bags of bags/reference/ and the Foxglove layout of docs/foxglove/.

The bags are what bags/README.md tells a user to try right after a clone: each small, a whole
(short) run of its scenario that `hydro report` analyses and rosbags opens. The layout's plots
name topics and fields that the bags hold (Foxglove itself is not run here).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from hydro_bringup.analysis.bagdata import load_bag
from hydro_bringup.analysis.report import run_summary
from hydro_msgs_py import topics

ROOT = Path(__file__).resolve().parents[3]
REFERENCE = ROOT / "bags" / "reference"
BAGS = sorted(p.name for p in REFERENCE.iterdir() if p.is_dir())
LAYOUT = ROOT / "docs" / "foxglove" / "hydro_rig.json"
SAMPLES = 1500  # scripts/make_reference_bags.py: 0.03 s of Te = 20 us


def test_the_paper_scenarios_are_there() -> None:
    assert BAGS == ["fig2", "fig4", "fig7"]


@pytest.mark.parametrize("name", BAGS)
def test_a_reference_bag_is_small_and_whole(name: str) -> None:
    bag = REFERENCE / name
    assert sum(p.stat().st_size for p in bag.iterdir()) < 400 * 1024
    run = load_bag(bag)
    summary = run_summary(run)
    assert summary["samples"] == SAMPLES
    assert not any(summary["missing_samples"].values()), summary["missing_samples"]
    assert summary["config_origin"].startswith("resolved parameters")
    assert summary["metrics"]["final_position"] > 0.0  # the rod moved toward x3_ref


@pytest.mark.parametrize("name", BAGS)
def test_rosbags_opens_it(name: str) -> None:
    typestore = get_typestore(Stores.ROS2_JAZZY)
    counts: dict[str, int] = {}
    with Reader(REFERENCE / name) as reader:
        for connection, _, raw in reader.messages():
            typestore.deserialize_cdr(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    for topic in (topics.POSITION, topics.TRUTH, topics.COMMAND):
        assert counts[topic] == SAMPLES


def test_the_foxglove_layout_plots_what_the_bags_hold() -> None:
    layout = json.loads(LAYOUT.read_text())
    script = layout["userNodes"]["hydro-errors"]["sourceCode"]
    output = re.search(r'export const output = "([^"]+)"', script)
    inputs = re.search(r"export const inputs = \[([^\]]+)\]", script)
    assert output is not None and inputs is not None
    fields = {"sensor_msgs/msg/JointState": {"position", "velocity", "effort"}}
    with Reader(REFERENCE / "fig7") as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    for topic in re.findall(r'"([^"]+)"', inputs.group(1)):
        assert types[topic] == "sensor_msgs/msg/JointState", topic
    produced = set(re.findall(r"^\s+(\w+): ", script.split("return {")[-1], re.M))
    paths = [p["value"] for panel in layout["configById"].values() for p in panel["paths"]]
    assert len(paths) >= 8
    for path in paths:
        topic, field = re.fullmatch(r"(/[\w/]+)\.(\w+)(?:\[\d+\])?", path).groups()  # type: ignore[union-attr]
        if topic == output.group(1):
            assert field in produced, path
        else:
            assert field in fields[types[topic]], path
    # every panel the layout tree names is configured
    named = re.findall(r'"(Plot![\w]+)"', json.dumps(layout["layout"]))
    assert sorted(named) == sorted(layout["configById"])
