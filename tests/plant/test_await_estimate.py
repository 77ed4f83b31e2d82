"""lockstep.await_estimate: where the observer runs beside the loop, the plant applies sample k's
command only once the estimate of k has arrived too, so that the observer cannot fall behind
(an unpaced observer lost samples: 152 of 5000 estimates of fig5 across processes)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from hydro_msgs_py import convert, topics
from hydro_msgs_py.qos import LOCKSTEP, qos_for
from hydro_plant.node import PlantNode

from support.ros import announce_controller, wait_for, wait_for_matched

FIG5 = Path(__file__).resolve().parents[2] / "config" / "fig5.yaml"
TE_NS = convert.period_ns(2e-5)


def test_the_plant_waits_for_the_estimate_as_for_the_command(
    ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    plant = PlantNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(FIG5)],
                      parameter_overrides=[
                          Parameter("duration", value=3 * 2e-5),
                          Parameter("expected_subscribers.position", value=1),
                          Parameter("expected_subscribers.pressure_difference", value=0),
                          Parameter("expected_subscribers.truth", value=0),
                          Parameter("lockstep.await_estimate", value=True)])
    ros_executor.add_node(plant)
    try:
        probe = make_node("probe")
        announcement = announce_controller(probe)
        positions: list[int] = []
        probe.create_subscription(
            JointState, topics.POSITION,
            lambda m: positions.append(convert.read_position(m, TE_NS)[0]),
            qos_for(topics.POSITION, LOCKSTEP))
        command = probe.create_publisher(JointState, topics.COMMAND,
                                         qos_for(topics.COMMAND, LOCKSTEP))
        estimate = probe.create_publisher(JointState, topics.ESTIMATE,
                                          qos_for(topics.ESTIMATE, LOCKSTEP))
        assert wait_for_matched(estimate, 1, ros_executor, 5.0)
        assert wait_for(lambda: positions == [0], ros_executor, 5.0)
        zhat = np.zeros(3)

        command.publish(convert.command_msg(0, TE_NS, 0.001))
        assert not wait_for(lambda: len(positions) > 1, ros_executor, 0.3)  # still waiting
        command.publish(convert.command_msg(0, TE_NS, 0.005))  # a second one: not applied
        assert wait_for(lambda: plant.counters.counts["stale_commands"] == 1, ros_executor, 2.0)
        estimate.publish(convert.estimate_msg(0, TE_NS, zhat))
        assert wait_for(lambda: positions == [0, 1], ros_executor, 2.0)
        assert plant.hold.u == 0.001

        estimate.publish(convert.estimate_msg(1, TE_NS, zhat))  # the estimate first this time
        command.publish(convert.command_msg(1, TE_NS, 0.002))
        assert wait_for(lambda: positions == [0, 1, 2], ros_executor, 2.0)
        command.publish(convert.command_msg(2, TE_NS, 0.003))
        estimate.publish(convert.estimate_msg(2, TE_NS, zhat))
        assert wait_for(lambda: plant.finished.done(), ros_executor, 2.0)
        assert plant.counters.counts["lockstep_timeouts"] == 0
        del announcement
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()
