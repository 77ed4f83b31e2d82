"""Live parameters: a node's declared values and the core objects built from them, kept in step.

A live change is validated in the on-set callback (building the core objects from the candidate
values, no side effects) and applied in the post-set callback (demo_nodes_py's
set_parameters_callback).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Generic, TypeVar

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from hydro_msgs_py.parameters import ParameterError
from hydro_node_common.specs import Spec, declare, plain

T = TypeVar("T")


class LiveParameters(Generic[T]):
    """A node's declared parameters and the core objects built from them, kept in step.

    ``build(values)`` makes the core objects (raising the cores' ParameterError for a bad
    value); it runs at start-up (errors propagate: the node does not start), in the on-set
    callback for a candidate change (errors reject the change with the one-line reason), and
    in the post-set callback, whose result goes to ``apply``. While ``running()`` is true a
    change to a ``run_locked`` spec (a safety setting) is refused, whatever its value.
    """

    def __init__(
        self,
        node: Node,
        specs: Sequence[Spec],
        build: Callable[[Mapping[str, Any]], T],
        apply: Callable[[T, list[str]], None] | None = None,
        errors: tuple[type[Exception], ...] = (ValueError,),
        running: Callable[[], bool] | None = None,
    ) -> None:
        self.specs = {s.name: s for s in specs}
        self.values = declare(node, specs)
        self._build = build
        self._apply = apply
        self._errors: tuple[type[Exception], ...] = (ParameterError, *errors)
        self.built: T = build(self.values)
        self._node = node
        self._running = running
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._commit)

    def _candidate(self, params: Sequence[Parameter]) -> dict[str, Any]:
        values = dict(self.values)
        for p in params:
            if p.name in self.specs:
                self.specs[p.name].check(plain(p.value))
                values[p.name] = plain(p.value)
        return values

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        if self._running is not None and self._running():
            locked = [p.name for p in params
                      if p.name in self.specs and self.specs[p.name].run_locked]
            if locked:
                return SetParametersResult(
                    successful=False, reason=f"parameter '{locked[0]}' is read-only while the "
                    "run is live (a safety setting: set it at start, or before start.hold is "
                    "released)")
        try:
            self._build(self._candidate(params))
        except self._errors as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _commit(self, params: list[Parameter]) -> None:
        changed = [p.name for p in params if p.name in self.specs]
        if not changed:
            return
        self.values = self._candidate(params)
        self.built = self._build(self.values)
        self._node.get_logger().info(
            "parameters changed: " + ", ".join(f"{n} = {self.values[n]!r}" for n in changed)
        )
        if self._apply is not None:
            self._apply(self.built, changed)
