"""The rig: plant, observer and controller (a lifecycle node) with one scenario parameter file.

    ros2 launch hydro_bringup rig.launch.py                          # fig7, no namespace
    ros2 launch hydro_bringup rig.launch.py params_file:=fig4 namespace:=/rig1
    ros2 launch hydro_bringup rig.launch.py params_file:=/path/to/my.yaml

params_file: a path, or the name of an installed scenario (share/hydro_bringup/config/<name>.yaml).
namespace: the rig's namespace; its nodes, topics and the file's node sections move there, as
`hydro run --namespace` does.
record: true makes the rig wait for `hydro record --out DIR [--namespace NS]`: each publisher
counts the recorder among its subscribers and the plant holds sample 0 until the recorder
releases it, so that a lockstep bag has every sample.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node

from hydro_bringup.closed_loop.scenarios import resolve_scenario
from hydro_bringup.running.record import recording_overrides
from hydro_msgs_py import topics
from hydro_msgs_py.scenario import dump_params_file, load_params_file, under_namespace


def _rig(context: LaunchContext) -> list[Node]:
    namespace = topics.check_namespace(LaunchConfiguration("namespace").perform(context))
    params_file = resolve_scenario(Path(LaunchConfiguration("params_file").perform(context)))
    wait = LaunchConfiguration("record").perform(context).lower() == "true"
    overrides = recording_overrides(params_file) if wait else {}
    if namespace:  # the node sections moved under the namespace, as the graph runner does
        moved = Path(tempfile.mkdtemp(prefix="hydro-launch-")) / params_file.name
        dump_params_file(under_namespace(load_params_file(params_file), namespace), moved)
        params_file = moved
    # the nodes' topic names are relative: the namespace moves them (topics.relative)
    common = {"namespace": namespace, "output": "screen"}
    return [
        Node(package="hydro_plant", executable="hydro_plant_node", name="hydro_plant",
             parameters=[str(params_file), overrides.get("hydro_plant", {})], **common),
        Node(package="hydro_observer", executable="hydro_observer_node", name="hydro_observer",
             parameters=[str(params_file), overrides.get("hydro_observer", {})], **common),
        LifecycleNode(package="hydro_controller", executable="hydro_controller_node",
                      name="hydro_controller",
                      parameters=[str(params_file), overrides.get("hydro_controller", {})],
                      **common),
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
        OpaqueFunction(function=_rig),
    ])
