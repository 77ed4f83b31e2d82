"""Before sample 0, the plant asks the rig's other nodes for the run parameters every node
shares (Te, duration, timing) and refuses to start where one disagrees (docs/safety.md,
"Nodes that disagree")."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any, Final

from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from hydro_node_common.graph_names import endpoint_nodes

SHARED: Final = ("Te", "duration", "timing")
ASK_S: Final = 1.0
"""How long a node's parameter services may take to be found and answer; one that does not is
not asked (it is named in the log)."""
POLL_S: Final = 0.01


def disagreements(own: Mapping[str, Any], others: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Each value of another node that differs from this node's, as a phrase.

    Args:
        own: this node's values of SHARED.
        others: node name -> the values of SHARED it declares (a name it does not declare is
            left out: an outside controller, a recorder).

    Returns:
        Phrases like "/hydro_observer has Te = 1e-05", sorted by node.
    """
    found = []
    for name, values in sorted(others.items()):
        for key in SHARED:
            if key in values and values[key] != own.get(key):
                found.append(f"{name} has {key} = {values[key]!r}")
    return found


def _value(p: Any) -> Any:
    kind = p.type
    if kind == ParameterType.PARAMETER_DOUBLE:
        return p.double_value
    if kind == ParameterType.PARAMETER_INTEGER:
        return float(p.integer_value)
    if kind == ParameterType.PARAMETER_STRING:
        return p.string_value
    return None


class RunAgreement:
    """Asks each subscriber of ``position`` (the plant's publisher of the position topic) for
    SHARED, once, then calls ``on_done(phrases)`` with :func:`disagreements` (empty: all
    agree). The subscribers are those the ROS graph shows once it shows as many as the
    publisher has matched (the graph's view may lag the match)."""

    def __init__(self, node: Node, position: Any, own: Mapping[str, Any],
                 on_done: Callable[[list[str]], None]) -> None:
        self._node, self._own, self._on_done = node, dict(own), on_done
        self._position = position
        self._clients: dict[str, Any] = {}
        self._asked: dict[str, Any] = {}
        self._values: dict[str, dict[str, Any]] = {}
        self._t0 = time.monotonic()
        self._timer = node.create_timer(POLL_S, self._poll,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _discover(self) -> bool:
        """Add the subscribers the graph shows; True once it shows every matched one."""
        infos = self._node.get_subscriptions_info_by_topic(self._position.topic_name)
        me = self._node.get_fully_qualified_name()
        for name in endpoint_nodes(infos):
            if name != me and name not in self._clients:
                self._clients[name] = self._node.create_client(GetParameters,
                                                               f"{name}/get_parameters")
        return bool(len(infos) >= self._position.get_subscription_count())

    def _poll(self) -> None:
        late = time.monotonic() - self._t0 > ASK_S
        if not self._discover() and not late:
            return
        for name, client in self._clients.items():
            # one request per name: rclpy answers none of a request naming an undeclared one
            if name not in self._asked and client.service_is_ready():
                self._asked[name] = [client.call_async(GetParameters.Request(names=[key]))
                                     for key in SHARED]
            futures = self._asked.get(name)
            if futures is not None and all(f.done() for f in futures) \
                    and name not in self._values:
                values = {}
                for key, future in zip(SHARED, futures, strict=True):
                    result = future.result()
                    value = _value(result.values[0]) if result and result.values else None
                    if value is not None:
                        values[key] = value
                self._values[name] = values
        if len(self._values) < len(self._clients) and not late:
            return
        self._node.destroy_timer(self._timer)
        missing = sorted(set(self._clients) - set(self._values))
        if missing:
            self._node.get_logger().info("run parameters not compared with "
                                         + ", ".join(missing) + " (no answer within "
                                         f"{ASK_S:g} s)")
        for client in self._clients.values():
            self._node.destroy_client(client)
        self._on_done(disagreements(self._own, self._values))


__all__ = ["RunAgreement", "SHARED", "disagreements"]
