"""The plant refuses to start where another node of the rig runs another Te, duration or
timing (hydro_node_common.run_agreement)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from hydro_msgs_py import topics
from hydro_msgs_py.qos import qos_for
from hydro_node_common.run_agreement import disagreements
from hydro_plant.node import PlantNode

from support.ros import wait_for

ROOT = Path(__file__).resolve().parents[2]
OWN = {"Te": 2e-5, "duration": 0.5, "timing": "lockstep"}


@pytest.mark.parametrize(("others", "phrases"), [
    ({"/o": dict(OWN)}, []),
    ({"/o": {"Te": 1e-5, "duration": 0.5, "timing": "lockstep"}}, ["/o has Te = 1e-05"]),
    ({"/o": {"duration": 1.0}, "/c": {"timing": "realtime"}},
     ["/c has timing = 'realtime'", "/o has duration = 1.0"]),
    ({"/outside": {}}, []),  # declares none of them: not compared
])
def test_each_differing_value_is_named(others: dict[str, dict[str, Any]],
                                       phrases: list[str]) -> None:
    assert disagreements(OWN, others) == phrases


@pytest.mark.parametrize(("name", "value", "starts"), [
    ("Te", 1e-5, False), ("duration", 0.25, False), ("Te", 2e-5, True)])
def test_a_node_on_another_run_stops_the_plant_before_sample_0(
    ros_context: Any, ros_executor: Any, make_node: Callable[..., Node],
    name: str, value: float, starts: bool,
) -> None:
    other = make_node("other_node", parameter_overrides=[Parameter(name, value=value)],
                      automatically_declare_parameters_from_overrides=True)
    other.create_subscription(JointState, topics.POSITION, lambda _m: None,
                              qos_for(topics.POSITION, "lockstep"))
    plant = PlantNode(context=ros_context, cli_args=[
        "--ros-args", "--params-file", str(ROOT / "config" / "fig7.yaml")],
        parameter_overrides=[Parameter("expected_subscribers.position", value=1),
                             Parameter("duration", value=0.5)])
    try:
        ros_executor.add_node(plant)
        if starts:
            assert wait_for(lambda: plant.started, ros_executor, timeout=30)
            return
        assert wait_for(plant.finished.done, ros_executor, timeout=30)
        assert not plant.started and plant.exit_code == 1
        assert f"/other_node has {name} = {value!r}" in plant.diagnostics.message
        assert "refusing to start: the rig's nodes disagree" in plant.diagnostics.message
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()
