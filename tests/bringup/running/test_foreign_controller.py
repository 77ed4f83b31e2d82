"""Any standard managed node drives the plant (docs/controllers.md): a controller written from
the guide alone, on a hand-started rig in lockstep, is admitted through its lifecycle state;
swapped in mid-run, it loses no sample although it answers only what arrives once active; a
publisher that is not a managed node ends a lockstep run within seconds, named."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from hydro_bringup.running.graph import GraphRunner, run_graph
from hydro_bringup.running.switch import Switch
from hydro_msgs_py import bag, cdr, topics
from hydro_msgs_py.qos import qos_for
from hydro_plant.node import PlantNode

from support.guide_controller import GuideController
from support.ros import wait_for

ROOT = Path(__file__).resolve().parents[3]
SAMPLES = 1000  # 0.02 s at Te = 20 us
GUIDE = ROOT / "tests" / "support" / "guide_controller.py"


@pytest.fixture
def plant_factory(ros_context: Any, ros_executor: Any) -> Iterator[Callable[..., PlantNode]]:
    made: list[PlantNode] = []

    def make(**overrides: Any) -> PlantNode:
        values = {"expected_subscribers.position": 1, "duration": SAMPLES * 2e-5, **overrides}
        plant = PlantNode(context=ros_context, cli_args=[
            "--ros-args", "--params-file", str(ROOT / "config" / "fig7.yaml")],
            parameter_overrides=[Parameter(n, value=v) for n, v in values.items()])
        ros_executor.add_node(plant)
        made.append(plant)
        return plant

    yield make
    for plant in made:
        ros_executor.remove_node(plant)
        plant.destroy_node()


@pytest.fixture
def controller_factory(ros_context: Any, ros_executor: Any
                       ) -> Iterator[Callable[[str], GuideController]]:
    made: list[GuideController] = []

    def make(name: str) -> GuideController:
        controller = GuideController(name, ros_context)
        ros_executor.add_node(controller)
        made.append(controller)
        return controller

    yield make
    for controller in made:
        ros_executor.remove_node(controller)
        controller.destroy_node()


def test_a_guide_controller_drives_a_hand_started_rig(
    plant_factory: Callable[..., PlantNode], controller_factory: Callable[[str], GuideController],
    ros_executor: Any,
) -> None:
    controller = controller_factory("my_controller")
    controller.trigger_configure()
    controller.trigger_activate()
    plant = plant_factory()
    assert wait_for(plant.finished.done, ros_executor, timeout=60), plant.diagnostics.message
    assert plant.finished.result() == SAMPLES and plant.exit_code == 0
    assert len(set(controller.answered)) == SAMPLES
    assert plant.arbitration.arbiter.active() == ("/my_controller",)
    assert plant.guard.rogue_publishers == ()
    assert plant.counters.counts["foreign_commands"] == 0
    assert plant.x[2] > 0.0  # the rod moved towards x3ref under the guide's law


def test_a_guide_controller_swapped_in_mid_run_loses_no_sample(
    plant_factory: Callable[..., PlantNode], controller_factory: Callable[[str], GuideController],
    ros_executor: Any, make_node: Callable[..., Node],
) -> None:
    a, b = controller_factory("controller_a"), controller_factory("controller_b")
    a.trigger_configure()
    a.trigger_activate()
    b.trigger_configure()  # standby: it answers nothing until it is active
    plant = plant_factory(**{"expected_subscribers.position": 2})
    assert wait_for(lambda: plant.k >= SAMPLES // 3, ros_executor, timeout=60)
    job = Switch(make_node("switcher"), "/controller_b", ["/controller_a"])
    assert wait_for(job.done.done, ros_executor, timeout=30)
    assert job.result.ok, job.result.error
    assert wait_for(plant.finished.done, ros_executor, timeout=60), plant.diagnostics.message
    assert plant.finished.result() == SAMPLES and plant.exit_code == 0
    answered = set(a.answered) | set(b.answered)
    assert len(answered) == SAMPLES  # every sample was answered by one of them
    assert a.answered and b.answered and max(a.answered) <= min(b.answered)
    assert plant.counters.counts["reoffered_samples"] == 1
    assert plant.counters.counts["lockstep_timeouts"] == 0
    assert wait_for(lambda: not plant.watch.audit.pending, ros_executor, timeout=30)
    assert plant.watch.audit.foreign == []  # the switch told the plant before each transition


def test_a_publisher_that_is_no_managed_node_ends_a_lockstep_run_named(
    plant_factory: Callable[..., PlantNode], make_node: Callable[..., Node], ros_executor: Any,
) -> None:
    bare = make_node("bare_controller")
    pub = bare.create_publisher(JointState, topics.COMMAND, qos_for(topics.COMMAND, "lockstep"))

    def answer(msg: JointState) -> None:
        out = JointState(name=[topics.VALVE_JOINT], effort=[0.0])
        out.header.stamp, out.header.frame_id = msg.header.stamp, "/bare_controller"
        pub.publish(out)

    bare.create_subscription(JointState, topics.POSITION, answer,
                             qos_for(topics.POSITION, "lockstep"))
    plant = plant_factory(**{"lockstep.no_controller_timeout": 1.0})
    assert wait_for(plant.finished.done, ros_executor, timeout=30)
    assert plant.exit_code == 1 and plant.k == 0
    message = plant.diagnostics.message
    assert "no active controller for" in message
    assert "/bare_controller is not a managed node" in message
    assert "docs/controllers.md" in message


def test_a_lifecycle_call_from_outside_the_rig_is_named_and_ends_a_lockstep_run(
    plant_factory: Callable[..., PlantNode], controller_factory: Callable[[str], GuideController],
    ros_executor: Any, make_node: Callable[..., Node],
) -> None:
    """Any node may call a controller's change_state (no DDS security here): the plant names
    the transition as not the rig's, and with no controller left the lockstep run fails
    within its no-controller timeout, saying which controller is inactive."""
    controller = controller_factory("my_controller")
    controller.trigger_configure()
    controller.trigger_activate()
    plant = plant_factory(**{"lockstep.no_controller_timeout": 1.0, "duration": 1.0})
    assert wait_for(lambda: plant.k >= 100, ros_executor, timeout=60)
    intruder = make_node("intruder")
    client = intruder.create_client(ChangeState, "/my_controller/change_state")
    assert wait_for(client.service_is_ready, ros_executor, timeout=30)
    request = ChangeState.Request()
    request.transition.id = Transition.TRANSITION_DEACTIVATE
    answer = client.call_async(request)
    assert wait_for(answer.done, ros_executor, timeout=30) and answer.result().success
    assert wait_for(plant.finished.done, ros_executor, timeout=30)
    assert wait_for(lambda: not plant.watch.audit.pending, ros_executor, timeout=30)
    assert plant.exit_code == 1
    assert [t.node for t in plant.watch.audit.foreign] == ["/my_controller"]
    assert plant.counters.counts["foreign_transitions"] == 1
    message = plant.diagnostics.message
    assert "no active controller for" in message and "/my_controller is inactive" in message
    report = plant._report()  # noqa: SLF001 - the keys the plant's /diagnostics carries
    assert report["foreign_transition_samples"].startswith("/my_controller:inactive:")


def test_hydro_run_drives_the_rig_with_a_controller_executable_not_ours(tmp_path: Path) -> None:
    """`--controller-exe guide=... --active guide`: the guide's controller as its own process,
    configured and activated by the runner, ours a standby; every sample recorded and answered
    by it, its parameters in the bag."""
    out = tmp_path / "bag"
    result = run_graph(ROOT / "config" / "fig7.yaml", out, duration=SAMPLES * 2e-5,
                       processes=True, active="guide",
                       external=[("guide", [sys.executable, str(GUIDE)])])
    assert result.ok, result.status_line()
    senders = {cdr.read_command(m.data, 20_000)[0]  # type: ignore[index]
               for m in bag.read_messages(out, [topics.COMMAND])}
    assert senders == {"/guide"}
    assert "guide" in result.parameters and "hydro_controller" in result.parameters
    assert result.parameters["hydro_controller"]["lifecycle.start"] == "inactive"


def test_a_foreign_deactivation_in_realtime_is_in_the_verdict(tmp_path: Path) -> None:
    """Realtime, one process: a node that is not the rig's deactivates the active controller;
    the watchdog covers the gap, and the status line names the call from outside, not only
    the timing."""
    with GraphRunner(ROOT / "config" / "fig5.yaml", tmp_path / "bag", timing="realtime",
                     duration=1.0, params={"Te": 1e-3}) as runner:
        runner.start()
        intruder = Node("intruder", context=runner.context)
        runner.add_node(intruder)
        client = intruder.create_client(ChangeState, "/hydro_controller/change_state")

        def deactivate(_: GraphRunner) -> None:
            request = ChangeState.Request()
            request.transition.id = Transition.TRANSITION_DEACTIVATE
            client.call_async(request)

        runner.at(300, deactivate)
        result = runner.run()
        intruder.destroy_node()
    assert result.status == "DEGRADED", result.status_line()
    line = result.status_line()
    assert "/hydro_controller was made inactive at sample" in line
    assert "by a lifecycle call from outside the rig" in line
