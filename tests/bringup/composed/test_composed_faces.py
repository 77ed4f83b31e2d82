"""The composed rig's ROS faces (hydro_bringup.composed.node_faces, ros_side): the three nodes with
their parameters, lifecycle and topics, and a switch of controllers at a sample boundary."""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hydro_bringup.analysis.bagdata import applied_commands
from hydro_bringup.closed_loop.blocks import BlockLoop
from hydro_bringup.closed_loop.scenario import CONTROLLER, PLANT, Scenario
from hydro_bringup.composed.runner import ComposedRunner
from hydro_controller.laws import make_controller
from hydro_msgs_py import bag, convert, topics
from hydro_msgs_py.arbitration import is_confirmation
from hydro_msgs_py.qos import qos_for

from support.ros import poll_until

CONFIG = Path(__file__).resolve().parents[3] / "config"
STANDBY = "hydro_controller_b"


def test_the_faces_are_the_rig_s_nodes(tmp_path: Path, ros_context: Any) -> None:
    """The three nodes exist under the rig's names with their declared parameters (from the
    file and the runner), the controller active; the bag holds their resolved parameters."""
    with ComposedRunner(CONFIG / "fig7.yaml", tmp_path / "bag", duration=0.004,
                        context=ros_context) as runner:
        runner.start()
        assert runner.ros is not None
        names = {n.get_fully_qualified_name() for n in runner.ros.nodes}
        assert names == {"/hydro_plant", "/hydro_observer", "/hydro_controller"}
        plant = runner.ros.plant
        assert plant.get_parameter("Te").value == 2e-5
        assert plant.get_parameter("duration").value == 0.004
        assert plant.get_parameter("composed.monitor_rate").value == 1000.0
        controller = runner.ros.controllers["/hydro_controller"]
        assert controller.active
        assert controller.get_parameter("variant").value == "nested_smc_tanh"
        result = runner.run()
    assert result.ok and result.parameters[PLANT]["Te"] == 2e-5
    stored = bag.read_metadata(tmp_path / "bag")
    assert json.loads(stored[f"parameters/{CONTROLLER}"]["variant"]) == "nested_smc_tanh"


def test_the_faces_publish_at_the_monitoring_rate(tmp_path: Path, ros_context: Any) -> None:
    """A subscriber of the position topic gets the newest samples while the run goes (far
    fewer than the run's samples: the bag, not the topic, has them all), in order."""
    listener = Node("listener", context=ros_context)
    got: list[int] = []
    te_ns = convert.period_ns(2e-5)
    listener.create_subscription(
        JointState, topics.POSITION,
        lambda m: got.append(convert.read_position(m, te_ns)[0]),
        qos_for(topics.POSITION, "realtime"))
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(listener)
    spinning = threading.Event()

    def spin() -> None:
        while not spinning.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        with ComposedRunner(CONFIG / "fig7.yaml", None, duration=1.0, timing="realtime",
                            context=ros_context) as runner:
            runner.start()
            assert runner.ros is not None
            publisher = runner.ros.plant.publishers_by_topic[topics.POSITION]
            assert poll_until(lambda: publisher.get_subscription_count() >= 1)
            result = runner.run()
        assert result.completed == 50_000
        assert poll_until(lambda: len(got) > 0)
    finally:
        spinning.set()
        thread.join()
        listener.destroy_node()
    assert got == sorted(got) and len(set(got)) == len(got)
    assert len(got) < result.completed // 10  # ~1 kHz of 50 kHz


