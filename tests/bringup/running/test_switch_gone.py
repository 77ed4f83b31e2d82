"""`hydro switch` when the rig leaves under it: one true line (the controllers are gone), not
a timeout of services that can no longer answer. The departures are told apart from a
discovery that lags (a name not seen yet is not gone)."""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hydro_bringup.cli_support import EXIT_FAILED
from hydro_bringup.running.switch import Departures
from hydro_msgs_py import topics
from hydro_msgs_py.qos import LOCKSTEP, qos_for
from hydro_node_common import CONTROLLER_STATE_QOS

A, B = "/hydro_controller", "/hydro_controller_b"


def test_departures_are_names_seen_once_and_absent_now() -> None:
    departures = Departures([A], B)
    assert departures.update([]) == ()  # not discovered yet: not gone
    assert departures.update([A]) == ()
    assert not departures.hopeless(())
    assert departures.update([B]) == (A,)  # A left, B seen: the switch may still end
    assert not departures.hopeless((A,))
    assert departures.line((A,)) == f"{A} left the ROS graph before answering"
    left = departures.update(["/hydro_plant"])
    assert left == (A, B) and departures.hopeless(left)
    assert departures.line(left) == (f"the controllers are gone: {A}, {B} left the ROS graph "
                                     "before answering (the run has ended?)")
    target_only = Departures([A], B)
    target_only.update([A, B])
    assert target_only.hopeless(target_only.update([A]))  # the target left: no switch


def test_a_switch_whose_controller_leaves_says_it_is_gone(own_domain_context: Any) -> None:
    """A managed-looking controller that leaves the graph while the switch is under way, as a
    run that ends during it: `hydro switch` says it is gone, in one line, and fails. The node
    is never spun, so its services are in the graph but never answer."""
    node = Node(B.lstrip("/"), context=own_domain_context)
    node.create_publisher(JointState, topics.COMMAND, qos_for(topics.COMMAND, LOCKSTEP))
    node.create_service(GetState, f"{B}/get_state", lambda _q, r: r)
    node.create_service(ChangeState, f"{B}/change_state", lambda _q, r: r)
    node.create_subscription(DiagnosticStatus, topics.CONTROLLER_REQUESTS, lambda _m: None,
                             CONTROLLER_STATE_QOS)  # a plant hears the requests: no wait
    switch = subprocess.Popen(
        [sys.executable, "-m", "hydro_bringup.cli", "switch", "--to", B.lstrip("/"),
         "--timeout", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        while switch.poll() is None and not any(
                i.node_name == "hydro_switch"
                for i in node.get_publishers_info_by_topic(topics.CONTROLLER_REQUESTS)):
            time.sleep(0.05)  # the switch has found the controller and begun
        time.sleep(0.5)  # it asks the state meanwhile (or waits for the services: alike)
        node.destroy_node()
        _, stderr = switch.communicate(timeout=120)
    finally:
        if switch.poll() is None:
            switch.kill()
    assert switch.returncode == EXIT_FAILED, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        f"hydro switch: the controllers are gone: {B} left the ROS graph before answering"), lines
