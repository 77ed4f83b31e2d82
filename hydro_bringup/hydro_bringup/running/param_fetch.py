"""The resolved parameters of nodes in other processes, from their parameter services
(:class:`ParameterFetch`), for the bag; docs/design.md, "Decisions" (15).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future

from hydro_node_common import plain

PARAM_RETRY_S = 2.0  # a parameter request unanswered this long is sent again


class ParameterFetch:
    """Each added node's parameters, fetched once; ``on_values(node, values)`` gets them
    (name -> plain value, sorted by name).

    For each node, once its services are up: list_parameters, get_parameter_types (a declared
    parameter without a value makes get_parameters answer nothing), get_parameters. A request
    not answered within PARAM_RETRY_S is sent again from the start (a response can be lost
    while the service's side of the match is not complete). Polled from the runner's tick:
    nothing here blocks the executor.
    """

    def __init__(self, node: Node, on_values: Callable[[str, dict[str, Any]], None]) -> None:
        self._node = node
        self._on_values = on_values
        self.clients: dict[str, AsyncParameterClient] = {}
        self.fetched: set[str] = set()
        # node -> (request, step, names, monotonic time sent)
        self._requests: dict[str, tuple[Future, str, list[str], float]] = {}

    def add(self, name: str) -> None:
        """Fetch the parameters of node ``name`` (relative to the fetching node's namespace)."""
        self.clients[name] = AsyncParameterClient(self._node, name)

    def complete(self) -> bool:
        """Whether every added node's parameters are in."""
        return self.fetched >= set(self.clients)

    def poll(self) -> None:
        """Send the next request of each node whose last one was answered (or is overdue)."""
        now = time.monotonic()
        for name, client in self.clients.items():
            if name in self.fetched:
                continue
            pending = self._requests.get(name)
            if pending is None:
                if client.services_are_ready():
                    self._requests[name] = (client.list_parameters(), "list", [], now)
                continue
            future, step, names, sent = pending
            if not future.done() or future.result() is None:
                if now - sent > PARAM_RETRY_S:
                    del self._requests[name]  # start over on the next poll
                continue
            response = future.result()
            if step == "list":
                names = list(response.result.names)
                self._requests[name] = (client.get_parameter_types(names), "types", names, now)
            elif step == "types":
                names = [n for n, t in zip(names, response.types, strict=True)
                         if t != Parameter.Type.NOT_SET.value]
                self._requests[name] = (client.get_parameters(names), "values", names, now)
            else:
                values = {k: plain(parameter_value_to_python(v))
                          for k, v in zip(names, response.values, strict=True)}
                self.fetched.add(name)
                self._on_values(name, dict(sorted(values.items())))


__all__ = ["PARAM_RETRY_S", "ParameterFetch"]