def test_a_switch_lands_on_a_sample_boundary(tmp_path: Path, ros_context: Any) -> None:
    """hydro_controller deactivated and a standby with other gains activated (the lifecycle
    transitions `hydro switch` asks for) during the first block: from the next block on the
    loop runs the standby's law, bit for bit a loop switched at that sample, and the commands
    carry its name. The plant face confirms the states the loop took (the old controller
    answered up to sample 99), so a bag's analysis applies every command."""
    text = (CONFIG / "fig7.yaml").read_text() + (
        f"\n{STANDBY}:\n  ros__parameters:\n    nested_smc_tanh:\n      W3: 40.0\n")
    config = tmp_path / "switch.yaml"
    config.write_text(text)
    with ComposedRunner(config, tmp_path / "bag", duration=0.006, block=100,
                        standby=[STANDBY], context=ros_context) as runner:
        runner.start()
        assert runner.ros is not None
        old, new = (runner.ros.controllers[f"/{n}"] for n in (CONTROLLER, STANDBY))
        assert old.active and not new.active
        step = runner.loop.step

        def first_block_then_switch(count: int) -> Any:  # while block 0 is being recorded
            block = step(count)
            if block.k0 == 0:
                old.trigger_deactivate()
                new.trigger_activate()
            return block

        runner.loop.step = first_block_then_switch  # type: ignore[method-assign]
        result = runner.run()
    assert result.ok and runner.switches == [(100, f"/{STANDBY}")]
    scenario = Scenario.from_file(config, 0.006)
    reference = BlockLoop(scenario, 200)
    u = [reference.step(100).u.copy()]
    reference.set_controller(make_controller(new.values))
    while not reference.done:
        u.append(reference.step(200).u.copy())
    commands = [(m.message.header.frame_id, convert.read_command(m.message, 20_000))
                for m in bag.read_messages(tmp_path / "bag", topics=[topics.COMMAND])]
    assert [k for _, (k, _) in commands] == list(range(300))
    assert {f for f, (k, _) in commands if k < 100} == {f"/{CONTROLLER}"}
    assert {f for f, (k, _) in commands if k >= 100} == {f"/{STANDBY}"}
    np.testing.assert_array_equal([v for _, (_, v) in commands], np.concatenate(u))
    assert not np.array_equal(np.concatenate(u)[100:],
                              BlockLoop(scenario, 300).step(300).u[100:])
    assert result.reports[STANDBY]["active"] == "true"
    confirmed = sorted((s.name, s.message, s.values[0].value) for s in (
        m.message for m in bag.read_messages(tmp_path / "bag", topics=[topics.CONTROLLER_STATE]))
        if is_confirmation(s))
    assert confirmed == [(f"/{CONTROLLER}", "active", "-1"), (f"/{CONTROLLER}", "inactive", "99"),
                         (f"/{STANDBY}", "active", "-1"), (f"/{STANDBY}", "inactive", "-1")]
    notes: list[str] = []
    applied, spans = applied_commands(
        [(m.topic, m.message) for m in bag.read_messages(
            tmp_path / "bag", topics=[topics.CONTROLLER_STATE, topics.COMMAND])], 20_000, notes)
    assert notes == [] and [k for k, _ in applied] == list(range(300))
    assert spans == ((f"/{CONTROLLER}", 0, 99), (f"/{STANDBY}", 100, 299))


pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def _with_plant(tmp_path: Path, lines: str) -> Path:
    config = tmp_path / "policy.yaml"
    config.write_text((CONFIG / "fig7.yaml").read_text().replace(
        "hydro_plant:\n  ros__parameters:\n", "hydro_plant:\n  ros__parameters:\n" + lines))
    return config


@pytest.mark.parametrize("policy", ["hold", "failsafe"])
def test_without_an_active_controller_the_plant_s_policy_acts(
    policy: str, tmp_path: Path, ros_context: Any
) -> None:
    """The controller deactivated before the run, none active: no law commands, so the bag has
    no command (a loss: DEGRADED), and the plant integrates under the held command (0 A, none
    came) or the fail-safe current, bit for bit a loop told so from sample 0."""
    config = _with_plant(tmp_path, f"    lockstep.on_timeout: {policy}\n"
                                   "    watchdog.failsafe_current: -0.002\n")
    with ComposedRunner(config, tmp_path / "bag", duration=0.004, context=ros_context) as runner:
        runner.start()
        assert runner.ros is not None
        runner.ros.controllers["/hydro_controller"].trigger_deactivate()
        result = runner.run()
    assert result.status == "DEGRADED" and result.completed == 200
    assert "/hydro/controller/command lost 200 of 200 samples" in result.status_line()
    assert result.counter(PLANT, "missing_commands") == 200
    got = list(bag.read_messages(tmp_path / "bag", topics=[topics.COMMAND, topics.TRUTH]))
    assert {m.topic for m in got} == {topics.TRUTH}
    reference = BlockLoop(Scenario.from_file(config, 0.004), 200)
    reference.hold()
    if policy == "failsafe":
        reference.failsafe(0, -0.002)
    x = reference.step(200).x
    truth = [convert.read_truth(m.message, 20_000) for m in got]
    np.testing.assert_array_equal([t[1] for t in truth], x[:, 2])


def test_lockstep_waits_for_a_controller(tmp_path: Path, ros_context: Any) -> None:
    """'wait' (the default): with no controller active the loop waits, as the graph's plant
    waits for a command; once one is activated the run is the undisturbed run, bit for bit."""
    with ComposedRunner(CONFIG / "fig7.yaml", tmp_path / "bag", duration=0.004,
                        context=ros_context) as runner:
        runner.start()
        assert runner.ros is not None
        controller = runner.ros.controllers["/hydro_controller"]
        controller.trigger_deactivate()
        waited = threading.Timer(0.5, controller.trigger_activate)
        waited.start()
        result = runner.run()
        waited.join()
    assert result.ok and result.counter(PLANT, "missing_commands") == 0
    commands = [convert.read_command(m.message, 20_000)[1]
                for m in bag.read_messages(tmp_path / "bag", topics=[topics.COMMAND])]
    np.testing.assert_array_equal(commands,
                                  BlockLoop(Scenario.from_file(CONFIG / "fig7.yaml", 0.004),
                                            200).step(200).u)
