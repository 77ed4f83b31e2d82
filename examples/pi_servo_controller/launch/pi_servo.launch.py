"""pi_servo_controller's node, beside a rig started elsewhere (docs/controllers.md, "By hand").

    ros2 launch pi_servo_controller pi_servo.launch.py scenario:=/path/to/fig7.yaml
``scenario`` gives Te, timing and x3_ref, the package's config/pi_servo.yaml the gains;
``autostart:=false`` leaves the node unconfigured for a lifecycle manager or ``hydro switch``.
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode


def _node(context: LaunchContext) -> list[LifecycleNode]:
    scenario = LaunchConfiguration("scenario").perform(context)
    gains = os.path.join(get_package_share_directory("pi_servo_controller"), "config",
                         "pi_servo.yaml")
    autostart = LaunchConfiguration("autostart").perform(context).lower() == "true"
    return [LifecycleNode(
        package="pi_servo_controller", executable="pi_servo_controller_node",
        name="pi_servo_controller",
        namespace=LaunchConfiguration("namespace").perform(context),
        parameters=[*([scenario] if scenario else []), gains, {"autostart": autostart}],
        output="screen")]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("scenario", default_value="",
                              description="the rig's scenario parameter file ('' : defaults)"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="the rig's namespace ('/rig1'); '' for none"),
        DeclareLaunchArgument("autostart", default_value="true",
                              description="configure and activate at start-up"),
        OpaqueFunction(function=_node),
    ])
