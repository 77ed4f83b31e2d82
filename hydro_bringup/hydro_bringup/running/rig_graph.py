"""The rig's controllers as the ROS graph shows them, for ``hydro record``: any managed node
that commands the valve, announces itself or takes the controllers' inputs, whatever its
name; and which of them are hydro_controller's (docs/design.md, "hydro record").
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from hydro_msgs_py import topics

GET_STATE = "lifecycle_msgs/srv/GetState"


@dataclass(frozen=True)
class GraphNode:
    """One node of the graph: its fully qualified name, the topics it publishes and subscribes
    to and its services (name, type), all fully qualified."""

    name: str
    publishes: frozenset[str] = frozenset()
    subscribes: frozenset[str] = frozenset()
    services: frozenset[tuple[str, str]] = frozenset()


def is_controller(node: GraphNode, namespace: str, announced: Collection[str]) -> bool:
    """Whether ``node`` is a controller of the rig under ``namespace``: it publishes on the
    command topic, or it is a managed node (it offers ``<node>/get_state``) that announced
    itself on the controllers' state topic (``announced``: fully qualified names) or takes the
    controllers' inputs (the position or the estimate)."""
    if topics.namespaced(topics.COMMAND, namespace) in node.publishes:
        return True
    if (f"{node.name}/get_state", GET_STATE) not in node.services:
        return False
    inputs = {topics.namespaced(t, namespace) for t in (topics.POSITION, topics.ESTIMATE)}
    return node.name in announced or bool(inputs & node.subscribes)


def controllers(nodes: Iterable[GraphNode], namespace: str, announced: Collection[str],
                exclude: Collection[str]) -> list[str]:
    """The names, relative to ``namespace``, of the controllers among ``nodes`` in that
    namespace (not in it: another rig's), but those in ``exclude`` (relative names), sorted."""
    prefix = f"{namespace}/"
    found = []
    for node in nodes:
        if not node.name.startswith(prefix) or "/" in node.name[len(prefix):]:
            continue
        name = node.name[len(prefix):]
        if name not in exclude and is_controller(node, namespace, announced):
            found.append(name)
    return sorted(found)


def is_ours(parameters: Mapping[str, Any], declared: Collection[str]) -> bool:
    """Whether a controller with these resolved ``parameters`` is hydro_controller (any name):
    it has every parameter hydro_controller declares (``declared``: their names), the law's
    ``variant`` among them."""
    return "variant" in parameters and set(declared) <= set(parameters)


__all__ = ["GET_STATE", "GraphNode", "controllers", "is_controller", "is_ours"]
