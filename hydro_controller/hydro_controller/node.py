"""The controller node 'hydro_controller': one of the paper's four sliding-mode laws, managed.

Its inputs, stamps and QoS: docs/controllers.md; its lifecycle, standby tracking and bumpless
handover: docs/safety.md, "Managed controllers and command arbitration".
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import FluidPressure, JointState

from hydro_controller.compiled import LawStep
from hydro_controller.conditions import check_conditions
from hydro_controller.laws import Controller, make_controller, state_source
from hydro_controller.specs import CONTROLLER_SPECS
from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.arbitration import ACTIVE, INACTIVE
from hydro_msgs_py.qos import REALTIME, qos_for
from hydro_node_common import (
    CONTROLLER_STATE_QOS,
    Counters,
    Diagnostics,
    LiveParameters,
    MatchGate,
    RigNode,
    RunSettings,
    run_node_main,
    run_settings,
    state_announcement,
)
from hydro_plant.limits import MeasurementRanges
from hydro_plant.params import DesignBounds, GainCondition, ParameterError

NODE_NAME = "hydro_controller"
ANNOUNCE_PERIOD_S = 1.0  # the lifecycle state is announced on each transition and this often


@dataclass(frozen=True)
class ControllerSetup(RunSettings):
    controller: Controller
    conditions: list[GainCondition]
    state_source: str


def build_controller(values: Mapping[str, Any]) -> ControllerSetup:
    """Check the parameters through the cores' constructors (ParameterError: one line)."""
    run = run_settings(values)
    source = state_source(values)
    controller = cast(Controller, make_controller(values))
    conditions = check_conditions(controller, DesignBounds.from_params(values),
                                  observer_fed=source == "observer")
    return ControllerSetup.of(run, controller=controller, conditions=conditions,
                              state_source=source)


