"""The plant node 'hydro_plant': owns simulated time, measures, and integrates under the command.

Lockstep and realtime timing: docs/interfaces.md, "Time"; the safety layer (limits, watchdog,
arbitration, stamp window): docs/safety.md. The physics is in the cores (hydro_plant.model).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.task import Future
from sensor_msgs.msg import JointState

from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.qos import LOCKSTEP, REALTIME, qos_for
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
from hydro_node_common.run_agreement import SHARED, RunAgreement
from hydro_plant.compiled import PlantStep
from hydro_plant.controller_watch import ControllerWatch
from hydro_plant.faults import (
    ActuatorChain,
    FaultConfig,
    faults_from_params,
)
from hydro_plant.guard import CommandGuard, CommandIntake
from hydro_plant.limits import physical, state_fault, stroke
from hydro_plant.model import Plant, initial_state, plant_from_params, saturate
from hydro_plant.outputs import PlantOutputs
from hydro_plant.pacing import CommandHold, CommandLatency, SampleClock
from hydro_plant.params import Array, ParameterError
from hydro_plant.specs import PLANT_SPECS
from hydro_plant.stamp_window import StampWindow
from hydro_plant.watchdog import (
    ON_TIMEOUT_FAILSAFE,
    CommandWatchdog,
    Safety,
    realtime_current,
    safety_from_params,
)

NODE_NAME = "hydro_plant"


@dataclass(frozen=True)
class PlantSetup(RunSettings):
    """The core objects and run settings built (and checked) from the plant's parameters."""

    plant: Plant
    x0: Array
    faults: FaultConfig
    safety: Safety = Safety()


def build_plant(values: Mapping[str, Any]) -> PlantSetup:
    """Check the parameters through the cores' constructors (ParameterError: one line)."""
    return PlantSetup.of(run_settings(values), plant=plant_from_params(values),
                         x0=initial_state(values), faults=faults_from_params(values),
                         safety=safety_from_params(values))


