"""Topic names, message types, joint names and frame ids of the hydro-rig graph.

The single source of these strings: nodes, the recorder and the bag tools import them from
here and never spell a topic name themselves. Every header.stamp is the sample time
t_k = k*Te (sim time); units are SI. The content of each topic (docs/interfaces.md):

- /hydro/plant/position, sensor_msgs/JointState: name ['rod'], position [x3 m]; velocity
  [x2 m/s] only with ideal_state_sensor.
- /hydro/plant/pressure_difference, sensor_msgs/FluidPressure: fluid_pressure = x1 [Pa].
- /hydro/plant/truth, sensor_msgs/JointState: name ['rod'], position [x3], velocity [x2],
  effort [S*x1 N].
- /hydro/observer/estimate, sensor_msgs/JointState: name ['rod', 'pressure_difference'],
  position [z3 m, z1 Pa], velocity [z2 m/s, 0.0].
- /hydro/controller/command, sensor_msgs/JointState: name ['servo_valve'], effort [u A];
  header.frame_id is the fully qualified name of the controller node that sent it.
- /hydro/controller/state, diagnostic_msgs/DiagnosticStatus (transient local): each managed
  controller's lifecycle state, announced on every transition (hydro_msgs_py.arbitration).
- /clock, rosgraph_msgs/Clock: lockstep only.

x1 travels in Pa (never as S*x1) on the control path, so that the ROS graph is bit-identical
to the direct engine.

Namespaced rigs: the names here are those of a rig started without a namespace. A rig started
under a namespace ('/rig1': ``hydro run --namespace /rig1``) has every name of RIG_TOPICS under
it, /clock and /diagnostics included ('/rig1/hydro/plant/position', '/rig1/clock',
'/rig1/diagnostics'), so that rigs side by side on one machine neither share a clock nor read
each other's reports. The rig's nodes name their topics relative (:func:`relative`: the
names here without the leading '/'), so the node namespace alone moves them, as in any ROS
package: ``--ros-args -r __ns:=/rig1`` (:func:`namespace_arguments`), ``ros2 launch``'s
namespace. The names here are what a rig without a namespace, and a bag, show.
/parameter_events stays global (rcl's), and a recorder keeps only its own rig's events.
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
    """``namespace`` in the form used here: '' for none ('' or '/'), else '/a' or '/a/b' (a
    leading '/' added, a trailing one removed). Raises ValueError for anything else."""
    text = namespace.strip()
    if text in ("", "/"):
        return ""
    text = "/" + text.strip("/")
    if not _NAMESPACE.fullmatch(text):
        raise ValueError(f"namespace {namespace!r}: expected '/name' or '/a/b' (letters, digits, "
                         "'_'; no token starting with a digit)")
    return text


def namespaced(topic: str, namespace: str) -> str:
    """The name that ``topic`` (an absolute name above) has in the rig under ``namespace``
    (checked by :func:`check_namespace`; '' leaves it as it is)."""
    return f"{namespace}{topic}" if namespace else topic


def relative(topic: str) -> str:
    """The name a rig node gives its endpoint of ``topic``: relative for a rig topic
    ('hydro/plant/position'), so that the node's namespace moves it (``-r __ns:=/rig1``: to
    /rig1/hydro/plant/position); any other name as given."""
    return topic[1:] if topic in RIG_TOPICS else topic


def namespace_arguments(namespace: str) -> list[str]:
    """ROS arguments (after ``--ros-args``) that start a rig node under ``namespace``: its
    namespace, which moves its relative topic names (:func:`relative`); none for ''."""
    return ["-r", f"__ns:={namespace}"] if namespace else []