class ControllerNode(LifecycleNodeMixin, RigNode):
    """Answers each sample with the valve current u_k.

    state_source 'observer': u_k = law.command(z~_k, y_k) from the estimate and the measured
    position (sigma_1 of (45) uses y); 'full_state': u_k = law.command([x1, x2, x3]_k, x3_k) from
    the position (with its velocity) and the pressure difference. Inputs are paired by stamp and
    the command is stamped with the sample it answers; a measurement outside its physical range is
    counted as 'out_of_range' and ignored. The gain conditions are evaluated at start and after a
    live change; a violated one is a warning, never a stop.

    Managed: configure subscribes; inactive it tracks the state, computing its law at every sample
    without publishing; active it publishes. ``lifecycle.start`` says how far it goes on its own.
    Each transition is announced on /hydro/controller/state. On activation it answers the newest
    sample no controller has answered yet and reports the handover on /diagnostics.
    """

    law: Controller

    default_name = NODE_NAME
    estimate_in_process = False
    """True where the observer hands this node its estimates in-process (take_estimate: the
    observer and the controller in one process): no estimate subscription then."""

    __init__ = RigNode.__init__  # not LifecycleNodeMixin's, first in the method order

    def _after_setup(self) -> None:
        """The lifecycle state machine (it needs the node built), then ``lifecycle.start``."""
        LifecycleNodeMixin.__init__(self)
        start = self.params.values["lifecycle.start"]
        if start != "unconfigured":
            self.trigger_configure()
        if start == ACTIVE:
            self.trigger_activate()

    def destroy_node(self) -> None:
        """Also the lifecycle state machine, which holds the node's handle (rclpy 7.1 leaves it,
        and the node's DDS participant with it, alive until the process exits)."""
        machine = getattr(self, "_state_machine", None)
        if machine is not None:
            machine.destroy_when_not_in_use()
        super().destroy_node()

    def _live(self, setup: ControllerSetup, changed: list[str]) -> None:
        self.law = setup.controller
        self.stepper = LawStep(self.law)
        self.conditions = setup.conditions
        self._log_conditions()

    def _setup(self) -> None:
        self.params = LiveParameters(self, CONTROLLER_SPECS, build_controller, self._live,
                                     (ParameterError,))
        setup = self.params.built
        self.law = setup.controller
        self.stepper = LawStep(self.law)  # law.command, compiled (hydro_controller.compiled)
        self.conditions = setup.conditions
        self.state_source = setup.state_source
        self.te, self.samples, self.timing = setup.te, setup.samples, setup.timing
        self.te_ns = convert.period_ns(self.te)
        self.sender = self.get_fully_qualified_name()
        self.lifecycle_state = "unconfigured"
        self.answered = -1  # the last sample this node commanded (published)
        self.tracked: dict[int, float] = {}  # standby: the last two samples' own commands
        self.tracked_k = -1  # the last sample computed (published or tracked)
        self.seen_k, self.seen_u = -1, 0.0  # standby: the newest command of another controller
        self.handover: dict[str, Any] = {}
        self._handover_pending = False
        self.counters = Counters(self, ("guards", "stale_messages", "bad_messages",
                                        "nonfinite_commands", "handovers", "out_of_range"))
        self.ranges = MeasurementRanges.of(self.law.servo)
        # Inputs waiting for their partner, by sample: observer mode (z~_k, y_k), full-state
        # mode ((x3_k, x2_k), x1_k).
        self.first: dict[int, Any] = {}
        self.second: dict[int, Any] = {}
        self.pub_command: Any = None
        self.gate: MatchGate | None = None
        self._inputs: list[Any] = []
        self._watch: Any = None
        self.pub_state = self.create_publisher(DiagnosticStatus, topics.CONTROLLER_STATE,
                                               CONTROLLER_STATE_QOS)
        self.diagnostics = Diagnostics(self, self._report)
        # the state again every second: a late joiner's transient-local delivery can take a
        # while on a busy machine, and the plant must not refuse an active controller for long
        self.create_timer(ANNOUNCE_PERIOD_S, self._reannounce,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"{self.params.values['variant']} on {self.state_source} feedback")
        self._log_conditions()

    # --- lifecycle -------------------------------------------------------------------------

    @property
    def active(self) -> bool:
        """Whether this node drives the valve (its last announced state is 'active')."""
        return self.lifecycle_state == ACTIVE

    def _reannounce(self) -> None:
        if self.lifecycle_state != "unconfigured":
            self.pub_state.publish(state_announcement(self, self.lifecycle_state, self.answered))

    def _announce(self, state: str) -> None:
        self.lifecycle_state = state
        self.pub_state.publish(state_announcement(self, state, self.answered))
        self.diagnostics.publish()

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Subscribe to the inputs and create the (lifecycle) command publisher."""
        t = self.timing
        # relative, as RigNode makes every other endpoint (rclpy's lifecycle publisher goes
        # around the node's create_publisher)
        self.pub_command = self.create_lifecycle_publisher(
            JointState, topics.relative(topics.COMMAND), qos_for(topics.COMMAND, t))
        # raw: the CDR bytes are read directly (hydro_msgs_py.cdr), anything unusual goes
        # through deserialize_message and the contract's readers
        self._inputs = [self.create_subscription(
            JointState, topics.POSITION, self._on_position_cdr, qos_for(topics.POSITION, t),
            raw=True)]
        if self.state_source == "observer" and not self.estimate_in_process:
            self._inputs.append(self.create_subscription(
                JointState, topics.ESTIMATE, self._on_estimate_cdr, qos_for(topics.ESTIMATE, t),
                raw=True))
        else:
            self._inputs.append(self.create_subscription(
                FluidPressure, topics.PRESSURE_DIFFERENCE, self._on_pressure,
                qos_for(topics.PRESSURE_DIFFERENCE, t)))
        self.gate = MatchGate(
            self, [(self.pub_command, self.params.values["expected_subscribers.command"])])
        self._watch_commands(True)
        self._announce(INACTIVE)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Publish from now on; answer the newest tracked sample nobody answered (handover)."""
        result = super().on_activate(state)  # enables the lifecycle publisher
        self._watch_commands(False)
        self._announce(ACTIVE)
        self._handover_pending = True
        k = self.tracked_k
        if k > max(self.seen_k, self.answered) and k in self.tracked:
            self._publish(k, self.tracked[k])
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_deactivate(state)  # disables the lifecycle publisher
        self._watch_commands(True)
        self._announce(INACTIVE)
        return result

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self._announce("unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self._announce("finalized")
        return TransitionCallbackReturn.SUCCESS

    def _release(self) -> None:
        self._watch_commands(False)
        for sub in self._inputs:
            self.destroy_subscription(sub)
        self._inputs = []
        if self.pub_command is not None:
            self.destroy_lifecycle_publisher(self.pub_command)
            self.pub_command = None
        self.first.clear()
        self.second.clear()

    def _watch_commands(self, on: bool) -> None:
        """Standby: subscribe to the command topic (the active controller's commands tell which
        samples are answered, and the current a handover starts from)."""
        if on and self._watch is None:
            self._watch = self.create_subscription(
                JointState, topics.COMMAND, self._on_other_command, qos_for(topics.COMMAND,
                                                                             self.timing),
                raw=True)
        elif not on and self._watch is not None:
            self.destroy_subscription(self._watch)
            self._watch = None

    def _on_other_command(self, data: bytes) -> None:
        got = cdr.read_command(data, self.te_ns)
        if got is not None and got[0] != self.sender and got[1] >= self.seen_k:
            self.seen_k, self.seen_u = got[1], got[2]

    def _record_handover(self, k: int, u: float) -> None:
        """The handover figures (docs/safety.md) at the first command after activation."""
        self._handover_pending = False
        if self.seen_k < 0:  # nobody commanded before: a start, not a handover
            return
        own_before = self.tracked.get(k - 1, math.nan)
        self.handover = {"handover_sample": k, "handover_previous_sample": self.seen_k,
                         "handover_previous_command": self.seen_u, "handover_command": u,
                         "handover_jump": u - self.seen_u, "handover_law_step": u - own_before}
        self.counters.add("handovers")
        self.get_logger().info(
            f"handover at sample {k}: the previous controller's current (sample {self.seen_k}) "
            f"{self.seen_u:.6g} A, this law's {u:.6g} A: jump {u - self.seen_u:.3g} A, this "
            f"law's own step {u - own_before:.3g} A")

    def _log_conditions(self) -> None:
        logger = self.get_logger()
        for c in self.conditions:
            # one call site per severity: rclpy refuses a severity change at one call site
            if c.holds:
                logger.info(f"gain condition {c.describe()}")
            else:
                logger.warning(f"gain condition {c.describe()}")

    def _report(self) -> dict[str, Any]:
        return {"sample": self.answered + 1, "samples": self.samples,
                "variant": self.params.values["variant"], "lifecycle": self.lifecycle_state,
                **self.handover,
                "violated_conditions": sum(not c.holds for c in self.conditions),
                **self.counters.counts}

    # --- inputs ----------------------------------------------------------------------------

    def _keep(self, k: int, kind: str) -> bool:
        if not self._in_range(k, self._past(k)):
            return False
        if k <= self.tracked_k:
            self.counters.add("stale_messages", warn=f"ignoring a {kind} for sample {k}, "
                              f"already answered up to {self.tracked_k}")
            return False
        return True

    def _on_position_cdr(self, data: bytes) -> None:
        got = cdr.read_position(data, self.te_ns)
        if got is None:
            self._on_position(deserialize_message(data, JointState))
        else:
            self._position(*got)

    def take_estimate(self, data: bytes) -> None:
        """An estimate's CDR bytes, handed over in-process as the observer publishes them
        (RigNode.taps), as a subscription would deliver them; ignored by a controller on
        full-state feedback, which subscribes to no estimate (fig5: the observer beside the
        loop), as its pressure takes the estimate's place among its inputs."""
        if self.state_source == "observer":
            self._on_estimate_cdr(data)

    def _on_estimate_cdr(self, data: bytes) -> None:
        got = cdr.read_estimate(data, self.te_ns)
        if got is None:
            self._on_estimate(deserialize_message(data, JointState))
        elif self._keep(got[0], "estimate"):
            self.first[got[0]] = got[1]
            self._answer(got[0])

    def _on_position(self, msg: JointState) -> None:
        try:
            k, x3, x2 = convert.read_position(msg, self.te_ns)
        except convert.MessageError as exc:
            self.counters.add("bad_messages", warn=f"ignoring a bad position message: {exc}")
            return
        self._position(k, x3, x2)

    def _past(self, k: int) -> str | None:
        """Why sample k cannot be one of this run's (a stamp past its end), or None."""
        return f"sample {k} is past the run's {self.samples} samples" if k >= self.samples \
            else None

    def _in_range(self, k: int, wrong: str | None) -> bool:
        """Count a measurement outside its physical range (hydro_plant.limits)."""
        if wrong is None:
            return True
        self.counters.add("out_of_range", warn=f"ignoring a measurement for sample {k}: {wrong}",
                          error=True)
        return False

    def _position(self, k: int, x3: float, x2: float | None) -> None:
        if not self._in_range(k, self._past(k) or self.ranges.position_error(x3)):
            return
        if self.state_source == "full_state" and x2 is None:
            self.counters.add("bad_messages", warn="full_state feedback needs the velocity on "
                              f"{topics.POSITION} (plant parameter ideal_state_sensor: true)",
                              error=True)
            return
        if self._keep(k, "position"):
            self.second[k] = x3 if self.state_source == "observer" else (x3, x2)
            self._answer(k)

    def _on_estimate(self, msg: JointState) -> None:
        try:
            k, zhat = convert.read_estimate(msg, self.te_ns)
        except convert.MessageError as exc:
            self.counters.add("bad_messages", warn=f"ignoring a bad estimate message: {exc}")
            return
        if self._keep(k, "estimate"):
            z1, z2, z3 = (float(v) for v in zhat)
            self.first[k] = (z1, z2, z3)
            self._answer(k)

    def _on_pressure(self, msg: FluidPressure) -> None:
        try:
            k, x1 = convert.read_pressure(msg, self.te_ns)
        except convert.MessageError as exc:
            self.counters.add("bad_messages", warn=f"ignoring a bad pressure message: {exc}")
            return
        if self._in_range(k, self._past(k) or self.ranges.pressure_error(x1)) \
                and self._keep(k, "pressure"):
            self.first[k] = x1
            self._answer(k)

    # --- the command -----------------------------------------------------------------------

    def _answer(self, k: int) -> None:
        if k not in self.first or k not in self.second:
            return
        first, second = self.first.pop(k), self.second.pop(k)
        if self.state_source == "observer":
            (x1, x2, x3), y = first, second
        else:
            x3, x2 = second
            x1, y = float(first), x3
        u, guards = self.stepper.command(x1, x2, x3, y)
        if guards:
            self.counters.add("guards", guards, warn="the law's valve-inversion guard acted")
        if not math.isfinite(u):
            self.counters.add("nonfinite_commands", warn=f"the law gave u = {u} at sample {k} "
                              "(the plant rejects it and holds its last command)", error=True)
        self.tracked[k] = u
        self.tracked.pop(k - 2, None)
        self.tracked_k = max(self.tracked_k, k)
        if self.active:
            self._publish(k, u)
        if self.timing == REALTIME:
            for buffer in (self.first, self.second):
                for j in [j for j in buffer if j < k]:
                    del buffer[j]
        if k + 1 == self.samples:
            self.diagnostics.message = f"finished: {self.samples} samples"
            self.diagnostics.publish(final=True)

    def _publish(self, k: int, u: float) -> None:
        assert self.gate is not None
        self.gate.publish(self.pub_command, cdr.command_cdr(k, self.te_ns, u, self.sender))
        self.answered = max(self.answered, k)
        if self._handover_pending:
            self._record_handover(k, u)


def main(args: Sequence[str] | None = None) -> int:
    """``hydro_controller_node [--ros-args --params-file CONFIG -p name:=value ...]``."""
    return run_node_main(NODE_NAME, ControllerNode, args, (ParameterError,))


if __name__ == "__main__":
    sys.exit(main())
