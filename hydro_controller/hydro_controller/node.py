"""The controller node 'hydro_controller': one of the paper's four sliding-mode laws.

state_source 'observer': u_k = law.command(z~_k, y_k) from /hydro/observer/estimate and the
measured position y_k (sigma_1 of (45) uses y). state_source 'full_state': u_k =
law.command([x1, x2, x3]_k, x3_k) from the position topic (with its velocity, i.e. the plant's
ideal_state_sensor) and /hydro/plant/pressure_difference. Inputs are paired by stamp; the
command is stamped with the sample k it answers. The node never subscribes to
/hydro/plant/truth.

At start-up (and after a live change of variant, gains or bounds) the paper's gain conditions
are evaluated for the configured design bounds: each VIOLATED one is logged as a warning with
its margin, each holding one at info. A violated condition never stops the node.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any, cast

import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import FluidPressure, JointState

from hydro_controller.conditions import check_conditions
from hydro_controller.laws import (
    DEFAULT_TANH_SLOPES,
    GAIN_NAMES,
    STATE_SOURCES,
    VARIANTS,
    Controller,
    LinearSMC,
    NestedSMC,
    SecondOrderSMC,
    make_controller,
    state_source,
)
from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.node_params import (
    NONNEGATIVE,
    POSITIVE,
    Counters,
    Diagnostics,
    LiveParameters,
    MatchGate,
    RigNode,
    Spec,
    run_node_main,
)
from hydro_msgs_py.qos import REALTIME, qos_for
from hydro_plant.node import common_specs, expected_subscribers_spec, run_settings
from hydro_plant.params import (
    DesignBounds,
    GainCondition,
    ParameterError,
)

NODE_NAME = "hydro_controller"
_LAW_CLASSES = {"linear_smc": LinearSMC, "second_order_smc": SecondOrderSMC,
                "nested_smc": NestedSMC, "nested_smc_tanh": NestedSMC}


def gain_defaults(variant: str) -> dict[str, float]:
    """The law's default gains under their parameter names (what make_controller falls back to)."""
    defaults = {f.name: f.default for f in fields(_LAW_CLASSES[variant])}
    defaults["lambda"] = defaults.get("lam")
    if variant == "nested_smc_tanh":
        defaults.update(DEFAULT_TANH_SLOPES)
    return {g: float(cast(float, defaults[g])) for g in GAIN_NAMES[variant]}


def controller_specs() -> list[Spec]:
    """The controller's parameters: common, reference, law, every variant's gains, bounds."""
    specs = [
        *common_specs(),
        Spec("x3_ref", 0.2, "position reference x3ref [m] (may change live: a new step)",
             "a finite number"),
        Spec("variant", "nested_smc", "the control law (may change live)", choices=VARIANTS),
        Spec("state_source", "observer", "observer: feed back z~ of /hydro/observer/estimate; "
             "full_state: the measured [x1, x2, x3] (needs the plant's ideal_state_sensor)",
             read_only=True, choices=STATE_SOURCES),
    ]
    for variant in VARIANTS:
        for gain, default in gain_defaults(variant).items():
            specs.append(Spec(f"{variant}.{gain}", default, f"gain {gain} of {variant}",
                              POSITIVE, low=0.0))
    for f in fields(DesignBounds):
        specs.append(Spec(f"bounds.{f.name}", float(cast(float, f.default)),
                          f"design bound {f.name} the gain conditions are checked for",
                          NONNEGATIVE, low=0.0))
    specs.append(expected_subscribers_spec("command", 2))  # the plant and the observer
    return specs


@dataclass(frozen=True)
class ControllerSetup:
    controller: Controller
    conditions: list[GainCondition]
    state_source: str
    te: float
    samples: int
    timing: str


def build_controller(values: Mapping[str, Any]) -> ControllerSetup:
    """Check the parameters through the cores' constructors (ParameterError: one line)."""
    te, samples, timing = run_settings(values)
    source = state_source(values)
    controller = cast(Controller, make_controller(values))
    conditions = check_conditions(controller, DesignBounds.from_params(values))
    return ControllerSetup(controller, conditions, source, te, samples, timing)


