"""The composed rig's command arbitration (hydro_bringup.composed.intake, states): a foreign
publisher on /hydro/controller/command, in a participant of its own on real DDS, is refused and
counted as the topic graph's plant counts it, and changes nothing but the bag, which records its
messages as the graph's recorder does; the rig's own commands are no refusal; the bag's
/hydro/controller/state is the topic graph's."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from mcap.reader import make_reader
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from hydro_bringup.closed_loop.blocks import BlockLoop
from hydro_bringup.closed_loop.scenario import CONTROLLER, PLANT, Scenario
from hydro_bringup.composed import node_faces as faces
from hydro_bringup.composed.runner import ComposedRunner
from hydro_bringup.rig.verdict import format_summary
from hydro_controller import node as controller_node
from hydro_msgs_py import bag, cdr, convert, topics
from hydro_msgs_py.bag.rosbag2_metadata import read_bag_info
from hydro_msgs_py.qos import LOCKSTEP, REALTIME, qos_for
from hydro_node_common import CONTROLLER_STATE_QOS, DIAGNOSTICS, state_announcement, status_values

from support.ros import poll_until
from support.twins import graph_and_composed

CONFIG = Path(__file__).resolve().parents[3] / "config" / "fig7.yaml"
STANDBY = "hydro_controller_b"
TE_NS = 20_000
WARN = 1


def test_a_foreign_publisher_is_refused_and_counted(tmp_path: Path, ros_context: Any) -> None:
    """A node of another participant publishes on the command topic: commands under its own
    name (one of them non-finite), one that is no command, one under the standby's name and one
    under the active controller's. Each is refused and counted under the graph plant's name
    for it, the publisher is named a rogue, the plant's status says why (WARN), the summary
    shows it as the graph's does, and the run is the undisturbed run, bit for bit. The bag has
    each of those messages on the command topic, and the rogue's own announcement on
    /hydro/controller/state, as the graph's recorder would."""
    duration = 0.01
    rogue = Node("rogue", context=ros_context)  # not the rig's Context: a participant of its own
    pub = rogue.create_publisher(JointState, topics.COMMAND, qos_for(topics.COMMAND, LOCKSTEP))
    claim = serialize_message(state_announcement(rogue, "active", -1))
    rogue.create_publisher(DiagnosticStatus, topics.CONTROLLER_STATE,
                           CONTROLLER_STATE_QOS).publish(claim)  # transient local: kept for late
    foreign = [cdr.command_cdr(k, TE_NS, 0.05, "/rogue") for k in range(3)]
    nonfinite = convert.command_msg(3, TE_NS, 0.0, "/rogue")
    nonfinite.effort = [float("nan")]
    foreign += [serialize_message(m) for m in (nonfinite, JointState(name=["bad"]))]  # the
    foreign += [cdr.command_cdr(4, TE_NS, 0.05, f"/{STANDBY}"),  # second: no stamp, no command
                cdr.command_cdr(5, TE_NS, 0.05, f"/{CONTROLLER}")]
    with ComposedRunner(CONFIG, tmp_path / "bag", duration=duration, standby=[STANDBY]) as runner:
        runner.start()
        assert runner.ros is not None
        intake = runner.ros.intake
        assert poll_until(lambda: pub.get_subscription_count() >= 1)  # the plant face's intake
        for data in foreign:
            pub.publish(data)
        assert poll_until(lambda: sum(intake.counters.counts.values()) == 7), intake.counters.counts
        assert poll_until(lambda: intake.rogue_publishers == ("/rogue",))
        states = runner.ros.states
        assert poll_until(lambda: states.heard == 1)  # the rogue's claim, to the bag
        result = runner.run()
        sent = runner.ros.controllers[f"/{CONTROLLER}"].sent
    rogue.destroy_node()
    assert result.ok, result.status_line()
    report = result.reports[PLANT]
    assert {k: report[k] for k in ("foreign_commands", "inactive_commands", "repeated_commands",
                                   "bad_messages", "rogue_publishers", "impersonated")} == {
        "foreign_commands": "4", "inactive_commands": "1", "repeated_commands": "1",
        "bad_messages": "1", "rogue_publishers": "/rogue", "impersonated": f"/{CONTROLLER}"}
    assert int(report["command_publishers"]) == 3  # the two controller faces and the rogue
    assert report["level"] == str(WARN)
    assert "refused commands from '/rogue'" in report["message"]
    assert "no confirmed controllers: /rogue" in report["message"]
    assert ("arbitration   refused 4 commands of unannounced senders; rogue publishers: /rogue"
            in format_summary(result))
    # the plant's last /diagnostics report in the bag says the same
    final = [s for m in bag.read_messages(tmp_path / "bag", topics=[DIAGNOSTICS])
             for s in m.message.status if s.hardware_id == PLANT][-1]
    values = status_values(final)
    assert values["final"] == "true" and values["foreign_commands"] == "4"
    assert final.level == WARN and "refused commands from '/rogue'" in final.message
    # recorded as the graph's recorder records them (log time: their stamps), and nothing of
    # them reached the loop
    recorded = list(bag.read_messages(tmp_path / "bag", topics=[topics.COMMAND]))
    assert sorted(m.data for m in recorded if m.data in foreign) == sorted(foreign)
    assert {m.log_time_ns for m in recorded if m.data in foreign} == {
        k * TE_NS for k in range(6)}  # the one with no stamp at 0
    claims = [m.data for m in bag.read_messages(tmp_path / "bag",
                                                 topics=[topics.CONTROLLER_STATE])]
    assert claims.count(claim) == 1
    commands = [convert.read_command(m.message, TE_NS) for m in recorded if m.data not in foreign]
    samples = Scenario.from_file(CONFIG, duration).samples
    assert [k for k, _ in commands] == list(range(samples))
    np.testing.assert_array_equal([u for _, u in commands],
                                  BlockLoop(Scenario.from_file(CONFIG, duration),
                                            samples).step(samples).u)
    assert cdr.command_cdr(5, TE_NS, 0.05, f"/{CONTROLLER}") not in sent


