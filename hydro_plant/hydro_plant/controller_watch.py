"""The plant's watch on its controllers' lifecycle: changes from outside the rig
(hydro_plant.audit), and in lockstep the sample re-offered to a controller activated while it
waits and the run failed when none is active (hydro_plant.watchdog.LockstepSupervision);
docs/safety.md, "Managed controllers and command arbitration"."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Final

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from hydro_msgs_py import topics
from hydro_node_common import CONTROLLER_STATE_QOS, Arbitration, Counters
from hydro_plant.audit import GRACE_S, Transition, TransitionAudit
from hydro_plant.watchdog import LockstepSupervision, Safety

SUPERVISE_PERIOD_S: Final = 0.02  # lockstep: how often a waiting sample is looked at
AUDIT_PERIOD_S: Final = 0.25  # how often the transitions out of 'active' are judged


class ControllerWatch:
    """Follows the confirmed active controllers for the plant node ``node``.

    ``sample()``: the sample published last; ``waiting()``: the lockstep sample waiting for
    its command (None: none); ``republish()``: its measurement again; ``abort(text)``: end the
    run as failed; ``changed()``: the guard's level to update.
    """

    def __init__(self, node: Node, counters: Counters, arbitration: Arbitration,
                 safety: Safety, sample: Callable[[], int],
                 waiting: Callable[[], int | None], republish: Callable[[], None],
                 abort: Callable[[str], None], changed: Callable[[], None]) -> None:
        self.node, self.counters, self.arbitration = node, counters, arbitration
        self.safety, self.sample, self.waiting = safety, sample, waiting
        self.republish, self.abort, self.changed = republish, abort, changed
        self.audit = TransitionAudit()
        self.supervision = LockstepSupervision(safety.no_controller_timeout)
        self.active: tuple[str, ...] = ()
        self._timer: Any = None
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        node.create_subscription(DiagnosticStatus, topics.CONTROLLER_REQUESTS, self._requested,
                                 CONTROLLER_STATE_QOS)
        node.create_timer(AUDIT_PERIOD_S, self.settle, clock=steady)

    def _requested(self, msg: DiagnosticStatus) -> None:
        self.audit.requested(str(msg.name), time.monotonic())

    def confirmed(self, running: bool) -> None:
        """The arbitration confirmed a state (``running``: the run has not ended)."""
        active = self.arbitration.arbiter.active()
        if active == self.active:
            return
        now = time.monotonic()
        known = self.arbitration.arbiter.controllers
        for name in sorted(set(self.active) - set(active)):
            if name in known and running:  # still in the graph: a transition, not a kill
                self.audit.left_active(Transition(name, known[name].state, self.sample()), now)
        activated = bool(set(active) - set(self.active))
        self.active = active
        self.supervision.active(now, bool(active), activated, self.waiting())

    def settle(self, final: bool = False) -> None:
        """Judge the transitions out of 'active' whose grace is over (``final``: all of them,
        for the run's last report)."""
        for t in self.audit.settle(time.monotonic() + (GRACE_S if final else 0.0)):
            self.counters.add("foreign_transitions", warn=f"{t.node} left 'active' for "
                              f"'{t.state}' at sample {t.sample} on a lifecycle request from "
                              "outside the rig (not hydro switch or the runner; any node on "
                              f"the domain can call {t.node}/change_state)", error=True)
            self.changed()

    def start_lockstep(self) -> None:
        """The lockstep run starts: watch the waiting samples."""
        self.supervision.active(time.monotonic(), bool(self.active), False, None)
        self._timer = self.node.create_timer(SUPERVISE_PERIOD_S, self._tick,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))

    def stop(self) -> None:
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None

    def _tick(self) -> None:
        waiting = self.waiting()
        again, alone = self.supervision.due(time.monotonic(), waiting)
        if again is not None:
            self.counters.add("reoffered_samples")
            self.node.get_logger().info(f"sample {again} published again for the controller "
                                        f"activated while it waited ({', '.join(self.active)})")
            self.republish()
        if alone and self.safety.lockstep_waits and waiting is not None:
            self.abort(f"no active controller for {alone:.1f} s while sample {waiting} waits "
                       f"for its command: {self.arbitration.no_controller()}")


__all__ = ["ControllerWatch"]
