"""The rig's nodes in the runner's own process (the default layout), and the ROS arguments
every node of a run takes, in this process or as a child: the scenario's parameter file (under
a namespace, a copy with its node sections moved there) and the namespace remapping.
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rclpy.context import Context
from rclpy.logging import LoggingSeverity, set_logger_level
from rclpy.node import Node
from rclpy.parameter import Parameter

from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT
from hydro_bringup.rig.plan import RunPlan
from hydro_bringup.running.plant_view import InProcessPlant
from hydro_msgs_py import topics
from hydro_msgs_py.scenario import dump_params_file, load_params_file, under_namespace


class NodeArguments:
    """``--ros-args --params-file FILE [-r __ns:=NS]`` for the nodes of a run; the moved copy
    of the file lives until :meth:`cleanup`."""

    def __init__(self, config: Path, namespace: str) -> None:
        self.config = config
        self.namespace = namespace
        self._dir: tempfile.TemporaryDirectory[str] | None = None

    def arguments(self) -> list[str]:
        return ["--ros-args", "--params-file", str(self._params_file()),
                *topics.namespace_arguments(self.namespace)]

    def _params_file(self) -> Path:
        if not self.namespace:
            return self.config
        if self._dir is None:
            self._dir = tempfile.TemporaryDirectory(prefix="hydro-ns-")
            moved = under_namespace(load_params_file(self.config), self.namespace)
            dump_params_file(moved, Path(self._dir.name) / self.config.name)
        return Path(self._dir.name) / self.config.name

    def cleanup(self) -> None:
        if self._dir is not None:
            self._dir.cleanup()
            self._dir = None


def set_log_level(namespace: str, node: str, level: str | None) -> None:
    """In this process: ``level`` ('warn', ...; None: leave ROS's) for the logger of ``node``
    under ``namespace``."""
    if level is not None:
        set_logger_level(".".join([*namespace.split("/")[1:], node]),
                         getattr(LoggingSeverity, level.upper()))


def _parameters(values: Mapping[str, Any]) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


def start_nodes(plan: RunPlan, context: Context, arguments: list[str],
                log_level: str | None) -> dict[str, Node]:
    """The plant, the observer, the controller and the standby controllers, in ``context``,
    with the runner's parameters as overrides (a node that rejects one raises here)."""
    from hydro_controller.node import ControllerNode
    from hydro_observer.node import ObserverNode
    from hydro_plant.node import PlantNode

    _: type[InProcessPlant] = PlantNode  # mypy: the plant node has what NodePlant reads
    nodes: dict[str, Node] = {}
    for name, cls in ((PLANT, PlantNode), (OBSERVER, ObserverNode),
                      (CONTROLLER, ControllerNode)):
        set_log_level(plan.namespace, name, log_level)
        nodes[name] = cls(context=context, cli_args=arguments,
                          parameter_overrides=_parameters(plan.topology.overrides[name]))
    for name in plan.standby:
        set_log_level(plan.namespace, name, log_level)
        nodes[name] = ControllerNode(name, context=context, cli_args=arguments,
                                     parameter_overrides=_parameters(
                                         plan.standby_overrides(name)))
    return nodes


__all__ = ["NodeArguments", "set_log_level", "start_nodes"]
