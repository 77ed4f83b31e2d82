"""A controller's transitions are followed even when one happens between its get_state answer
and the match of the arbitration's transition_event subscription (its event is lost): the
arbitration checks the state again once the subscription has matched (FOLLOW_CHECKS), so a
runner that configures then at once activates a controller has it confirmed 'active'."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hydro_msgs_py import topics
from hydro_msgs_py.qos import qos_for
from hydro_node_common import Arbitration, Counters

from support.ros import wait_for

NAME = "/late_follow_controller"


def test_an_activation_before_the_event_subscription_matched_is_confirmed(
    make_node: Callable[..., Node], ros_executor: Any, ros_test_env: Any
) -> None:
    probe = make_node("hydro_plant_probe")
    arbitration = Arbitration(probe, Counters(probe, Arbitration.COUNTERS), lambda *_: None)
    # another participant, as another process: matching with it takes discovery
    other = Context()
    rclpy.init(context=other, domain_id=ros_test_env.domain_id)
    controller = LifecycleNode(NAME.lstrip("/"), context=other)
    controller.trigger_configure()  # inactive, publishing on the command topic
    controller.create_lifecycle_publisher(JointState, topics.COMMAND,
                                          qos_for(topics.COMMAND, "lockstep"))
    activated: list[bool] = []
    watch = arbitration._watch  # noqa: SLF001

    def activate_then_watch(name: str) -> None:
        # activated between its 'inactive' answer and the subscription: the event is lost
        if name == NAME and not activated:
            activated.append(controller.trigger_activate() is not None)
        watch(name)

    arbitration._watch = activate_then_watch  # type: ignore[method-assign]  # noqa: SLF001
    executor = SingleThreadedExecutor(context=other)
    executor.add_node(controller)
    spinning = threading.Thread(target=executor.spin, daemon=True)
    spinning.start()
    try:
        def state() -> str:
            known = arbitration.arbiter.controllers.get(NAME)
            return known.state if known is not None else ""

        assert wait_for(lambda: bool(activated), ros_executor, timeout=30), state()
        assert wait_for(lambda: state() == "active", ros_executor, timeout=10), state()
        assert controller._state_machine.current_state[1] == "active"  # noqa: SLF001
    finally:
        executor.shutdown()
        spinning.join(timeout=10)
        controller._state_machine.destroy_when_not_in_use()  # noqa: SLF001
        controller.destroy_node()
        other.try_shutdown()
