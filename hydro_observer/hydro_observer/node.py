"""The observer node 'hydro_observer': the sliding-mode observer (37)-(40) on the graph.

At sample k it advances with u_{k-1}, y_{k-1} and publishes z~_k for y_k, as the direct engine
does (docs/interfaces.md, "Time"); commands are arbitrated as the plant arbitrates them
(docs/safety.md).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.qos import LOCKSTEP, qos_for
from hydro_node_common import (
    Arbitration,
    Counters,
    Diagnostics,
    LiveParameters,
    MatchGate,
    RigNode,
    RunSettings,
    run_node_main,
    run_settings,
)
from hydro_observer.compiled import ObserverStep
from hydro_observer.smo import SlidingModeObserver, observer_from_params
from hydro_observer.specs import OBSERVER_SPECS
from hydro_plant.limits import RATED_CURRENT, MeasurementRanges, rated
from hydro_plant.model import initial_state
from hydro_plant.params import Array, ParameterError

NODE_NAME = "hydro_observer"


@dataclass(frozen=True)
class ObserverSetup(RunSettings):
    observer: SlidingModeObserver
    z0: Array


def build_observer(values: Mapping[str, Any]) -> ObserverSetup:
    """Check the parameters through the cores' constructors (ParameterError: one line)."""
    return ObserverSetup.of(run_settings(values), observer=observer_from_params(values),
                            z0=initial_state(values))


