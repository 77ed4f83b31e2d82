"""hydro_bringup/launch/rig.launch.py against the graph runner's topology.

`launch` and `launch_ros` have no wheels here, so the file is not launched. What is tested: it
parses; its nodes are the runner's three, each with the package, executable and name the
runner starts (the controller a LifecycleNode); and its OpaqueFunction, run with minimal
stand-ins for the launch classes (recording their arguments), gives each node the resolved
parameter file, under a namespace the runner's moved sections (and no remapping: the
nodes' topic names are relative, the namespace moves them).
"""

from __future__ import annotations

import ast
import importlib.util
import runpy
import sys
import types
from pathlib import Path
from typing import Any
from unittest import mock

import pytest

from hydro_bringup.closed_loop.scenario_files import resolve_scenario
from hydro_bringup.running.graph import NODE_MODULES
from hydro_bringup.running.record_command import recording_overrides
from hydro_msgs_py import topics
from hydro_msgs_py.scenario import load_params_file

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = ROOT / "hydro_bringup" / "launch" / "rig.launch.py"
CONTROLLER = "hydro_controller"


def node_calls() -> list[tuple[str, dict[str, Any]]]:
    """(class name, constant keyword arguments) of each Node / LifecycleNode in the file."""
    calls = []
    for node in ast.walk(ast.parse(LAUNCH.read_text(), str(LAUNCH))):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in ("Node", "LifecycleNode"):
            kwargs = {k.arg: k.value.value for k in node.keywords
                      if k.arg and isinstance(k.value, ast.Constant)}
            calls.append((node.func.id, kwargs))
    return calls


def console_scripts(package: str) -> dict[str, str]:
    captured: dict[str, Any] = {}
    with (mock.patch("setuptools.setup", side_effect=lambda **kw: captured.update(kw)),
          pytest.MonkeyPatch.context() as mp):
        mp.chdir(ROOT / package)
        runpy.run_path("setup.py", run_name="__main__")
    entries = captured["entry_points"]["console_scripts"]
    return dict(tuple(s.strip() for s in e.split("=")) for e in entries)


def test_the_nodes_are_the_runners() -> None:
    # the rig's nodes, named in the file; a controller of one's own is named at launch
    calls = [(cls, kw) for cls, kw in node_calls() if "name" in kw]
    assert sorted(kw["name"] for _, kw in calls) == sorted(NODE_MODULES)
    for cls, kw in calls:
        assert cls == ("LifecycleNode" if kw["name"] == CONTROLLER else "Node")
        module = NODE_MODULES[kw["name"]]
        assert kw["package"] == module.split(".")[0]
        # the executable runs the module the runner starts with `python -m`
        assert console_scripts(kw["package"])[kw["executable"]] == f"{module}:main"


