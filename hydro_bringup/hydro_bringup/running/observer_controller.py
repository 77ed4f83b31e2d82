"""The observer and the controller in one OS process, spun by one executor (the graph runner's
``processes="paired"`` layout: :class:`PairedController`); docs/design.md, "Decisions" (12).

``python -m hydro_bringup.running.observer_controller --ros-args --params-file CONFIG ...``
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from hydro_controller.node import NODE_NAME as CONTROLLER
from hydro_controller.node import ControllerNode
from hydro_msgs_py import topics
from hydro_msgs_py.parameters import ParameterError
from hydro_node_common.main import run_nodes_main
from hydro_observer.node import NODE_NAME as OBSERVER
from hydro_observer.node import ObserverNode


class PairedController(ControllerNode):
    """The controller of the pair: its estimates come from the observer's tap
    (ControllerNode.take_estimate, called as the estimate is published), with no DDS delivery;
    it does not subscribe to the estimate, which the observer still publishes for the recorder
    (running.processes lowers the observer's expected subscribers)."""

    estimate_in_process = True


def main(args: Sequence[str] | None = None) -> int:
    """Exit 0 when stopped, 2 for a bad parameter of either node (one line naming it)."""
    built: list[ObserverNode] = []

    def observer() -> ObserverNode:
        built.append(ObserverNode())
        return built[0]

    def controller() -> ControllerNode:
        node: ControllerNode = PairedController()
        built[0].taps[topics.ESTIMATE] = node.take_estimate
        return node

    return run_nodes_main([(OBSERVER, observer), (CONTROLLER, controller)], args,
                          (ParameterError,))


if __name__ == "__main__":
    sys.exit(main())
