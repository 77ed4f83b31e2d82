"""A node's command line checked before the node exists: the parameter files and ``-p`` names
must be parameters of the rig's nodes (one line naming the closest known one)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Final

from hydro_node_common.specs import Spec


def _ros_args_items(args: Sequence[str], flags: tuple[str, ...]) -> list[tuple[str, str]]:
    """(flag, value) for each of ``flags`` in the ``--ros-args`` parts of a command line, in
    order."""
    found, in_ros = [], False
    items = list(args)
    for i, a in enumerate(items):
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a in flags and i + 1 < len(items):
            found.append((a, items[i + 1]))
    return found


def _ros_args_values(args: Sequence[str], flags: tuple[str, ...]) -> list[str]:
    """The values following any of ``flags`` in the ``--ros-args`` parts of a command line."""
    return [value for _, value in _ros_args_items(args, flags)]


def scoped_name(name: str) -> tuple[str, str]:
    """rcl's node-scoped ``-p node:name:=value``: (node, name); ('', name) for a plain one."""
    node, sep, param = name.rpartition(":")
    return (node, param) if sep else ("", name)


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
    files = ros_args_params_files(args)
    seen: list[str] = []
    for path in files:
        try:
            sections = load_params_file(path)
        except ScenarioError as exc:
            return str(exc)
        seen += [p for p in sections if p not in seen]
        for pattern, params in sections.items():
            if matches(pattern, fqn):
                known = shared if "*" in pattern else own
                for key in params:
                    if key not in known:
                        return unknown_parameter(f"{path}: {pattern} ", key, known)
    base = fqn.rsplit("/", 1)[1]
    if files and not any(matches(pattern, fqn) for pattern in seen):
        return (f"no section of {', '.join(files)} reaches {fqn} (its sections: "
                f"{', '.join(seen) or 'none'}): name one '{fqn}:' or '/**/{base}:'"
                ", or give '/**:' what every node takes")
    missed = [p for p in seen if "*" not in p and p.strip("/") == node_name]
    if missed and not any(matches(p, fqn) for p in seen if "*" not in p):
        return (f"the section {missed[0]} of {', '.join(files)} does not reach {fqn} (renamed "
                f"or moved), so only '/**' does and its own parameters would be the defaults: "
                f"name a section '{fqn}:' or '/**/{base}:' (e.g. a copy of {missed[0]})")
    for item in _ros_args_values(args, ("-p", "--param")):
        node, name = scoped_name(item.partition(":=")[0])
        known = own if node and matches(node, fqn) else shared
        if name not in known:
            return unknown_parameter(f"-p {node}:" if node else "-p ", name, known)
    return None


def overridden_plain(node_name: str, args: Sequence[str]) -> list[str]:
    """A warning line for each plain ``-p name:=value`` that a parameter file's section beats
    for this node, as rcl orders them: a section naming the node (not '/**') wins over any
    plain ``-p``, a '/**' section of a later file over an earlier ``-p``."""
    from hydro_msgs_py.scenario import ScenarioError, load_params_file, matches

    fqn = _node_fqn(node_name, args)
    items = _ros_args_items(args, ("-p", "--param", "--params-file"))
    plain = {scoped_name(v.partition(":=")[0])[1]: (i, v) for i, (f, v) in enumerate(items)
             if f != "--params-file" and not scoped_name(v.partition(":=")[0])[0]}
    warned: dict[str, str] = {}
    for i, (flag, path) in enumerate(items):
        if flag != "--params-file":
            continue
        try:
            sections = load_params_file(path)
        except ScenarioError:
            continue
        for pattern, params in sections.items():
            if not matches(pattern, fqn):
                continue
            for name in params:
                if name not in plain or name in warned:
                    continue
                at, given = plain[name]
                if pattern.strip("/") != "**" or i > at:
                    warned[name] = (f"warning: -p {given} is overridden by {path}'s section "
                                    f"{pattern} ({name} = {params[name]!r}); to set it, give "
                                    f"-p {node_name}:{given} after the file")
    return list(warned.values())
