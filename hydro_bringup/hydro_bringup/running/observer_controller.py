"""The observer and the controller in one OS process, spun by one executor (the graph runner's
``processes="paired"`` layout; docs/design.md, "Observer and controller in one process").

``python -m hydro_bringup.running.observer_controller --ros-args --params-file CONFIG ...``:
the same nodes, names, parameters, topics and exit codes as ``hydro_observer.node`` and
``hydro_controller.node`` started apart, but the estimate goes from the observer to the
controller inside one process, so a sample crosses between processes twice (measurement out of
the plant's, command back) instead of four times.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from hydro_controller.node import NODE_NAME as CONTROLLER
from hydro_controller.node import ControllerNode
from hydro_msgs_py.parameters import ParameterError
from hydro_node_common.main import run_nodes_main
from hydro_observer.node import NODE_NAME as OBSERVER
from hydro_observer.node import ObserverNode


def main(args: Sequence[str] | None = None) -> int:
    """Exit 0 when stopped, 2 for a bad parameter of either node (one line naming it)."""
    return run_nodes_main([(OBSERVER, ObserverNode), (CONTROLLER, ControllerNode)], args,
                          (ParameterError,))


if __name__ == "__main__":
    sys.exit(main())
