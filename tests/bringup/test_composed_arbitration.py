"""The composed rig's command arbitration (hydro_bringup.composed.intake): a foreign publisher on
/hydro/controller/command, in a participant of its own on real DDS, is refused and counted as the
topic graph's plant counts it, and changes nothing; the rig's own commands are no refusal."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hydro_bringup.closed_loop.blocks import BlockLoop
from hydro_bringup.closed_loop.engine import CONTROLLER, PLANT, Scenario
from hydro_bringup.composed.runner import ComposedRunner
from hydro_bringup.running.summary import format_summary
from hydro_msgs_py import bag, cdr, convert, topics
from hydro_msgs_py.qos import LOCKSTEP, REALTIME, qos_for
from hydro_node_common import DIAGNOSTICS, status_values

from support.ros import poll_until

CONFIG = Path(__file__).resolve().parents[2] / "config" / "fig7.yaml"
STANDBY = "hydro_controller_b"
TE_NS = 20_000
WARN = 1


def test_a_foreign_publisher_is_refused_and_counted(tmp_path: Path, ros_context: Any) -> None:
    """A node of another participant publishes on the command topic: commands under its own
    name (one of them non-finite), one that is no command, one under the standby's name and one
    under the active controller's. Each is refused and counted under the graph plant's name
    for it, the publisher is named a rogue, the plant's status says why (WARN), the summary
    shows it as the graph's does, and the run is the undisturbed run, bit for bit."""
    duration = 0.01
    rogue = Node("rogue", context=ros_context)  # not the rig's Context: a participant of its own
    pub = rogue.create_publisher(JointState, topics.COMMAND, qos_for(topics.COMMAND, LOCKSTEP))
    with ComposedRunner(CONFIG, tmp_path / "bag", duration=duration, standby=[STANDBY]) as runner:
        runner.start()
        assert runner.ros is not None
        intake = runner.ros.intake
        assert poll_until(lambda: pub.get_subscription_count() >= 1)  # the plant face's intake
        for k in range(3):
            pub.publish(cdr.command_cdr(k, TE_NS, 0.05, "/rogue"))
        nonfinite = convert.command_msg(3, TE_NS, 0.0, "/rogue")
        nonfinite.effort = [float("nan")]
        pub.publish(nonfinite)
        pub.publish(JointState(name=["bad"]))  # no stamp, no effort: no command
        pub.publish(cdr.command_cdr(4, TE_NS, 0.05, f"/{STANDBY}"))
        pub.publish(cdr.command_cdr(5, TE_NS, 0.05, f"/{CONTROLLER}"))
        assert poll_until(lambda: sum(intake.counters.counts.values()) == 7), intake.counters.counts
        assert poll_until(lambda: intake.rogue_publishers == ("/rogue",))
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
    assert "not announced controllers: /rogue" in report["message"]
    assert ("arbitration   refused 4 commands of unannounced senders; rogue publishers: /rogue"
            in format_summary(result))
    # the plant's last /diagnostics report in the bag says the same
    final = [s for m in bag.read_messages(tmp_path / "bag", topics=[DIAGNOSTICS])
             for s in m.message.status if s.hardware_id == PLANT][-1]
    values = status_values(final)
    assert values["final"] == "true" and values["foreign_commands"] == "4"
    assert final.level == WARN and "refused commands from '/rogue'" in final.message
    # nothing of it reached the loop
    commands = [convert.read_command(m.message, TE_NS)
                for m in bag.read_messages(tmp_path / "bag", topics=[topics.COMMAND])]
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
