"""Confirming a controller's announcement by its lifecycle state, as the ROS graph tells it.

:class:`LifecycleCheck` asks ``<node>/get_state`` asynchronously and calls ``on_result(node,
state)``; the caller decides (docs/safety.md, "States that cannot be forged by a bare
publisher").
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Final

from lifecycle_msgs.srv import GetState
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

GET_STATE_TYPE: Final = "lifecycle_msgs/srv/GetState"
PRIMARY_STATES: Final = ("unconfigured", "inactive", "active", "finalized")
RETRY_S: Final = 0.05
REQUEST_TIMEOUT_S: Final = 2.0
GIVE_UP_S: Final = 10.0
"""How long a claim for a node that is not (yet) a lifecycle node in the graph is tried again:
a new process is discovered within 1.5-2 s here; a new claim starts it over."""


def split_name(node: str) -> tuple[str, str]:
    """(namespace, name) of a fully qualified node name: '/rig1/ctrl' -> ('/rig1', 'ctrl')."""
    namespace, _, name = node.rpartition("/")
    return namespace or "/", name


class LifecycleCheck:
    """Asks each announced controller's get_state service and reports the state it answers.

    A check runs when an announcement says something else than the state already confirmed (a
    repeat costs nothing), asynchronously (a node's loop never waits on it), one request per
    controller at a time: a claim made while one is in flight is checked again after it. A node
    not discovered yet, a service not matched yet or a state in transition is tried again on a
    steady timer (for GIVE_UP_S at most); a request unanswered for REQUEST_TIMEOUT_S is given up
    and tried again.

    Args:
        node: the node whose graph and clients it uses.
        on_result: called with (controller, confirmed state label).
    """

    def __init__(self, node: Node, on_result: Callable[[str, str], None]) -> None:
        self._node = node
        self._on_result = on_result
        self._clients: dict[str, Any] = {}
        self._pending: dict[str, float] = {}  # node -> monotonic time of the request
        self._again: dict[str, float] = {}  # to check (again) once possible -> since when
        self.not_lifecycle: set[str] = set()  # announced, in the graph, no get_state service
        node.create_timer(RETRY_S, self._retry, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def checking(self, controller: str) -> bool:
        """Whether a check of ``controller`` is in flight or waiting to be retried."""
        return controller in self._pending or controller in self._again

    def request(self, controller: str) -> None:
        """Check ``controller``'s lifecycle state now, or once the request in flight is done."""
        self._again.setdefault(controller, time.monotonic())
        if controller not in self._pending:
            self._try(controller)

    def _retry(self) -> None:
        now = time.monotonic()
        for name, sent in list(self._pending.items()):
            if now - sent > REQUEST_TIMEOUT_S:  # never answered (the node died?): ask again
                del self._pending[name]
                self._again.setdefault(name, now)
                client = self._clients.pop(name, None)
                if client is not None:
                    self._node.destroy_client(client)
        for name, since in sorted(self._again.items()):
            if name in self._pending:
                continue
            if now - since > GIVE_UP_S:
                del self._again[name]  # not a lifecycle node: stays unconfirmed
            else:
                self._try(name)

    def _offers_get_state(self, controller: str) -> bool:
        namespace, name = split_name(controller)
        try:
            services = self._node.get_service_names_and_types_by_node(name, namespace)
        except Exception:  # noqa: BLE001 - rclpy's NodeNameNonExistentError: not in the graph
            return False
        wanted = f"{controller}/get_state"
        offered = any(s == wanted and GET_STATE_TYPE in types for s, types in services)
        if offered:
            self.not_lifecycle.discard(controller)
        else:
            self.not_lifecycle.add(controller)
        return offered

    def _try(self, controller: str) -> None:
        if not self._offers_get_state(controller):
            return  # not (yet) a lifecycle node in the graph: the timer tries again
        client = self._clients.get(controller)
        if client is None:
            client = self._node.create_client(GetState, f"{controller}/get_state")
            self._clients[controller] = client
        if not client.service_is_ready():
            return
        self._again.pop(controller, None)
        self._pending[controller] = time.monotonic()
        future = client.call_async(GetState.Request())
        future.add_done_callback(lambda f, c=controller: self._answered(c, f))

    def _answered(self, controller: str, future: Any) -> None:
        if self._pending.pop(controller, None) is None:
            return  # given up on: a newer request is or will be in flight
        try:
            label = str(future.result().current_state.label)
        except Exception:  # noqa: BLE001 - a failed call: ask again
            self._again.setdefault(controller, time.monotonic())
            return
        if label not in PRIMARY_STATES:  # in a transition: ask again
            self._again.setdefault(controller, time.monotonic())
            return
        self._on_result(controller, label)
        if controller in self._again:
            self._try(controller)

    def forget(self, controller: str) -> None:
        """Stop checking ``controller`` (it left the graph)."""
        self._again.pop(controller, None)
        self._pending.pop(controller, None)
        self.not_lifecycle.discard(controller)
        client = self._clients.pop(controller, None)
        if client is not None:
            self._node.destroy_client(client)


__all__ = ["LifecycleCheck", "split_name"]