class _Recorded:
    """Stand-in for a launch class: keeps its arguments."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args, self.kwargs = args, kwargs


class _Configuration(_Recorded):
    def perform(self, context: dict[str, str]) -> str:
        return context[self.args[0]]


def launch_nodes(monkeypatch: pytest.MonkeyPatch, **arguments: str) -> list[_Recorded]:
    """The nodes the launch file's OpaqueFunction returns for these launch arguments (the
    declared defaults for the others)."""
    modules = {name: types.ModuleType(name) for name in
               ("launch", "launch.actions", "launch.event_handlers", "launch.events",
                "launch.substitutions",
                "launch_ros", "launch_ros.actions", "launch_ros.event_handlers",
                "launch_ros.events", "launch_ros.events.lifecycle")}
    for attr, module in [("LaunchDescription", "launch"), ("LaunchContext", "launch"),
                         ("DeclareLaunchArgument", "launch.actions"),
                         ("OpaqueFunction", "launch.actions"), ("EmitEvent", "launch.actions"),
                         ("RegisterEventHandler", "launch.actions"),
                         ("matches_action", "launch.events"),
                         ("OnShutdown", "launch.event_handlers"),
                         ("OnStateTransition", "launch_ros.event_handlers"),
                         ("ChangeState", "launch_ros.events.lifecycle"),
                         ("Node", "launch_ros.actions"), ("LifecycleNode", "launch_ros.actions")]:
        setattr(modules[module], attr, type(attr, (_Recorded,), {}))
    modules["launch.substitutions"].LaunchConfiguration = _Configuration  # type: ignore[attr-defined]
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("rig_launch", LAUNCH)
    assert spec is not None and spec.loader is not None
    launch = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(launch)
    entities = launch.generate_launch_description().args[0]
    declared = {e.args[0]: e.kwargs["default_value"] for e in entities
                if type(e).__name__ == "DeclareLaunchArgument"}
    assert set(arguments) <= set(declared)
    (opaque,) = [e for e in entities if type(e).__name__ == "OpaqueFunction"]
    nodes: list[_Recorded] = opaque.kwargs["function"]({**declared, **arguments})
    return nodes


def test_default_launch_is_fig7_without_namespace(monkeypatch: pytest.MonkeyPatch) -> None:
    nodes = launch_nodes(monkeypatch)
    fig7 = str(resolve_scenario(Path("fig7")))
    for node in nodes:
        assert node.kwargs["namespace"] == "" and "remappings" not in node.kwargs
        assert node.kwargs["parameters"][0] == fig7
        assert node.kwargs["parameters"][1] == {}


def test_namespaced_launch_moves_what_the_runner_moves(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    config = ROOT / "config" / "fig4.yaml"
    entities = launch_nodes(monkeypatch, params_file=str(config), namespace="rig1",
                            record="true")
    nodes = [e for e in entities if type(e).__name__ in ("Node", "LifecycleNode")]
    # the runner's node arguments under /rig1: its namespace only, as the launch file's
    assert topics.namespace_arguments("/rig1") == ["-r", "__ns:=/rig1"]
    for node in nodes:
        assert node.kwargs["namespace"] == "/rig1" and "remappings" not in node.kwargs
        moved = load_params_file(node.kwargs["parameters"][0])
        assert "/rig1/hydro_plant" in moved and "/hydro_plant" not in moved
        assert moved["/rig1/hydro_plant"] == load_params_file(config)["/hydro_plant"]
    # record:=true: the runner's own overrides for its children (the recorder counted)
    overrides = {n.kwargs["name"]: n.kwargs["parameters"][1] for n in nodes}
    assert overrides == recording_overrides(config)
    assert overrides["hydro_plant"]["start.hold"] is True
    assert overrides["hydro_plant"]["expected_subscribers.position"] == 3
    # the moved file's folder (one per launch) is removed when the launch shuts down
    (folder,) = {Path(n.kwargs["parameters"][0]).parent for n in nodes}
    (handler,) = [e for e in entities if type(e).__name__ == "RegisterEventHandler"]
    assert type(handler.args[0]).__name__ == "OnShutdown" and folder.is_dir()
    handler.args[0].kwargs["on_shutdown"](None, None)
    assert not folder.exists()


def test_a_controller_of_ones_own_replaces_ours_and_is_activated(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """controller:=PACKAGE/EXECUTABLE: that lifecycle node in hydro_controller's place, with the
    scenario and its own file, configured at launch and activated once inactive."""
    mine = "/tmp/pi_servo.yaml"
    entities = launch_nodes(monkeypatch, controller="pi_servo_controller/pi_servo_controller_node",
                            controller_name="pi", controller_params_file=mine)
    nodes = [e for e in entities if type(e).__name__ in ("Node", "LifecycleNode")]
    assert sorted(n.kwargs["name"] for n in nodes) == ["hydro_observer", "hydro_plant", "pi"]
    (pi,) = [n for n in nodes if n.kwargs["name"] == "pi"]
    assert type(pi).__name__ == "LifecycleNode"
    assert (pi.kwargs["package"], pi.kwargs["executable"]) == ("pi_servo_controller",
                                                               "pi_servo_controller_node")
    assert pi.kwargs["parameters"] == [str(resolve_scenario(Path("fig7"))), mine]
    events = [e for e in entities if type(e).__name__ in ("EmitEvent", "RegisterEventHandler")]
    (configure,) = [e for e in events if type(e).__name__ == "EmitEvent"]
    assert configure.kwargs["event"].kwargs["transition_id"] == 1  # TRANSITION_CONFIGURE
    (handler,) = [e for e in events if type(e).__name__ == "RegisterEventHandler"]
    on_inactive = handler.args[0]
    assert on_inactive.kwargs["target_lifecycle_node"] is pi
    assert on_inactive.kwargs["goal_state"] == "inactive"
    (activate,) = on_inactive.kwargs["entities"]
    assert activate.kwargs["event"].kwargs["transition_id"] == 3  # TRANSITION_ACTIVATE
