"""hydro-rig node runtime: what the plant, observer and controller nodes share.

It sits between the contract (hydro_msgs_py) and the node packages, which never build on each
other's nodes (docs/design.md, "The layers"). The names the nodes use are importable from here.
"""

from hydro_node_common.arbitration import (
    ARBITRATION_GRACE_S,
    CONTROLLER_STATE_QOS,
    Arbitration,
    state_announcement,
)
from hydro_node_common.counters import Counters
from hydro_node_common.diagnostics import (
    DIAGNOSTICS,
    DIAGNOSTICS_QOS,
    FINAL_KEY,
    Diagnostics,
    status_values,
)
from hydro_node_common.graph_names import endpoint_nodes
from hydro_node_common.lifecycle_check import split_name
from hydro_node_common.live_parameters import LiveParameters
from hydro_node_common.main import run_node_main
from hydro_node_common.overrides import (
    ROS_OWN_PARAMETERS,
    check_overrides,
    rig_specs,
    ros_args_params_files,
    unknown_parameter,
)
from hydro_node_common.rig_node import RigNode
from hydro_node_common.run_parameters import (
    RunSettings,
    common_specs,
    expected_subscribers_spec,
    run_settings,
)
from hydro_node_common.specs import (
    FINITE,
    NONNEGATIVE,
    POSITIVE,
    TYPE_WORDS,
    Spec,
    declare,
    plain,
    resolved_parameters,
)
from hydro_node_common.start_gate import MatchGate
from hydro_node_common.stop import PARENT_PID_ENV, StopRequest

__all__ = [
    "ARBITRATION_GRACE_S", "CONTROLLER_STATE_QOS", "DIAGNOSTICS", "DIAGNOSTICS_QOS",
    "FINAL_KEY", "FINITE", "NONNEGATIVE", "PARENT_PID_ENV", "POSITIVE", "ROS_OWN_PARAMETERS",
    "TYPE_WORDS", "Arbitration", "Counters", "Diagnostics", "LiveParameters", "MatchGate",
    "RigNode", "RunSettings", "Spec", "StopRequest", "check_overrides", "common_specs",
    "declare", "endpoint_nodes", "expected_subscribers_spec", "plain", "resolved_parameters",
    "rig_specs", "ros_args_params_files", "run_node_main", "run_settings", "split_name",
    "state_announcement", "status_values", "unknown_parameter",
]