class ObserverNode(RigNode):
    """Estimates [z~1, z~2, z3] from the measured position and the commanded current.

    state_k = advance(state_{k-1}, u_{k-1}, y_{k-1}, Te), z~_k = estimate(state_k, y_k). Messages
    of the two topics may arrive in any order: they are buffered by stamp. Lockstep waits for
    u_{k-1}; realtime uses the latest command (zero-order hold). A sample without a measurement is
    stepped over on the held y and u, as the engine does. A non-finite command is counted and the
    last good one held; a position outside the stroke is counted as 'out_of_range' and ignored; a
    command beyond the rated current advances the observer with the rated current; a non-finite
    estimate ends the run with an error. Of two admitted commands for one sample the first is kept.
    """

    obs: SlidingModeObserver

    default_name = NODE_NAME

    def _live(self, setup: ObserverSetup, changed: list[str]) -> None:
        self.obs = setup.observer  # gains may change live; the state carries on
        self.stepper = ObserverStep(self.obs)

    def _setup(self) -> None:
        self.params = LiveParameters(self, OBSERVER_SPECS, build_observer, self._live,
                                     (ParameterError,))
        setup = self.params.built
        self.obs = setup.observer
        self.stepper = ObserverStep(self.obs)  # estimate and advance, compiled
        self.te, self.samples, self.timing = setup.te, setup.samples, setup.timing
        self.te_ns = convert.period_ns(self.te)
        z1, z2, z3 = (float(v) for v in setup.z0)
        self.z, self.s_filtered = (z1, z2, z3), 0.0  # the state at sample s (obs.start)
        self.s = 0  # the sample of the observer state
        self.estimated = -1  # the last sample estimated
        self._estimate: bytes | None = None  # the CDR of the last estimate published
        # Held over samples without a measurement: the last measured y (before any, the
        # observer's own z3(0), i.e. no correction) and the command that answered it (0 before).
        self.y_hold = float(setup.z0[2])
        self.u_hold = 0.0
        self.ys: dict[int, float] = {}
        self.us: dict[int, float] = {}
        self.u_latest, self.u_latest_k = 0.0, -1
        self.failed = False
        self.counters = Counters(self, ("guards", "stale_messages", "bad_messages",
                                        "rejected_commands", "skipped_samples",
                                        "duplicate_commands", "out_of_range",
                                        "over_rated_commands",
                                        *Arbitration.COUNTERS))
        self.ranges = MeasurementRanges.of(self.obs.servo)
        self.arbitration = Arbitration(self, self.counters, self._readmitted)
        t = self.timing
        self.pub_estimate = self.create_publisher(JointState, topics.ESTIMATE,
                                                  qos_for(topics.ESTIMATE, t))
        # raw: the CDR bytes are read directly (hydro_msgs_py.cdr), anything unusual goes
        # through deserialize_message and the contract's readers
        self.create_subscription(JointState, topics.POSITION, self._on_position_cdr,
                                 qos_for(topics.POSITION, t), raw=True)
        self.create_subscription(JointState, topics.COMMAND, self._on_command_cdr,
                                 qos_for(topics.COMMAND, t), raw=True)
        self.diagnostics = Diagnostics(self, self._report)
        self.gate = MatchGate(
            self, [(self.pub_estimate, self.params.values["expected_subscribers.estimate"])])

    def _report(self) -> dict[str, Any]:
        return {"sample": self.estimated + 1, "samples": self.samples, **self.counters.counts}

    # --- inputs ----------------------------------------------------------------------------

    def _on_position_cdr(self, data: bytes) -> None:
        got = cdr.read_position(data, self.te_ns)
        if got is None:
            self._on_position(deserialize_message(data, JointState))
        else:
            self._position(got[0], got[1])

    def _on_command_cdr(self, data: bytes) -> None:
        got = cdr.read_command(data, self.te_ns)
        if got is None:
            self._on_command(deserialize_message(data, JointState))
        elif self.arbitration.admit(*got):
            self._command(got[1], got[2])

    def _on_position(self, msg: JointState) -> None:
        try:
            k, y, _ = convert.read_position(msg, self.te_ns)
        except convert.MessageError as exc:
            self.counters.add("bad_messages", warn=f"ignoring a bad position message: {exc}")
            return
        self._position(k, y)

    def _position(self, k: int, y: float) -> None:
        wrong = self.ranges.position_error(y) if k < self.samples else (
            f"sample {k} is past the run's {self.samples} samples")  # nothing to step over to
        if wrong is not None:
            self.counters.add("out_of_range", warn=f"ignoring a position for sample {k}: "
                              f"{wrong}", error=True)
            return
        if k == self.estimated == self.s and y == self.y_hold and self._estimate is not None:
            self._publish(self._estimate)  # the plant re-offers the sample (a switch)
            return
        if k < self.s or k <= self.estimated:
            self.counters.add("stale_messages", warn=f"ignoring a position for sample {k}, "
                              f"already past it (sample {self.s})")
            return
        self.ys[k] = y
        self._run()

    def _on_command(self, msg: JointState) -> None:
        try:
            k, u = convert.read_command_or_nonfinite(msg, self.te_ns)
        except convert.MessageError as exc:
            self.counters.add("bad_messages", warn=f"ignoring a bad command message: {exc}")
            return
        fresh = math.isfinite(u)
        if not self.arbitration.admit(msg.header.frame_id, k, u if fresh else self.u_hold):
            return
        if not fresh:
            self.counters.add("rejected_commands", warn=f"a non-finite command for sample "
                              f"{k}; holding the last good command (as the plant does)")
            u = self.u_hold
        self._command(k, u)

    def _readmitted(self, k: int, u: float, _received: float) -> None:
        self._command(k, u)

    def _command(self, k: int, u: float) -> None:
        if abs(u) > RATED_CURRENT:  # the valve cannot get more (hydro_plant.limits)
            self.counters.add("over_rated_commands", warn=f"a command of {u:g} A for sample "
                              f"{k}; the observer advances with the rated {RATED_CURRENT:g} A")
            u = rated(u)
        if k >= self.u_latest_k:
            self.u_latest, self.u_latest_k = u, k
        if self.timing == LOCKSTEP:
            if k < self.s:
                self.counters.add("stale_messages", warn=f"ignoring a command for sample {k}, "
                                  f"already past it (sample {self.s})")
                return
            if k in self.us:  # the plant, too, applies the first command of a sample
                self.counters.add("duplicate_commands", warn=f"a second command for sample {k} "
                                  "(a controller switch); keeping the first, as the plant does")
                return
            self.us[k] = u
        self._run()

    # --- the estimate ----------------------------------------------------------------------

    def _run(self) -> None:
        """Estimate and advance as far as the inputs allow (engine.simulate's order).

        State s goes to s + 1 with advance(state_s, u, y): for a measured sample, y_s and (in
        lockstep, waited for) its command u_s; for a sample that will not come, the held y and
        u of the last measured one. In lockstep a measurement k > s means sample s was dropped
        (the plant publishes in order, reliably); in realtime it was lost or late.
        """
        if self.failed:
            return
        lockstep = self.timing == LOCKSTEP
        while True:
            s = self.s
            fresh = s in self.ys
            if fresh and self.estimated < s:
                y = self.ys[s]
                z1, z2, z3 = self.stepper.estimate(*self.z, self.s_filtered, y)
                if not (math.isfinite(z1) and math.isfinite(z2) and math.isfinite(z3)):
                    self._fail(s, (z1, z2, z3))
                    return
                self._estimate = cdr.estimate_cdr(s, self.te_ns, z1, z2, z3)
                self._publish(self._estimate)
                self.y_hold, self.estimated = y, s
                if s + 1 == self.samples:
                    self.diagnostics.message = f"finished: {self.samples} samples"
                    self.diagnostics.publish(final=True)
            later = bool(self.ys) and max(self.ys) > s
            if lockstep and fresh:
                if s not in self.us:
                    return
                self.u_hold = self.us.pop(s)
            elif not later:
                return
            elif not lockstep:
                self.u_hold = self.u_latest
            if not fresh:
                self.counters.add("skipped_samples", warn=f"no measurement for sample {s} "
                                  "(dropped or lost); stepping over it on the held y and u")
            self.ys.pop(s, None)
            z1, z2, z3, self.s_filtered, guards = self.stepper.advance(
                *self.z, self.s_filtered, self.u_hold, self.y_hold, self.te)
            self.z = (z1, z2, z3)
            if guards:
                self.counters.add("guards", guards, warn="the observer's square-root guard acted")
            self.s = s + 1

    def _publish(self, data: bytes) -> None:
        self.gate.publish(self.pub_estimate, data)
        if self.taps:
            self.tap(topics.ESTIMATE, data)

    def _fail(self, k: int, zhat: tuple[float, float, float]) -> None:
        self.failed = True
        text = f"the estimate is not finite at sample {k}: {list(zhat)}; stopped"
        self.get_logger().error(text)
        self.diagnostics.fail(text)


def main(args: Sequence[str] | None = None) -> int:
    """``hydro_observer_node [--ros-args --params-file CONFIG -p name:=value ...]``."""
    return run_node_main(NODE_NAME, ObserverNode, args, (ParameterError,))


if __name__ == "__main__":
    sys.exit(main())
