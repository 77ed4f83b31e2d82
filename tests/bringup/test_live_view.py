"""The live view (hydro_bringup.live): which samples it forwards (the pure decimator), what a
Foxglove WebSocket client receives of a run (advertise -> subscribe -> message data, the
bytes the bag holds), and that a lockstep run with it equals the run without it, bit for bit.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from rclpy.context import Context
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from hydro_bringup.composed.runner import ComposedRunner
from hydro_bringup.live.attach import live_view
from hydro_bringup.live.decimate import CHECK_EVERY, RETUNE_S, Decimator, stride_for
from hydro_bringup.live.node import LiveNode
from hydro_bringup.live.server import LiveServer
from hydro_bringup.running.graph import GraphRunner
from hydro_msgs_py import bag, topics

from support.foxglove_client import FoxgloveClient

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config"
WATCHED = [topics.POSITION, topics.COMMAND, topics.ESTIMATE]
TE_NS = 20_000


def test_the_stride_is_the_smallest_power_of_two_for_the_rate() -> None:
    assert stride_for(50_000.0, 50.0) == 1024  # 48.8 Hz kept
    assert stride_for(1000.0, 50.0) == 32
    assert stride_for(10.0, 50.0) == 1
    with pytest.raises(ValueError, match="rate > 0"):
        stride_for(1000.0, 0.0)


def test_every_topic_keeps_the_same_samples() -> None:
    d = Decimator(TE_NS, 50.0, clock=lambda: 0.0)
    kept: dict[str, list[int]] = {t: [] for t in WATCHED}
    for k in range(5000):
        for topic in WATCHED:
            if d.keep(k * TE_NS):
                kept[topic].append(k)
    assert kept[topics.POSITION] == list(range(0, 5000, 1024))
    assert kept[topics.POSITION] == kept[topics.COMMAND] == kept[topics.ESTIMATE]
    assert not d.keep(TE_NS // 2) and not d.keep(-TE_NS)  # off the sample grid, negative


def test_the_stride_follows_the_rate_the_samples_come_at() -> None:
    """A rig at 1000 samples/s of wall time (a lockstep graph, slower than Te's 50 kHz):
    within RETUNE_S the stride is the one for 1000 samples/s."""
    now = [0.0]
    d = Decimator(TE_NS, 50.0, clock=lambda: now[0])
    assert d.stride == 1024
    for k in range(8 * CHECK_EVERY):  # 2 s of it
        now[0] = k / 1000.0
        d.keep(k * TE_NS)
    assert now[0] > 2 * RETUNE_S
    assert d.stride == stride_for(1000.0, 50.0) == 32


def _rig_messages(directory: Path, names: list[str]) -> dict[tuple[str, int], bytes]:
    """(topic, stamp ns) -> the CDR bytes of every message of ``names`` in the bag."""
    from hydro_msgs_py.cdr import stamp_ns

    return {(m.topic, stamp_ns(m.data)): m.data
            for m in bag.read_messages(directory, topics=names)}


def _received_all(client: FoxgloveClient) -> bool:
    return all(client.of(t) for t in WATCHED)


def test_a_client_receives_a_lockstep_run_that_equals_the_run_without_it(
        tmp_path: Path, ros_context: Context) -> None:
    """`hydro run --live`'s view of a topic-graph run in lockstep: a client subscribed before
    sample 0 receives the position, the command and the estimate (the bag's own bytes, the
    same samples on each), and the bag equals a run without the live view, bit for bit."""
    config, duration = CONFIG / "fig7.yaml", 0.05
    with_live, without = tmp_path / "live", tmp_path / "plain"
    runner = GraphRunner(config, with_live, duration=duration, context=ros_context)
    with live_view(runner, 0, rate=1000.0) as server, runner:
        assert server is not None
        client = FoxgloveClient(server.port, WATCHED)
        try:
            assert client.subscribed.wait(30.0) and client.error is None, client.error
            assert client.wait_for(lambda: all(server.subscribed(t) for t in WATCHED), 30.0)
            result = runner.run()
            assert result.status == "OK", result.error
            assert client.wait_for(lambda: _received_all(client), 30.0), server.sent
        finally:
            client.close()
    assert client.server_info["op"] == "serverInfo"
    channel = client.advertised[topics.POSITION]
    assert (channel["encoding"], channel["schemaEncoding"], channel["schemaName"]) == (
        "cdr", "ros2msg", "sensor_msgs/msg/JointState")
    recorded = _rig_messages(with_live, WATCHED)
    stamps = {}
    for topic in WATCHED:
        got = client.of(topic)
        assert got, topic
        for log_time, payload in got:
            assert recorded[(topic, log_time)] == payload  # the bytes the bag holds
            assert log_time % (server.decimator.stride * TE_NS) == 0 or topic != topics.POSITION
        stamps[topic] = {t for t, _ in got}
        msg = deserialize_message(got[0][1], JointState)
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == got[0][0]
    assert stamps[topics.POSITION] & stamps[topics.ESTIMATE] & stamps[topics.COMMAND]
    runner_plain = GraphRunner(config, without, duration=duration, context=ros_context)
    with runner_plain:
        assert runner_plain.run().status == "OK"
    compared = [topics.TRUTH, topics.COMMAND, topics.POSITION, topics.ESTIMATE]
    live_bag, plain_bag = _rig_messages(with_live, compared), _rig_messages(without, compared)
    assert len(live_bag) == len(plain_bag) > 4 * 2000
    assert live_bag == plain_bag


def test_a_client_receives_the_composed_rig_at_its_monitoring_rate(tmp_path: Path) -> None:
    """`hydro run --composed --live`: the feed serves the loop's newest sample as the faces'
    messages, each sample on every topic; the bag is the run's as without it."""
    runner = ComposedRunner(CONFIG / "fig7.yaml", tmp_path / "bag", duration=0.5)
    with live_view(runner, 0, rate=200.0) as server, runner:
        assert server is not None
        client = FoxgloveClient(server.port, WATCHED)
        assert client.subscribed.wait(30.0) and client.error is None, client.error
        assert client.wait_for(lambda: all(server.subscribed(t) for t in WATCHED), 30.0)
        assert runner.run().status == "OK"
        runner.close()  # the faces closed: the feed's last look still has the newest sample
    try:
        assert client.wait_for(lambda: _received_all(client), 30.0)
    finally:
        client.close()
    recorded = _rig_messages(tmp_path / "bag", [topics.POSITION, topics.ESTIMATE])
    by_topic = {t: dict(client.of(t)) for t in WATCHED}
    for topic in (topics.POSITION, topics.ESTIMATE):
        for stamp, payload in by_topic[topic].items():
            assert recorded[(topic, stamp)] == payload  # the sample as the bag holds it
    assert set(by_topic[topics.POSITION]) == set(by_topic[topics.ESTIMATE])
    command = deserialize_message(next(iter(by_topic[topics.COMMAND].values())), JointState)
    assert command.header.frame_id == topics.DEFAULT_CONTROLLER


def test_hydro_live_serves_a_rig_it_joins(tmp_path: Path, ros_context: Context) -> None:
    """`hydro live`'s node: best-effort subscriptions to a running rig's topics, each message
    offered to the server; a client receives position, command and estimate."""
    with GraphRunner(CONFIG / "fig7.yaml", tmp_path / "bag", duration=0.05,
                     context=ros_context) as runner:
        server = LiveServer(topics.MESSAGE_TYPES, 2e-5, port=0, rate=1000.0)
        client = FoxgloveClient(server.port, WATCHED)
        try:
            runner.start()
            runner.add_node(LiveNode(server, context=ros_context))
            assert client.subscribed.wait(30.0) and client.error is None, client.error
            assert runner.run().status == "OK"
            runner.spin_until(lambda: _received_all(client), 30.0)
            assert _received_all(client), server.sent
        finally:
            client.close()
            server.close()


def test_the_layout_reads_only_topics_the_live_view_serves() -> None:
    """docs/foxglove's layout works live: every topic its plots and its script read is one
    the live view of fig7 serves (its recorded topics, under the rig-relative names), or the
    script's own output."""
    import json
    import re

    from hydro_bringup.rig.plan import plan_run

    layout = json.loads((ROOT / "docs" / "foxglove" / "hydro_rig.json").read_text())
    script_outputs = set()
    read = set()
    for node in layout["userNodes"].values():
        inputs = re.search(r"inputs = (\[.*?\]);", node["sourceCode"])
        output = re.search(r"output = (\".*?\");", node["sourceCode"])
        assert inputs is not None and output is not None, "the script's inputs and output"
        read |= set(json.loads(inputs.group(1)))
        script_outputs.add(json.loads(output.group(1)))
    for panel in layout["configById"].values():
        read |= {path["value"].split(".", 1)[0] for path in panel.get("paths", [])}
    served = set(plan_run(CONFIG / "fig7.yaml").topology.recorded)
    assert read - script_outputs <= served, read - script_outputs - served
    assert {topics.TRUTH, topics.ESTIMATE, topics.POSITION, topics.COMMAND} <= read
