"""Topic names, message types, joint names and frame ids of the hydro-rig graph.

The single source of these strings: nodes, the recorder and the bag tools import them from here.
The names are those of a rig without a namespace (docs/interfaces.md, "Topics" and "Namespaced
rigs").
"""

from __future__ import annotations

import re
from typing import Final

POSITION: Final = "/hydro/plant/position"
"""Measured rod position x3 [m] (and velocity x2 [m/s] with an ideal state sensor)."""

PRESSURE_DIFFERENCE: Final = "/hydro/plant/pressure_difference"
"""Measured load pressure difference x1 [Pa]."""

TRUTH: Final = "/hydro/plant/truth"
"""Ground truth for analysis: x3 [m], x2 [m/s], S*x1 [N]; recorded, never subscribed to."""

ESTIMATE: Final = "/hydro/observer/estimate"
"""Observer estimate [z1 Pa, z2 m/s, z3 m]."""

COMMAND: Final = "/hydro/controller/command"
"""Servo-valve current command u [A]."""

CONTROLLER_STATE: Final = "/hydro/controller/state"
"""Lifecycle state of each managed controller (name = node, message = state): what the plant
and the observer arbitrate the command topic by."""

CONTROLLER_REQUESTS: Final = "/hydro/controller/requests"
"""The lifecycle transitions the rig's tools ask of a controller (DiagnosticStatus: name = the
controller, message = the transition, hardware_id = who asks), published before each request:
how the plant tells a switch from a lifecycle call from outside the rig (docs/safety.md)."""

DEFAULT_CONTROLLER: Final = "/hydro_controller"
"""Fully qualified name of the default controller node (a command's default sender)."""

CLOCK: Final = "/clock"
"""Simulated time, published by the plant in lockstep mode."""

MESSAGE_TYPES: Final[dict[str, str]] = {
    POSITION: "sensor_msgs/msg/JointState",
    PRESSURE_DIFFERENCE: "sensor_msgs/msg/FluidPressure",
    TRUTH: "sensor_msgs/msg/JointState",
    ESTIMATE: "sensor_msgs/msg/JointState",
    COMMAND: "sensor_msgs/msg/JointState",
    CLOCK: "rosgraph_msgs/msg/Clock",
}
"""Topic name -> ROS 2 message type name (the form rosbag2 writes: pkg/msg/Type)."""

ALL_TOPICS: Final[tuple[str, ...]] = tuple(MESSAGE_TYPES)
"""Every topic of the graph, in the order of the interface table."""

DIAGNOSTICS: Final = "/diagnostics"
"""ROS convention topic for diagnostic_msgs/DiagnosticArray; each node reports its counters."""

REDRIVE_COMMAND: Final = "/hydro/redrive/command"
"""Command computed by an open-loop redrive (hydro replay --redrive); never applied to a plant."""

ROD_JOINT: Final = "rod"
"""Joint name of the cylinder rod (prismatic joint) in the JointState topics."""

PRESSURE_JOINT: Final = "pressure_difference"
"""Pseudo-joint carrying the estimated pressure difference z1 [Pa] in the estimate topic."""

VALVE_JOINT: Final = "servo_valve"
"""Pseudo-joint carrying the servo-valve current u [A] in the command topic."""

CYLINDER_FRAME: Final = "hydro_cylinder"
"""header.frame_id of the plant's and observer's messages: the cylinder the states belong to
(and, for FluidPressure, the location of the pressure-difference sensor)."""

VALVE_FRAME: Final = "hydro_servo_valve"
"""hardware_id of the controllers' state announcements: the servo valve they drive."""

RIG_TOPICS: Final[tuple[str, ...]] = (*ALL_TOPICS, DIAGNOSTICS, CONTROLLER_STATE,
                                       CONTROLLER_REQUESTS)
"""The topics a rig's nodes use, all of them moved under a rig's namespace."""

_NAMESPACE = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")


def check_namespace(namespace: str) -> str:
    """A rig namespace in the form used here.

    Args:
        namespace: '' or '/' for none, else 'a', '/a', '/a/b/' and the like.

    Returns:
        '' for none, else '/a' or '/a/b' (a leading '/' added, a trailing one removed).

    Raises:
        ValueError: not a valid ROS namespace (letters, digits, '_'; no token starting with a
            digit).
    """
    text = namespace.strip()
    if text in ("", "/"):
        return ""
    text = "/" + text.strip("/")
    if not _NAMESPACE.fullmatch(text):
        raise ValueError(f"namespace {namespace!r}: expected '/name' or '/a/b' (letters, digits, "
                         "'_'; no token starting with a digit)")
    return text


def namespaced(topic: str, namespace: str) -> str:
    """The name a topic has in a rig under a namespace.

    Args:
        topic: an absolute name of this module.
        namespace: as :func:`check_namespace` returns it; '' leaves the topic as it is.

    Returns:
        The resolved name ('/rig1/hydro/plant/position').
    """
    return f"{namespace}{topic}" if namespace else topic


def relative(topic: str) -> str:
    """The name a rig node gives its endpoint of a topic.

    Args:
        topic: an absolute name.

    Returns:
        A rig topic without its leading '/' ('hydro/plant/position'), so that the node's namespace
        moves it (``-r __ns:=/rig1``); any other name as given.
    """
    return topic[1:] if topic in RIG_TOPICS else topic


def namespace_arguments(namespace: str) -> list[str]:
    """The ROS arguments (after ``--ros-args``) that start a rig node under a namespace.

    Args:
        namespace: as :func:`check_namespace` returns it.

    Returns:
        ``['-r', '__ns:=<namespace>']``, which moves the node's relative topic names; none for ''.
    """
    return ["-r", f"__ns:={namespace}"] if namespace else []