def test_the_rig_s_own_commands_are_no_refusal(ros_context: Any) -> None:
    """In realtime the active controller face publishes its commands at the monitoring rate,
    and the plant face's intake hears them: its echoes, none refused, no rogue."""
    with ComposedRunner(CONFIG, None, duration=0.3, timing=REALTIME,
                        context=ros_context) as runner:
        runner.start()
        assert runner.ros is not None
        face = runner.ros.controllers[f"/{CONTROLLER}"]
        publisher = face.publishers_by_topic[topics.COMMAND]
        assert poll_until(lambda: publisher.get_subscription_count() >= 1)  # the intake
        result = runner.run()
    report = result.reports[PLANT]
    assert int(report["echoed_commands"]) > 0
    for counter in ("foreign_commands", "inactive_commands", "repeated_commands",
                    "bad_messages"):
        assert report[counter] == "0", counter
    assert report["rogue_publishers"] == "none" and report["level"] == "0"


def _channel(directory: Path, topic: str) -> tuple[Any, ...]:
    """A bag's channel of ``topic``: its metadata.yaml entry (type, QoS), its MCAP channel's
    encoding and metadata, its schema."""
    info = read_bag_info(directory)
    (entry,) = [t["topic_metadata"] for t in info["topics_with_message_count"]
                if t["topic_metadata"]["name"] == topic]
    (path,) = directory.glob("*.mcap")
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    (channel,) = [c for c in summary.channels.values() if c.topic == topic]
    schema = summary.schemas[channel.schema_id]
    return (entry, channel.message_encoding, dict(channel.metadata), schema.name,
            schema.encoding, schema.data)


def _states(directory: Path) -> list[tuple[Any, ...]]:
    """A bag's /hydro/controller/state messages, decoded, without their log times, sorted."""
    return sorted((int(s.level), s.name, s.message, s.hardware_id,
                   tuple((v.key, v.value) for v in s.values))
                  for s in (m.message for m in bag.read_messages(
                      directory, topics=[topics.CONTROLLER_STATE])))


def test_the_controller_states_are_the_topic_graph_s(
    tmp_path: Path, ros_context: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A composed fig7 bag has the graph bag's /hydro/controller/state: the controller's
    announcements ('inactive', 'active') and the plant's confirmation of 'active', with the
    graph recorder's channel. The controllers' re-announcements (every second of wall time,
    with the last sample answered) are put off, as each run's wall time is the machine's."""
    monkeypatch.setattr(controller_node, "ANNOUNCE_PERIOD_S", 3600.0)
    monkeypatch.setattr(faces, "ANNOUNCE_PERIOD_S", 3600.0)
    graph_and_composed(CONFIG, tmp_path, 0.01, ros_context)
    states = _states(tmp_path / "graph")
    assert [s[2:4] for s in states] == [("active", "confirmed:/hydro_plant"),
                                        ("active", "hydro_servo_valve"),
                                        ("inactive", "hydro_servo_valve")]
    assert _states(tmp_path / "composed") == states
    assert _channel(tmp_path / "composed", topics.CONTROLLER_STATE) \
        == _channel(tmp_path / "graph", topics.CONTROLLER_STATE)
