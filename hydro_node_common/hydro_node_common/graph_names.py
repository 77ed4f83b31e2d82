"""The nodes behind a topic's endpoints, by fully qualified name, as the ROS graph shows them."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, Final

UNKNOWN: Final = "_NODE_NAME_UNKNOWN_"
"""What the graph names the node of an endpoint whose participant is not discovered in full."""


def endpoint_nodes(infos: Iterable[Any]) -> list[str]:
    """The fully qualified names of the nodes behind ``infos``, in their order.

    Args:
        infos: rclpy TopicEndpointInfo, as ``Node.get_publishers_info_by_topic`` or
            ``get_subscriptions_info_by_topic`` return them.

    Returns:
        '/ns/name' for each endpoint whose node is known; an endpoint of a node not
        discovered in full yet is left out.
    """
    return [f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos
            if UNKNOWN not in i.node_name]


__all__ = ["UNKNOWN", "endpoint_nodes"]