class ControllerNode(RigNode):
    """Answers each sample with the valve current u_k (see the module docstring)."""

    law: Controller

    default_name = NODE_NAME

    def _live(self, setup: ControllerSetup, changed: list[str]) -> None:
        self.law = setup.controller
        self.conditions = setup.conditions
        self._log_conditions()

    def _setup(self) -> None:
        self.params = LiveParameters(self, controller_specs(), build_controller, self._live,
                                     (ParameterError,))
        setup = self.params.built
        self.law = setup.controller
        self.conditions = setup.conditions
        self.state_source = setup.state_source
        self.te, self.samples, self.timing = setup.te, setup.samples, setup.timing
        self.te_ns = convert.period_ns(self.te)
        self.answered = -1  # the last sample answered
        self.counters = Counters(self, ("guards", "stale_messages", "bad_messages",
                                        "nonfinite_commands"))
        # Inputs waiting for their partner, by sample: observer mode (z~_k, y_k), full-state
        # mode ((x3_k, x2_k), x1_k).
        self.first: dict[int, Any] = {}
        self.second: dict[int, Any] = {}
        t = self.timing
        self.pub_command = self.create_publisher(JointState, topics.COMMAND,
                                                 qos_for(topics.COMMAND, t))
        # raw: the CDR bytes are read directly (hydro_msgs_py.cdr), anything unusual goes
        # through deserialize_message and the contract's readers
        self.create_subscription(JointState, topics.POSITION, self._on_position_cdr,
                                 qos_for(topics.POSITION, t), raw=True)
        if self.state_source == "observer":
            self.create_subscription(JointState, topics.ESTIMATE, self._on_estimate_cdr,
                                     qos_for(topics.ESTIMATE, t), raw=True)
        else:
            self.create_subscription(FluidPressure, topics.PRESSURE_DIFFERENCE,
                                     self._on_pressure, qos_for(topics.PRESSURE_DIFFERENCE, t))
        self.diagnostics = Diagnostics(self, self._report)
        self.gate = MatchGate(
            self, [(self.pub_command, self.params.values["expected_subscribers.command"])])
        self.get_logger().info(f"{self.params.values['variant']} on {self.state_source} feedback")
        self._log_conditions()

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
                "variant": self.params.values["variant"],
                "violated_conditions": sum(not c.holds for c in self.conditions),
                **self.counters.counts}

    # --- inputs ----------------------------------------------------------------------------

    def _keep(self, k: int, kind: str) -> bool:
        if k <= self.answered:
            self.counters.add("stale_messages", warn=f"ignoring a {kind} for sample {k}, "
                              f"already answered up to {self.answered}")
            return False
        return True

    def _on_position_cdr(self, data: bytes) -> None:
        got = cdr.read_position(data, self.te_ns)
        if got is None:
            self._on_position(deserialize_message(data, JointState))
        else:
            self._position(*got)

    def _on_estimate_cdr(self, data: bytes) -> None:
        got = cdr.read_estimate(data, self.te_ns)
        if got is None:
            self._on_estimate(deserialize_message(data, JointState))
        elif self._keep(got[0], "estimate"):
            self.first[got[0]] = np.array(got[1], dtype=np.float64)
            self._answer(got[0])

    def _on_position(self, msg: JointState) -> None:
        try:
            k, x3, x2 = convert.read_position(msg, self.te_ns)
        except convert.MessageError as exc:
            self.counters.add("bad_messages", warn=f"ignoring a bad position message: {exc}")
            return
        self._position(k, x3, x2)

    def _position(self, k: int, x3: float, x2: float | None) -> None:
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
            self.first[k] = zhat
            self._answer(k)

    def _on_pressure(self, msg: FluidPressure) -> None:
        try:
            k, x1 = convert.read_pressure(msg, self.te_ns)
        except convert.MessageError as exc:
            self.counters.add("bad_messages", warn=f"ignoring a bad pressure message: {exc}")
            return
        if self._keep(k, "pressure"):
            self.first[k] = x1
            self._answer(k)

    # --- the command -----------------------------------------------------------------------

    def _answer(self, k: int) -> None:
        if k not in self.first or k not in self.second:
            return
        first, second = self.first.pop(k), self.second.pop(k)
        if self.state_source == "observer":
            xhat, y = first, second
        else:
            x3, x2 = second
            xhat, y = np.array([first, x2, x3], dtype=np.float64), x3
        u, guarded = self.law.command(xhat, y)
        self.counters.add("guards", int(np.sum(guarded)),
                          warn="the law's valve-inversion guard acted")
        u = float(u)
        if not np.isfinite(u):
            self.counters.add("nonfinite_commands", warn=f"the law gave u = {u} at sample {k} "
                              "(the plant rejects it and holds its last command)", error=True)
        self.gate.publish(self.pub_command, cdr.command_cdr(k, self.te_ns, u))
        self.answered = max(self.answered, k)
        if self.timing == REALTIME:
            for buffer in (self.first, self.second):
                for j in [j for j in buffer if j < k]:
                    del buffer[j]
        if k + 1 == self.samples:
            self.diagnostics.message = f"finished: {self.samples} samples"
            self.diagnostics.publish(final=True)


def main(args: Sequence[str] | None = None) -> int:
    """``hydro_controller_node [--ros-args --params-file CONFIG -p name:=value ...]``."""
    return run_node_main(NODE_NAME, ControllerNode, args, (ParameterError,))


if __name__ == "__main__":
    sys.exit(main())
