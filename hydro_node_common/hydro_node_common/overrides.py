"""A node's command line checked before the node exists: the parameter files and ``-p`` names
must be parameters of the rig's nodes (one line naming the closest known one)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Final

from hydro_node_common.specs import Spec


def _ros_args_values(args: Sequence[str], flags: tuple[str, ...]) -> list[str]:
    """The values following any of ``flags`` in the ``--ros-args`` parts of a command line."""
    values, in_ros = [], False
    items = list(args)
    for i, a in enumerate(items):
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a in flags and i + 1 < len(items):
            values.append(items[i + 1])
    return values


def ros_args_params_files(args: Sequence[str]) -> list[str]:
    """The ``--params-file`` paths of the ``--ros-args`` parts of a command line."""
    return _ros_args_values(args, ("--params-file",))


ROS_OWN_PARAMETERS: Final = ("use_sim_time", "start_type_description_service")
"""The parameters every rclpy node declares itself."""
RIG_NODE_SPECS: Final = {"hydro_plant": "hydro_plant.specs:PLANT_SPECS",
                         "hydro_observer": "hydro_observer.specs:OBSERVER_SPECS",
                         "hydro_controller": "hydro_controller.specs:CONTROLLER_SPECS"}
"""The rig's nodes and their parameter tables (imported when asked for)."""


def rig_specs() -> dict[str, list[Spec]]:
    """Node name -> its parameters, for each node of RIG_NODE_SPECS that is installed."""
    import importlib

    specs: dict[str, list[Spec]] = {}
    for node, where in RIG_NODE_SPECS.items():
        module, table = where.split(":")
        try:
            specs[node] = list(getattr(importlib.import_module(module), table))
        except ImportError:
            continue
    return specs


def unknown_parameter(where: str, name: str, known: Iterable[str]) -> str:
    """'<where><name>: unknown parameter; did you mean <closest>?' (difflib; no hint when
    nothing is close)."""
    import difflib

    close = difflib.get_close_matches(name, sorted(known), n=1, cutoff=0.6)
    return f"{where}{name}: unknown parameter" + (f"; did you mean {close[0]}?" if close else "")


def _node_fqn(node_name: str, args: Sequence[str]) -> str:
    """The fully qualified name a node started as ``node_name`` takes under the ``-r
    __node:=`` / ``-r __ns:=`` remappings of a command line."""
    name, namespace = node_name, ""
    for rule in _ros_args_values(args, ("-r", "--remap")):
        key, _, value = rule.partition(":=")
        key = key.rpartition(":")[2]  # 'node:__ns' applies to that node: ours, started alone
        if key in ("__node", "__name"):
            name = value
        elif key == "__ns":
            namespace = "/" + value.strip("/") if value.strip("/") else ""
    return f"{namespace}/{name}"


def check_overrides(node_name: str, args: Sequence[str]) -> str | None:
    """What is wrong with the parameters a command line gives the rig's node ``node_name``,
    as one line, or None; checked before the node is created.

    A key of a section that names this node itself must be one it declares; a key of a
    wildcard section ('/**') and a ``-p`` name must be one this node or another node of the rig
    declares (a parameter file is shared by the rig's nodes, and each takes its own).
    """
    from hydro_msgs_py.scenario import ScenarioError, load_params_file, matches

    specs = rig_specs()
    if node_name not in specs:
        return None
    fqn = _node_fqn(node_name, args)
    own = set(ROS_OWN_PARAMETERS) | {s.name for s in specs[node_name]}
    shared = own.union(*({s.name for s in node} for node in specs.values()))
    for path in ros_args_params_files(args):
        try:
            sections = load_params_file(path)
        except ScenarioError as exc:
            return str(exc)
        for pattern, params in sections.items():
            if matches(pattern, fqn):
                known = shared if "*" in pattern else own
                for key in params:
                    if key not in known:
                        return unknown_parameter(f"{path}: {pattern} ", key, known)
    for item in _ros_args_values(args, ("-p", "--param")):
        name = item.partition(":=")[0]
        if name not in shared:
            return unknown_parameter("-p ", name, shared)
    return None
