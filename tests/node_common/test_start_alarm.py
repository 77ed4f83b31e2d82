"""No false alarm at start or at a switch: a controller's commands (and its publisher) seen
before its confirmed state, within ARBITRATION_GRACE_S, log nothing; a sender still refused
after the grace is logged once. The log is the node's real rclpy output (stderr, captured by
capfd); the monotonic clock the grace reads is stepped by hand, so no test waits for it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rclpy.parameter import Parameter

from hydro_msgs_py import topics
from hydro_msgs_py.arbitration import Announcement
from hydro_msgs_py.qos import qos_for
from hydro_node_common import (
    ARBITRATION_GRACE_S,
    CONTROLLER_STATE_QOS,
    Arbitration,
    Counters,
    arbitration,
    state_announcement,
)
from hydro_plant import guard
from hydro_plant import node as plant_node

from support.ros import lifecycle_controller, wait_for

ROOT = Path(__file__).resolve().parents[2]
CONTROLLER = "/hydro_controller"
STANDBY = "/hydro_controller_b"


class Clock:
    """A monotonic clock stepped by hand, standing in for the modules' ``time``."""

    def __init__(self) -> None:
        self.now = 1000.0

    def monotonic(self) -> float:
        return self.now


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> Clock:
    c = Clock()
    stand_in = SimpleNamespace(monotonic=c.monotonic)
    monkeypatch.setattr(arbitration, "time", stand_in)
    monkeypatch.setattr(plant_node, "time", stand_in)
    monkeypatch.setattr(guard, "time", stand_in)
    return c


def _arbitration(make_node: Callable[..., Node]) -> tuple[Node, Arbitration, list[int]]:
    node = make_node("hydro_plant_probe")
    admitted: list[int] = []
    arbitration = Arbitration(node, Counters(node, Arbitration.COUNTERS),
                              lambda k, u, t: admitted.append(k))
    return node, arbitration, admitted


def test_commands_ahead_of_the_announcement_log_nothing(
    make_node: Callable[..., Node], ros_executor: Any, clock: Clock,
    capfd: pytest.CaptureFixture[str],
) -> None:
    node, arbitration, admitted = _arbitration(make_node)
    assert not arbitration.admit(CONTROLLER, 0, 0.001)  # before its 'active'
    clock.now += ARBITRATION_GRACE_S / 2
    arbitration._warn_foreign()  # the grace timer fires meanwhile
    controller = lifecycle_controller(node, CONTROLLER)  # its get_state confirms 'active'
    arbitration.on_state(state_announcement(controller, "active", -1))
    # readmitted once the lifecycle state confirms the announcement: it was a normal start
    assert wait_for(lambda: admitted == [0], ros_executor, timeout=30), admitted
    clock.now += 10 * ARBITRATION_GRACE_S
    arbitration._warn_foreign()
    assert "refusing" not in capfd.readouterr().err


def test_a_sender_unannounced_past_the_grace_is_logged_once(
    make_node: Callable[..., Node], clock: Clock, capfd: pytest.CaptureFixture[str]
) -> None:
    _, arbitration, _ = _arbitration(make_node)
    assert not arbitration.admit("/rogue", 0, 0.001)
    clock.now += ARBITRATION_GRACE_S / 2
    arbitration._warn_foreign()
    assert "refusing" not in capfd.readouterr().err
    clock.now += ARBITRATION_GRACE_S
    arbitration._warn_foreign()
    arbitration._warn_foreign()
    err = capfd.readouterr().err
    assert err.count("refusing the commands of '/rogue': no node named /rogue is in the ROS "
                     "graph") == 1


def test_a_standby_s_first_commands_at_a_switch_log_nothing(
    make_node: Callable[..., Node], clock: Clock, capfd: pytest.CaptureFixture[str]
) -> None:
    """At a clean handover the new controller answers before its activation is confirmed
    here: its first commands are refused, then readmitted, and nothing is logged."""
    _, arbitration, admitted = _arbitration(make_node)
    arbitration.arbiter.announce(Announcement(STANDBY, "inactive", -1))  # tracked in standby
    assert not arbitration.admit(STANDBY, 4059, 0.001)
    clock.now += ARBITRATION_GRACE_S / 2
    arbitration._warn_foreign()
    arbitration._confirmed(Announcement(STANDBY, "active", -1))  # its get_state answered
    assert admitted == [4059]
    clock.now += 10 * ARBITRATION_GRACE_S
    arbitration._warn_foreign()
    assert "refus" not in capfd.readouterr().err
    counts = arbitration._counters.counts
    assert counts["inactive_commands"] == 0 and counts["readmitted_commands"] == 1