class PlantNode(RigNode):
    """The simulated servo-cylinder.

    Lockstep: publish sample k (hydro_plant.outputs), then integrate [t_k, t_k + Te] once the
    command stamped k has arrived, as the direct engine does (saturation, the coil fault,
    Plant.step). Commands for other samples are counted and ignored; a non-finite one is counted
    and the last good one held. A sample the sensor fault drops is not published, nobody answers
    it, and it is integrated at once under the held command. After round(duration/Te) samples
    it completes ``finished``; a state that is not finite or a rod beyond the stroke ends the run
    with an error (``diverged_at``).

    Realtime: a steady-clock timer at Te steps the plant with the latest command (zero-order
    hold), counting missing and late commands and overruns (hydro_plant.pacing).
    """

    plant: Plant
    gate: MatchGate
    _agreement: RunAgreement | None  # the run parameters compared before the start

    default_name = NODE_NAME

    @property
    def x(self) -> Array:
        """The state x_k = [x1, x2, x3] of the sample published last."""
        return np.array(self._x, dtype=np.float64)

    def _use(self, plant: Plant) -> None:
        self.plant = plant  # dk_l, disturbance.*, u_max may change live
        self.stepper = PlantStep(plant)  # Plant.step, compiled (hydro_plant.compiled)
        self._S = float(plant.servo.S)  # for the truth's effort S*x1
        self._stroke = float(stroke(plant.servo))
        self._limit = plant.current_limit

    def _live_plant(self, setup: PlantSetup, changed: list[str]) -> None:
        self._use(setup.plant)
        self.safety = setup.safety
        if "start.hold" in changed:
            self._ready()

    def _running(self) -> bool:
        """Whether the run is live: started and not finished (the safety settings are locked)."""
        return bool(getattr(self, "started", False)) and not self.finished.done()

    def _ready(self) -> None:
        """Start once the subscribers are matched, nobody holds the start and the other nodes
        on the position topic run the same Te, duration and timing (RunAgreement)."""
        if self.started or not self.gate.open or self.params.values["start.hold"] \
                or self.finished.done():
            return
        if self._agreement is None:
            own = {k: self.params.values[k] for k in SHARED}
            self._agreement = RunAgreement(self, self.outputs.position, own, self._agreed)
        elif self._agreed_ok:
            self._start()

    def _agreed(self, disagree: list[str]) -> None:
        if disagree:
            own = ", ".join(f"{k} = {self.params.values[k]!r}" for k in SHARED)
            self._abort(f"refusing to start: the rig's nodes disagree on the run ("
                        f"{'; '.join(disagree)}; this plant {own}): give every node the same "
                        "scenario file")
            return
        self._agreed_ok = True
        self._ready()

    def _setup(self) -> None:
        self.params = LiveParameters(self, PLANT_SPECS, build_plant, self._live_plant,
                                     (ParameterError,), running=self._running)
        setup = self.params.built
        values = self.params.values
        self._use(setup.plant)
        self.te, self.samples, self.timing = setup.te, setup.samples, setup.timing
        self.safety = setup.safety
        self.te_ns = convert.period_ns(self.te)
        x1, x2, x3 = (float(v) for v in setup.x0)
        self._x = (x1, x2, x3)
        faults = setup.faults
        self.faults = faults
        self.coil = ActuatorChain(faults) if faults.actuator_active else None
        self.fresh = True  # whether sample k was published (not dropped by the sensor)
        self.k = 0  # the sample published last, awaiting its command
        self.hold = CommandHold()  # last good command (held when one is rejected; realtime ZOH)
        self.diverged_at = -1
        self.exit_code = 0
        self.finished: Future = Future()
        self.started = False
        self.counters = Counters(self, (
            "guards", "saturated", "stale_commands", "rejected_commands", "bad_messages",
            "late_commands", "missing_commands", "overruns", "dropped_samples",
            "watchdog_trips", "watchdog_recoveries", "lockstep_timeouts", "over_rated_commands",
            "conflicts", "conflict_samples", "repeated_commands", "future_commands",
            "reoffered_samples", "foreign_transitions",
            *Arbitration.COUNTERS,
        ))
        self.clock = SampleClock(self.te)  # realtime: its start is set when the run starts
        self.watchdog = CommandWatchdog(self.clock)
        self.trip_senders: list[str] = []  # who had fed the watchdog last, at each trip
        self.recovery_senders: list[str] = []  # whose command cleared each trip
        self.latency = CommandLatency()  # realtime: measurement k out -> command k in
        self._sample_wall = 0.0  # lockstep with a timeout policy: when sample k went out
        self._lockstep_timer: Any = None
        t = self.timing
        self.outputs = PlantOutputs(self, values, t, self.te_ns, faults)
        # lockstep beside an observer outside the loop: sample k's command waits here for the
        # estimate of k (lockstep.await_estimate)
        self._await_estimate = t == LOCKSTEP and bool(values["lockstep.await_estimate"])
        self._estimated = -1  # the latest sample whose estimate arrived
        self._answer: float | None = None
        if self._await_estimate:
            self.create_subscription(JointState, topics.ESTIMATE, self._on_estimate_cdr,
                                     qos_for(topics.ESTIMATE, t), raw=True)
        self.diagnostics = Diagnostics(self, self._report)
        self.arbitration = Arbitration(self, self.counters, self._readmitted,
                                       self._arbitration_changed, horizon=lambda: self.k,
                                       own_discovery=False)  # the guard's count discovers
        self.watch = ControllerWatch(self, self.counters, self.arbitration, self.safety,
                                     lambda: self.k, self._waiting, self.outputs.republish,
                                     self._abort, lambda: self.guard.update_level())
        self.guard = CommandGuard(self, self.counters, self.arbitration, self.diagnostics,
                                  self.finished, self.outputs.publishers,
                                  lambda: self.watchdog.tripped, self.watch.audit)
        self.intake = intake = CommandIntake(
            self.te_ns, self.counters, self.arbitration, self.guard, lambda: self.hold.u,
            self._command, StampWindow(self.te, t == REALTIME), self._published_last)
        self.create_subscription(JointState, topics.COMMAND, intake.on_cdr,  # raw: read as CDR
                                 qos_for(topics.COMMAND, t), raw=True)
        self._agreement = None
        self._agreed_ok = False
        self.gate = MatchGate(self, [(p, n) for p, n in self.outputs.expected if p is not None],
                              self._ready)
        self._timer: Any = None
        self.get_logger().info(
            f"{t}: {self.samples} samples of Te = {self.te:g} s, {faults.describe()}; waiting "
            "for subscribers: " + (", ".join(self.gate.missing()) or "none"))

    # --- the run ---------------------------------------------------------------------------

    def _report(self) -> dict[str, Any]:
        published = self.k + (self.started and self.k < self.samples) \
            - self.counters.counts["dropped_samples"] - self.counters.counts["overruns"]
        return {"sample": self.k, "samples": self.samples, "diverged_at": self.diverged_at,
                "timing": self.timing, "published": published,
                **self.watchdog.report(),
                "command_publishers": self.guard.command_publishers,
                "rogue_publishers": " ".join(self.guard.rogue_publishers) or "none",
                "faults": self.faults.describe().removeprefix("faults: "),
                "coil_open": bool(self.faults.actuator_active
                                  and self.k * self.te >= self.faults.coil_open_at),
                "watchdog_trip_senders": " ".join(self.trip_senders),
                "watchdog_recovery_senders": " ".join(self.recovery_senders),
                **self.guard.report(),
                **(self.intake.report() if hasattr(self, "intake") else {}),
                **self.latency.report(),
                **self.counters.counts}

    # --- safety ----------------------------------------------------------------------------

    def _published_last(self) -> int:
        """The sample published last, whose command the stamp window is about (-1 before the
        run starts; realtime: a sample the sensor dropped counts as published)."""
        return self.k if self.started else -1

    def check_command_publishers(self) -> int:
        """Count the publishers of the command topic now (hydro_plant.guard)."""
        return self.guard.check()

    def _fresh_command(self) -> None:
        """Realtime: a fresh command arrived; it feeds the watchdog and clears a trip."""
        if self.watchdog.feed(time.monotonic()):
            self._recovered(self.intake.last_sender)

    def _recovered(self, sender: str = "") -> None:
        self.recovery_senders.append(sender or "none")
        self.counters.add("watchdog_recoveries")
        self.get_logger().info("command watchdog: a fresh command arrived; the plant applies "
                               "the commands again")
        self.guard.update_level()

    def _watchdog(self, now: float) -> int | None:
        """Realtime, each tick: the sample from which the fail-safe current applies (None: the
        watchdog has not tripped; hydro_plant.watchdog.CommandWatchdog)."""
        verdict = self.watchdog.check(now, self.k, self.safety.watchdog_timeout)
        if verdict.recovered:  # disabled live while tripped
            self._recovered("(disabled)")  # hydro_bringup.rig.verdict.DISABLED
        if verdict.tripped:
            self.trip_senders.append(self.intake.last_sender or "none")
            self.counters.add("watchdog_trips")
            self.get_logger().warning(
                f"command watchdog: no fresh command for {self.safety.watchdog_timeout:g} s "
                f"(sample {verdict.failsafe_from}); applying the fail-safe current "
                f"{self.safety.failsafe_current:g} A until one arrives")
            self.guard.update_level()
        return verdict.failsafe_from

    def _arbitration_changed(self) -> None:
        self.guard.update_level()
        self.watch.confirmed(not self.finished.done())

    def _waiting(self) -> int | None:
        """Lockstep: the sample published and waiting for its command (None: none)."""
        if self.timing != LOCKSTEP or not self.started or self.finished.done() \
                or not self.fresh or self._answer is not None:
            return None
        return self.k

    def _on_lockstep_timer(self) -> None:
        """Lockstep with on_timeout hold/failsafe: integrate a sample nobody answered in time."""
        if self.finished.done() or not self.started:
            return
        if not self.safety.lockstep_expired(self._sample_wall, time.monotonic()):
            return
        if self._answer is not None:  # the command came, the estimate did not
            u, self._answer = self._answer, None
            self.counters.add("lockstep_timeouts", warn=f"no estimate for sample {self.k} "
                              f"within {self.safety.lockstep_timeout:g} s; integrating it "
                              "under its command (lockstep.on_timeout)")
            self._advance(u)
            return
        failsafe = self.safety.on_timeout == ON_TIMEOUT_FAILSAFE
        self.counters.add("lockstep_timeouts", warn=f"no command for sample {self.k} within "
                          f"{self.safety.lockstep_timeout:g} s; integrating it under the "
                          + ("fail-safe current" if failsafe else "last command")
                          + " (lockstep.on_timeout)")
        self._advance(self.safety.unanswered_current(self.hold.u))

    def _start(self) -> None:
        self.started = True
        self.check_command_publishers()
        self.clock.start = time.monotonic()
        self.get_logger().info(f"{self.timing}: started, sample 0 of {self.samples}")
        if self.timing == LOCKSTEP:
            self.watch.start_lockstep()
        if self.timing == LOCKSTEP and not self.safety.lockstep_waits:
            self._sample_wall = self.clock.start
            self._lockstep_timer = self.create_timer(
                self.safety.lockstep_poll_period, self._on_lockstep_timer,
                clock=Clock(clock_type=ClockType.STEADY_TIME))
        if not self._publish_sample(0) and self.timing == LOCKSTEP:
            self._advance(self.hold.u)
        if self.timing == REALTIME and not self.finished.done():
            self._timer = self.create_timer(self.te, self._on_tick,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
            # both CLOCK_MONOTONIC: the samples' deadlines are the timer's calls
            self.clock.anchor(time.monotonic(), self._timer.time_until_next_call() * 1e-9)

    def _publish_sample(self, k: int) -> bool:
        """Truth x_k, t_k and (unless the sensor drops it) the measurement y_k; the only place
        the plant publishes. Returns whether the measurement went out."""
        self.k = k
        if self._lockstep_timer is not None:
            self._sample_wall = time.monotonic()
        self.diagnostics.stamp = cdr.stamp(k, self.te_ns)
        x1, x2, x3 = self._x
        if self.timing == REALTIME:
            self.latency.sent(k, time.monotonic())
        self.fresh = self.outputs.publish(k, x1, x2, x3, self._S)
        if not self.fresh:
            self.counters.add("dropped_samples", warn="the sensor dropped a sample (fault "
                              "injection); the plant holds the last command over it")
        return self.fresh

    def _advance(self, u: float) -> None:
        """Integrate [t_k, t_k + Te] under u (saturated, then the coil), as engine.simulate;
        then sample k+1. A dropped sample k+1 is integrated at once under the held command."""
        while self._step(u):
            if self._publish_sample(self.k + 1) or self.timing == REALTIME:
                return
            u = self.hold.u  # nobody answers a dropped sample: hold the last command

    def _step(self, u: float) -> bool:
        """Integrate sample k's interval; False when that ended the run (the last sample, or a
        divergence)."""
        k = self.k
        if abs(u) > self.plant.rated_current:
            self.counters.add("over_rated_commands", warn=f"a current of {u:g} A for sample {k}, "
                              f"beyond the valve's rated {self.plant.rated_current:g} A: the "
                              "plant applies the rated current", error=True)
        u_applied, saturated = saturate(u, self._limit)
        if self.coil is not None:
            u_applied, _ = self.coil.apply(k * self.te, u_applied)
        x1, x2, x3, guards = self.stepper.step(*self._x, float(u_applied), k * self.te, self.te)
        if guards:
            self.counters.add("guards", guards, warn="the valve square-root guard or the "
                              "pressure bound +-P_d acted")
        if saturated:
            self.counters.add("saturated", 1, warn="the valve current saturated")
        if not physical(x1, x2, x3, self._stroke):
            self._diverged(k + 1, np.array((x1, x2, x3)))
            return False
        self._x = (x1, x2, x3)
        if k + 1 >= self.samples:
            self.k = k + 1
            self._finish()
            return False
        return True

    def _diverged(self, k: int, x: Array) -> None:
        self.diverged_at = k
        reason = state_fault(x, self.plant.servo) or "the plant state is not physical"
        self._abort(f"{reason} at sample {k} (t = {k * self.te:.6g} s): "
                    f"x = {list(map(float, x))}; the run stops (diverged_at = {k})", k)

    def _abort(self, text: str, k: int | None = None) -> None:
        """End the run as failed (exit 1), ``text`` in the log and the final status."""
        self.watch.settle(final=True)
        self.get_logger().error(text)
        self.exit_code = 1
        self._stop()
        self.diagnostics.fail(text)
        if not self.finished.done():
            self.finished.set_result(self.k if k is None else k)

    def _stop(self) -> None:
        for timer in (self._timer, self._lockstep_timer):
            if timer is not None:
                self.destroy_timer(timer)
        self._timer = self._lockstep_timer = None
        self.watch.stop()

    def _finish(self) -> None:
        self._stop()
        self.watch.settle(final=True)
        self.guard.finish(f"finished: {self.samples} samples")
        self.diagnostics.publish(final=True)
        self.get_logger().info(
            f"finished after {self.samples} samples, x = {list(map(float, self.x))}")
        if not self.finished.done():
            self.finished.set_result(self.samples)

    def _readmitted(self, k: int, u: float, _received: float) -> None:
        self._command(k, u)

    def _command(self, k: int, u: float, fresh: bool = True) -> None:
        """An admitted command (``fresh``: not a rejected one replaced by the held command)."""
        if self.timing == REALTIME:
            self._realtime_command(k, u, fresh)
            return
        if not self.started or k != self.k or self._answer is not None:
            self.counters.add("stale_commands",
                              warn=f"ignoring a command for sample {k} while waiting for "
                              f"sample {self.k}")
            return
        if self.guard.follows_none:  # the fail-safe current, not held
            self.guard.conflict_sample(self.k)
            self._advance(self.safety.failsafe_current)
            return
        self.hold.u = u
        if self._await_estimate and self._estimated < k:
            self._answer = u  # applied when the estimate of k arrives
            return
        self._advance(u)

    def _on_estimate_cdr(self, data: bytes) -> None:
        """lockstep.await_estimate: the estimate of sample k lets k's command be applied."""
        if self.finished.done() or len(data) < 12:
            return
        k, rest = divmod(cdr.stamp_ns(data), self.te_ns)
        if rest or k <= self._estimated:
            return
        self._estimated = k
        if self._answer is not None and k >= self.k:
            u, self._answer = self._answer, None
            self._advance(u)

    # --- realtime --------------------------------------------------------------------------

    def _realtime_command(self, k: int, u: float, fresh: bool = True) -> None:
        self.latency.received(k, time.monotonic())
        receipt = self.hold.receive(k, u, self.k, fresh)
        if receipt.fresh:  # a newer sample's command (a repeat is not fresh)
            self._fresh_command()
        if receipt.late:
            self.counters.add("late_commands", warn=f"a command for sample {k} arrived after "
                              f"that sample (now {self.k}); applied from now on")

    def _on_tick(self) -> None:
        """Realtime: the wall clock is at a sample; the plant steps to it. Behind by more than
        a period (the process was not scheduled in time), it integrates the samples it missed
        without publishing them (counted as 'overruns'; under the held current, and under the
        fail-safe one from the watchdog's trip sample on), so that simulated time stays the
        wall clock's; then it publishes the sample that is due (hydro_plant.pacing)."""
        if self.finished.done():
            return
        now = time.monotonic()
        if self.hold.missing(self.k, self.fresh):
            self.counters.add("missing_commands", warn=f"no command for sample {self.k} in time; "
                              "holding the latest")
        conflict = self.guard.follows_none
        if conflict:
            self.guard.conflict_sample(self.k)
        trip = self._watchdog(now)
        behind = self.clock.behind(now, self.k, self.samples)
        if behind:
            self.counters.add("overruns", behind, warn=f"the plant was {behind} samples behind "
                              "the wall clock; it integrates them without publishing (this "
                              "machine cannot run the loop in real time)")

        def current() -> float:
            return realtime_current(self.k, self.hold.u, self.safety.failsafe_current, trip,
                                    conflict)

        for _ in range(behind):
            if not self._step(current()):
                return
            self.k += 1
        self._advance(current())

    def flush(self, timeout_s: float = 1.0) -> None:
        """Before the process exits: give the subscribers up to ``timeout_s`` to acknowledge
        what was published (the last samples and the final report)."""
        self.diagnostics.publish(final=True)
        self.outputs.wait_for_acks(timeout_s, self.diagnostics.pub)


def main(args: Sequence[str] | None = None) -> int:
    """``hydro_plant_node [--ros-args --params-file CONFIG -p name:=value ...]``.

    Exits 0 when the run finished, 1 when the plant diverged, 2 for a bad parameter.
    """
    return run_node_main(NODE_NAME, PlantNode, args, (ParameterError,))


if __name__ == "__main__":
    sys.exit(main())
