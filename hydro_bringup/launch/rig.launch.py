"""The rig: plant, observer and controller (a lifecycle node) with one scenario parameter file.

    ros2 launch hydro_bringup rig.launch.py params_file:=fig4 namespace:=/rig1 record:=true
    ros2 launch hydro_bringup rig.launch.py controller:=PACKAGE/EXECUTABLE controller_name:=NAME
Every argument (--show-args): docs/interfaces.md, "Namespaced rigs" ("The launch file").
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Any

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnShutdown
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition

from hydro_bringup.closed_loop.scenario_files import resolve_scenario
from hydro_bringup.running.record_command import recording_overrides
from hydro_msgs_py import topics
from hydro_msgs_py.scenario import dump_params_file, load_params_file, under_namespace


def _own_controller(context: LaunchContext, params_file: Path, common: dict[str, Any]
                    ) -> list[Any]:
    """A controller executable of one's own, configured then activated by launch's
    lifecycle events; [] for the rig's hydro_controller."""
    chosen = LaunchConfiguration("controller").perform(context)
    if not chosen:
        return []
    package, _, executable = chosen.partition("/")
    if not package or not executable:
        raise ValueError(f"controller:={chosen!r}: expected PACKAGE/EXECUTABLE")
    name = LaunchConfiguration("controller_name").perform(context) or executable
    own = LaunchConfiguration("controller_params_file").perform(context)
    node = LifecycleNode(package=package, executable=executable, name=name,
                         parameters=[str(params_file), *([own] if own else [])], **common)
    configure = EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                            transition_id=Transition.TRANSITION_CONFIGURE))
    activate = RegisterEventHandler(OnStateTransition(
        target_lifecycle_node=node, goal_state="inactive",
        entities=[EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                              transition_id=Transition.TRANSITION_ACTIVATE))]))
    return [node, activate, configure]


def _rig(context: LaunchContext) -> list[Any]:
    namespace = topics.check_namespace(LaunchConfiguration("namespace").perform(context))
    params_file = resolve_scenario(Path(LaunchConfiguration("params_file").perform(context)))
    wait = LaunchConfiguration("record").perform(context).lower() == "true"
    overrides = recording_overrides(params_file) if wait else {}
    cleanup: list[Any] = []
    if namespace:  # the node sections moved under the namespace, as the graph runner does
        folder = Path(tempfile.mkdtemp(prefix="hydro-launch-"))
        moved = folder / params_file.name
        dump_params_file(under_namespace(load_params_file(params_file), namespace), moved)
        params_file = moved
        # the nodes read it when they start: it goes when the launch shuts down
        cleanup.append(RegisterEventHandler(OnShutdown(
            on_shutdown=lambda _event, _context: shutil.rmtree(folder, ignore_errors=True))))
    # the nodes' topic names are relative: the namespace moves them (topics.relative)
    common = {"namespace": namespace, "output": "screen"}
    own = _own_controller(context, params_file, common)
    return [
        Node(package="hydro_plant", executable="hydro_plant_node", name="hydro_plant",
             parameters=[str(params_file), overrides.get("hydro_plant", {})], **common),
        Node(package="hydro_observer", executable="hydro_observer_node", name="hydro_observer",
             parameters=[str(params_file), overrides.get("hydro_observer", {})], **common),
        *(own or [LifecycleNode(
            package="hydro_controller", executable="hydro_controller_node",
            name="hydro_controller",
            parameters=[str(params_file), overrides.get("hydro_controller", {})], **common)]),
        *cleanup,
    ]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value="fig7",
                              description="scenario parameter file, or an installed one's name"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="the rig's namespace ('/rig1'); '' for none"),
        DeclareLaunchArgument("record", default_value="false",
                              description="true: the rig waits for `hydro record` (every "
                              "sample in the bag)"),
        DeclareLaunchArgument("controller", default_value="",
                              description="PACKAGE/EXECUTABLE of a controller of one's own "
                              "in place of hydro_controller; '' for ours"),
        DeclareLaunchArgument("controller_name", default_value="",
                              description="its node name ('' : the executable's name)"),
        DeclareLaunchArgument("controller_params_file", default_value="",
                              description="its own parameter file, after the scenario's"),
        OpaqueFunction(function=_rig),
    ])