def test_an_inactive_controller_still_refused_past_the_grace_is_logged_once(
    make_node: Callable[..., Node], clock: Clock, capfd: pytest.CaptureFixture[str]
) -> None:
    _, arbitration, admitted = _arbitration(make_node)
    arbitration.arbiter.announce(Announcement(STANDBY, "inactive", 10))
    assert arbitration.admit(STANDBY, 10, 0.001)  # in flight: it had answered it
    assert not arbitration.admit(STANDBY, 11, 0.001)
    clock.now += ARBITRATION_GRACE_S / 2
    arbitration._warn_foreign()
    assert "refus" not in capfd.readouterr().err
    assert not arbitration.admit(STANDBY, 12, 0.001)
    clock.now += ARBITRATION_GRACE_S
    arbitration._warn_foreign()
    arbitration._warn_foreign()
    err = capfd.readouterr().err
    assert err.count(f"refusing the commands of '{STANDBY}': {STANDBY} is inactive, not "
                     "active; counted as 'inactive_commands' (the last for sample 12)") == 1, err
    assert arbitration._counters.counts["inactive_commands"] == 2 and admitted == []


def test_the_plant_logs_a_command_publisher_only_after_the_grace(
    ros_context: Any, ros_executor: Any, make_node: Callable[..., Node], clock: Clock,
    capfd: pytest.CaptureFixture[str],
) -> None:
    """A controller's publisher is seen a moment before its announcement: the plant counts it
    as a rogue publisher (for /diagnostics) but logs it only if it stays one past the grace."""
    plant = plant_node.PlantNode(
        context=ros_context,
        cli_args=["--ros-args", "--params-file", str(ROOT / "config" / "fig2.yaml")],
        parameter_overrides=[Parameter("expected_subscribers.position", value=1)])
    try:
        other = make_node("hydro_controller")
        other.create_publisher(plant_node.JointState, topics.COMMAND,
                               qos_for(topics.COMMAND, "lockstep"))
        ros_executor.add_node(plant)
        seen = wait_for(lambda: plant.check_command_publishers() == 1
                        and plant.guard.rogue_publishers == (CONTROLLER,), ros_executor, timeout=30)
        assert seen, plant.guard.rogue_publishers
        assert plant.guard.rogue_publishers == (CONTROLLER,)
        clock.now += ARBITRATION_GRACE_S / 2
        plant.check_command_publishers()
        assert "is no confirmed controller" not in capfd.readouterr().err
        clock.now += ARBITRATION_GRACE_S
        plant.check_command_publishers()
        plant.check_command_publishers()
        err = capfd.readouterr().err
        assert err.count(f"{CONTROLLER} publishes on {topics.COMMAND} and is no confirmed "
                         "controller: ") == 1
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_a_controller_confirmed_after_the_count_is_no_rogue_in_the_next_report(
    ros_context: Any, ros_executor: Any, make_node: Callable[..., Node]
) -> None:
    """The plant counts the command topic's publishers every ARBITRATION_PERIOD_S; one counted
    a moment before its controller's confirmation is no rogue once confirmed, in a report
    published before the next count (a run that diverged at sample 4 named its own
    /hydro_controller a rogue in its final report), while a foreign publisher stays one."""
    plant = plant_node.PlantNode(
        context=ros_context,
        cli_args=["--ros-args", "--params-file", str(ROOT / "config" / "fig2.yaml")],
        parameter_overrides=[Parameter("expected_subscribers.position", value=1)])
    plant.guard._timer.cancel()  # noqa: SLF001 (no count but the test's)
    try:
        ros_executor.add_node(plant)
        controller = lifecycle_controller(make_node("probe"), CONTROLLER)
        qos = qos_for(topics.COMMAND, "lockstep")
        controller.create_publisher(plant_node.JointState, topics.COMMAND, qos)
        make_node("rogue").create_publisher(plant_node.JointState, topics.COMMAND, qos)
        both = (CONTROLLER, "/rogue")
        assert wait_for(lambda: plant.check_command_publishers() == 2
                        and plant.guard.rogue_publishers == both, ros_executor, timeout=30), \
            plant.guard.rogue_publishers
        announcements = controller.create_publisher(
            DiagnosticStatus, topics.CONTROLLER_STATE, CONTROLLER_STATE_QOS)
        announcements.publish(state_announcement(controller, "active", -1))
        assert wait_for(lambda: CONTROLLER in plant.arbitration.arbiter.controllers,
                        ros_executor, timeout=30)
        assert plant.guard.rogue_publishers == ("/rogue",)
        assert "no confirmed controllers: /rogue" in plant.diagnostics.message
        assert CONTROLLER not in plant.diagnostics.message
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()
