"""A controller written from docs/controllers.md alone: a plain rclpy lifecycle node, no hydro_*
import, a proportional law on the measured position; it answers only what arrives while it is
active, and announces nothing on /hydro/controller/state. Run as a script it is an executable
`hydro run --controller-exe` starts (unconfigured: the runner configures and activates it)."""

from __future__ import annotations

import sys
from typing import Any

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE)


class GuideController(LifecycleNode):
    """u_k = kp (x3ref - y_k), published while active, stamped with the sample it answers."""

    def __init__(self, name: str, context: Any, kp: float = 0.05, x3ref: float = 0.2) -> None:
        super().__init__(name, context=context)
        self.kp, self.x3ref = kp, x3ref
        self.answered: list[int] = []  # the stamps it answered, in ns
        self._pub: Any = None
        self._sub: Any = None

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._pub = self.create_lifecycle_publisher(JointState, "hydro/controller/command",
                                                    LOCKSTEP_QOS)
        self._sub = self.create_subscription(JointState, "hydro/plant/position",
                                             self._on_position, LOCKSTEP_QOS)
        # the estimate is taken as the rig's own controller takes it (unused by this law)
        self._estimate = self.create_subscription(JointState, "hydro/observer/estimate",
                                                  lambda _msg: None, LOCKSTEP_QOS)
        return TransitionCallbackReturn.SUCCESS

    def _on_position(self, msg: JointState) -> None:
        if self._pub is None or not self._pub.is_activated:
            return
        out = JointState()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = self.get_fully_qualified_name()
        out.name = ["servo_valve"]
        out.effort = [self.kp * (self.x3ref - msg.position[0])]
        self._pub.publish(out)
        self.answered.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)

    def destroy_node(self) -> None:
        self._state_machine.destroy_when_not_in_use()  # rclpy 7.1 keeps the handle otherwise
        super().destroy_node()


def main() -> None:
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=sys.argv)
    node = GuideController("guide_controller", rclpy.get_default_context())
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
