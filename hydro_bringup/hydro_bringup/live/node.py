"""The live view's node for a rig it did not start (``hydro live``): raw best-effort
subscriptions to the rig's topics (a best-effort reader never holds a reliable writer back),
each message handed to the live server; docs/foxglove/README.md.
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState

from hydro_bringup.live.server import LiveServer
from hydro_msgs_py import cdr, topics

NODE_NAME = "hydro_live"
DEPTH = 100  # messages a subscription buffers between two spins (a lockstep burst)
MESSAGE_CLASSES: dict[str, type] = {
    "sensor_msgs/msg/JointState": JointState,
    "sensor_msgs/msg/FluidPressure": FluidPressure,
    "rosgraph_msgs/msg/Clock": Clock,
}
LIVE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)
"""Matches the rig's writers in both timings (reliable or not, volatile)."""


class LiveNode(Node):
    """Subscribes to every rig topic under ``namespace`` and offers what comes to ``server``
    (under the rig-relative names, as docs/foxglove's layout spells them)."""

    def __init__(self, server: LiveServer, *, context: Any = None, namespace: str = "") -> None:
        super().__init__(NODE_NAME, context=context, namespace=namespace or None,
                         start_parameter_services=False)
        self.server = server
        self.counts: dict[str, int] = dict.fromkeys(topics.MESSAGE_TYPES, 0)
        for topic, type_name in topics.MESSAGE_TYPES.items():
            self.create_subscription(MESSAGE_CLASSES[type_name], topics.relative(topic),
                                     self._callback(topic), LIVE_QOS, raw=True)

    def _callback(self, topic: str) -> Any:
        offer, counts = self.server.offer, self.counts

        def on_message(data: bytes) -> None:
            counts[topic] += 1
            if len(data) >= 12:
                offer(topic, data, cdr.stamp_ns(data))

        return on_message


__all__ = ["LIVE_QOS", "NODE_NAME", "LiveNode"]
