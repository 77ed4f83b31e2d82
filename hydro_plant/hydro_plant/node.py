"""The plant node 'hydro_plant': owns simulated time, measures, and integrates under the command.

Lockstep (default; DESIGN.md, Time): publish sample k (position y_k, pressure x1 if enabled,
truth x_k, /clock t_k), then integrate [t_k, t_k + Te] only once the command stamped k has
arrived, exactly as hydro_bringup.closed_loop.engine.simulate does (plant.saturate, then
plant.step).
Commands for other samples are counted and ignored; a non-finite command is counted, never
integrated, and the last good one is held. Faults (hydro_plant.faults, parameters faults.*) act
as in the engine: the position and pressure published for sample k go through the sensor
chain; a dropped sample is not published (truth and /clock are), nobody answers it, and the
plant integrates it at once under the held command (the last one received, 0 before the
first); the coil fault acts on the current after the saturation. After ``duration``
(round(duration/Te) samples) the node stops publishing and completes ``finished``. Whatever
arrives, the valve never gets more than its rated current (hydro_plant.limits; commands beyond
it are counted), and a state that is not finite or has the rod beyond the stroke ends the run
with an error (the engine's diverged_at), never a NaN on a topic.

Realtime: a steady-clock timer at period Te steps the plant with the latest command it has
(zero-order hold), counting missing (no command for the sample in time) and late (arrived after
its sample) commands and overruns (samples integrated unpublished because the plant was more
than a period behind the wall clock: simulated time stays the wall clock's).

Safety (docs/safety.md): in realtime a command watchdog (watchdog.timeout) applies
watchdog.failsafe_current instead of the held command once no fresh command has come within the
timeout, until one comes; in lockstep, lockstep.on_timeout says what happens to a sample nobody
answers within lockstep.timeout of wall time (wait: nothing, the default, bit-exact; hold:
integrate it under the last command; failsafe: under watchdog.failsafe_current). A steady timer
counts the publishers of the command topic and reports any that is not an announced controller as
a WARN on /diagnostics. Arbitration (hydro_msgs_py.arbitration): only commands of the active
managed controller (announced on /hydro/controller/state, named in header.frame_id) reach the
valve; every other command is refused and counted.

No physics here: the cores do it (hydro_plant.model); the messages come from hydro_msgs_py.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import FluidPressure, JointState

from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.arbitration import CONFIRMED_PREFIX, LAST_ANSWERED_KEY
from hydro_msgs_py.qos import LOCKSTEP, REALTIME, qos_for
from hydro_node_common import (
    ARBITRATION_GRACE_S,
    CONTROLLER_STATE_QOS,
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
from hydro_plant.faults import (
    ActuatorChain,
    FaultConfig,
    SensorChain,
    faults_from_params,
)
from hydro_plant.limits import state_fault
from hydro_plant.model import Plant, initial_state, plant_from_params
from hydro_plant.pacing import CommandHold, SampleClock
from hydro_plant.params import Array, ParameterError
from hydro_plant.specs import PLANT_SPECS
from hydro_plant.watchdog import (
    ON_TIMEOUT_FAILSAFE,
    CommandWatchdog,
    Safety,
    realtime_current,
    safety_from_params,
)

NODE_NAME = "hydro_plant"
REPEAT_WINDOW = 64  # the samples per sender a repeated command is looked for in
ARBITRATION_PERIOD_S = 0.5  # how often the publishers of the command topic are counted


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
    """The simulated servo-cylinder (see the module docstring)."""

    plant: Plant
    x: Array

    default_name = NODE_NAME

    def _live_plant(self, setup: PlantSetup, changed: list[str]) -> None:
        self.plant = setup.plant  # dk_l, disturbance.*, u_max, watchdog.* may change live
        self._S = float(self.plant.servo.S)
        self.safety = setup.safety
        if "start.hold" in changed:
            self._ready()

    def _ready(self) -> None:
        """Start once the subscribers are matched and nobody holds the start."""
        if not self.started and self.gate.open and not self.params.values["start.hold"]:
            self._start()

    def _setup(self) -> None:
        self.params = LiveParameters(self, PLANT_SPECS, build_plant, self._live_plant,
                                     (ParameterError,))
        setup = self.params.built
        values = self.params.values
        self.plant = setup.plant
        self._S = float(self.plant.servo.S)  # for the truth's effort S*x1
        self.te, self.samples, self.timing = setup.te, setup.samples, setup.timing
        self.safety = setup.safety
        self.te_ns = convert.period_ns(self.te)
        self.x = np.array(setup.x0, dtype=np.float64)
        faults = setup.faults
        self.faults = faults
        self.sensors = SensorChain(faults) if faults.sensor_active else None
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
            "conflicts", "conflict_samples", "repeated_commands", *Arbitration.COUNTERS,
        ))
        self.clock = SampleClock(self.te)  # realtime: its start is set when the run starts
        self.watchdog = CommandWatchdog(self.clock)
        self._sample_wall = 0.0  # lockstep with a timeout policy: when sample k went out
        self._lockstep_timer: Any = None
        self.command_publishers = 0
        self.rogue_publishers: tuple[str, ...] = ()
        self._rogue_since: dict[str, float] = {}  # rogue -> when first seen (monotonic)
        self._rogues_logged: set[str] = set()
        self.intruders: tuple[tuple[str, str], ...] = ()  # (topic, node) not the rig's own
        self._intruder_since: dict[tuple[str, str], float] = {}
        self._intruders_logged: set[tuple[str, str]] = set()
        self.conflict_seen: tuple[str, ...] = ()  # controllers that were active together
        self.conflict_at = -1  # the first sample integrated under the fail-safe for it
        # sender -> the samples it commanded last (in order, and as a set)
        self._commanded: dict[str, tuple[deque[int], set[int]]] = {}
        self.impersonated: tuple[str, ...] = ()  # senders with a repeated command
        ideal = bool(values["ideal_state_sensor"])
        self._velocity = ideal
        t = self.timing
        self.pub_position = self.create_publisher(JointState, topics.POSITION,
                                                  qos_for(topics.POSITION, t))
        self.pub_pressure: Any = None
        if values["publish_pressure"] or ideal:
            self.pub_pressure = self.create_publisher(
                FluidPressure, topics.PRESSURE_DIFFERENCE, qos_for(topics.PRESSURE_DIFFERENCE, t))
        self.pub_truth: Any = None
        if values["publish_truth"]:
            self.pub_truth = self.create_publisher(JointState, topics.TRUTH,
                                                   qos_for(topics.TRUTH, t))
        self.pub_clock: Any = None
        if t == LOCKSTEP:
            self.pub_clock = self.create_publisher(ClockMsg, topics.CLOCK,
                                                   qos_for(topics.CLOCK, t))
        # raw: the command's CDR bytes are read directly (hydro_msgs_py.cdr), anything
        # unusual goes through deserialize_message and the contract's reader
        self.create_subscription(JointState, topics.COMMAND, self._on_command_cdr,
                                 qos_for(topics.COMMAND, t), raw=True)
        # lockstep beside an observer outside the loop: sample k's command waits here for the
        # estimate of k (lockstep.await_estimate)
        self._await_estimate = t == LOCKSTEP and bool(values["lockstep.await_estimate"])
        self._estimated = -1  # the latest sample whose estimate arrived
        self._answer: float | None = None
        if self._await_estimate:
            self.create_subscription(JointState, topics.ESTIMATE, self._on_estimate_cdr,
                                     qos_for(topics.ESTIMATE, t), raw=True)
        self.diagnostics = Diagnostics(self, self._report)
        self.arbitration = Arbitration(self, self.counters, self._readmitted, self._update_level)
        # what it confirmed, republished for the record (hydro_msgs_py.arbitration)
        self.pub_confirmed = self.create_publisher(DiagnosticStatus, topics.CONTROLLER_STATE,
                                                   CONTROLLER_STATE_QOS)
        self._confirmed_sent: dict[str, tuple[str, int]] = {}
        self._arbitration_timer = self.create_timer(
            ARBITRATION_PERIOD_S, self.check_command_publishers,
            clock=Clock(clock_type=ClockType.STEADY_TIME))
        wanted = [(self.pub_position, values["expected_subscribers.position"]),
                  (self.pub_pressure, values["expected_subscribers.pressure_difference"]),
                  (self.pub_truth, values["expected_subscribers.truth"]),
                  (self.pub_clock, values["expected_subscribers.clock"])]
        self.gate = MatchGate(self, [(p, n) for p, n in wanted if p is not None], self._ready)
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
                "watchdog_tripped": self.watchdog.tripped,
                "watchdog_trip_samples": " ".join(map(str, self.watchdog.trip_samples)),
                "watchdog_fed_samples": " ".join(map(str, self.watchdog.fed_samples)),
                "command_publishers": self.command_publishers,
                "rogue_publishers": " ".join(self.rogue_publishers) or "none",
                "faults": self.faults.describe().removeprefix("faults: "),
                "coil_open": bool(self.faults.actuator_active
                                  and self.k * self.te >= self.faults.coil_open_at),
                "active_controllers": " ".join(self.arbitration.arbiter.active()) or "none",
                "unconfirmed_controllers": " ".join(self.arbitration.unconfirmed()) or "none",
                "intruders": " ".join(f"{t}:{n}" for t, n in self.intruders) or "none",
                "conflict": " ".join(self.conflict_seen) or "none",
                "conflict_at": self.conflict_at,
                "impersonated": " ".join(self.impersonated) or "none",
                **self.counters.counts}

    # --- safety ----------------------------------------------------------------------------

    def _warnings(self) -> list[str]:
        """What makes the plant's status WARN: the watchdog tripped, a publisher of the command
        topic that is no announced controller, commands refused from unannounced senders."""
        reasons = []
        if self.conflict_seen:
            reasons.append("two controllers were active at once: "
                           + ", ".join(self.conflict_seen) + "; neither was followed "
                           "(fail-safe current" + (", now" if self.arbitration.conflict else "")
                           + ")")
        if self.watchdog.tripped:
            reasons.append("command watchdog tripped: applying the fail-safe current")
        if self.rogue_publishers:
            reasons.append(f"publishers on {topics.COMMAND} that are not announced controllers: "
                           + ", ".join(self.rogue_publishers))
        foreign = self.arbitration.foreign_senders()
        if foreign:
            reasons.append("refused commands from " + ", ".join(map(repr, foreign)))
        unconfirmed = self.arbitration.unconfirmed()
        if unconfirmed:
            reasons.append("announcements the lifecycle states do not confirm: "
                           + ", ".join(unconfirmed))
        for topic, name in self.intruders:
            reasons.append(f"{name} publishes on {topic}")
        if self.impersonated:
            reasons.append("commands repeated under the name of " + ", ".join(self.impersonated)
                           + " (another node publishes under it?); no command is followed "
                           "(fail-safe current)")
        return reasons

    def _publish_confirmations(self) -> None:
        """Each controller state newly confirmed, on the announcements' topic as a
        confirmation (arbitration.CONFIRMED_PREFIX): what a bag's analysis replays."""
        for name, a in sorted(self.arbitration.arbiter.controllers.items()):
            if self._confirmed_sent.get(name) != (a.state, a.last_answered):
                self._confirmed_sent[name] = (a.state, a.last_answered)
                self.pub_confirmed.publish(DiagnosticStatus(
                    name=name, message=a.state, hardware_id=CONFIRMED_PREFIX
                    + self.get_fully_qualified_name(),
                    values=[KeyValue(key=LAST_ANSWERED_KEY, value=str(a.last_answered))]))

    @property
    def _fault(self) -> bool:
        """Two controllers were active at once, or one was impersonated: ERROR for the run."""
        return bool(self.conflict_seen or self.impersonated)

    def _update_level(self) -> None:
        """WARN with the reasons (_warnings) as the message, else OK; ERROR once two
        controllers were active at once; an ERROR (divergence) or a finished run stays."""
        self._publish_confirmations()
        conflict = self.arbitration.conflict
        if conflict and not set(conflict) <= set(self.conflict_seen):
            self.conflict_seen = tuple(sorted({*self.conflict_seen, *conflict}))
            self.counters.add("conflicts", warn="two controllers active at once: "
                              f"{', '.join(conflict)}; the plant applies the fail-safe current "
                              "and follows neither", error=True)
        if self.finished.done() or (self.diagnostics.level == DiagnosticStatus.ERROR
                                    and not self._fault):
            return
        reasons = self._warnings()
        self.diagnostics.level = DiagnosticStatus.ERROR if self._fault else (
            DiagnosticStatus.WARN if reasons else DiagnosticStatus.OK)
        self.diagnostics.message = "; ".join(reasons) or "running"
        if conflict:
            self.diagnostics.publish()

    def check_command_publishers(self) -> int:
        """Count the publishers of the command topic (the arbitration timer); one whose node is
        not an announced controller is reported on /diagnostics (WARN), and logged once it has
        been one for ARBITRATION_GRACE_S (a controller's publisher is seen a moment before its
        announcement at start). Its commands never reach the valve (hydro_msgs_py.arbitration)."""
        present = [f"{ns.rstrip('/')}/{n}" for n, ns in self.get_node_names_and_namespaces()]
        for name in self.arbitration.arbiter.forget_absent(present):
            self.arbitration.check.forget(name)
            self.get_logger().warning(f"controller {name} left the ROS graph without a word "
                                      "(killed?); it is no longer admitted")
        infos = self.get_publishers_info_by_topic(topics.COMMAND)
        names = [f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos
                 if "_NODE_NAME_UNKNOWN_" not in i.node_name]  # not discovered in full yet
        rogues = self.arbitration.arbiter.rogues(names)
        now = time.monotonic()
        self._rogue_since = {r: self._rogue_since.get(r, now) for r in rogues}
        self._rogues_logged &= set(rogues)
        overdue = [r for r in rogues if r not in self._rogues_logged
                   and now - self._rogue_since[r] >= ARBITRATION_GRACE_S]
        if overdue:
            self._rogues_logged.update(overdue)
            self.get_logger().warning(
                f"publishers on {topics.COMMAND} that are not announced controllers: "
                f"{', '.join(overdue)}; their commands are refused")
        if len(infos) != self.command_publishers or rogues != self.rogue_publishers:
            self.command_publishers, self.rogue_publishers = len(infos), rogues
            self._update_level()
        self._check_intruders()
        return len(infos)

    def _check_intruders(self) -> None:
        """Other publishers of the plant's own topics, and publishers of the controllers'
        announcements that are no confirmed controller: named on /diagnostics (WARN)."""
        me = self.get_fully_qualified_name()
        confirmed = set(self.arbitration.arbiter.controllers)
        found: list[tuple[str, str]] = []
        owned = [p.topic_name for p in (self.pub_position, self.pub_pressure, self.pub_truth,
                                         self.pub_clock) if p is not None]
        for topic in [*owned, topics.CONTROLLER_STATE]:
            allowed = {me} if topic in owned else {me, *confirmed}
            for info in self.get_publishers_info_by_topic(topic):
                name = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                if "_NODE_NAME_UNKNOWN_" not in name and name not in allowed:
                    found.append((topic, name))
        intruders = tuple(sorted(set(found)))
        now = time.monotonic()  # logged once seen for ARBITRATION_GRACE_S: a controller's
        # announcement is confirmed a moment after its first one (no false alarm at start)
        self._intruder_since = {f: self._intruder_since.get(f, now) for f in intruders}
        overdue = [f for f, since in self._intruder_since.items()
                   if f not in self._intruders_logged and now - since >= ARBITRATION_GRACE_S]
        for topic, name in overdue:
            self._intruders_logged.add((topic, name))
            self.get_logger().warning(f"{name} publishes on {topic}: not the rig's own "
                                      "publisher (a rogue?)")
        if intruders != self.intruders:
            self.intruders = intruders
            self._update_level()

    def _conflict_sample(self) -> None:
        """Sample k goes under the fail-safe current: two controllers are active."""
        self.counters.add("conflict_samples")
        if self.conflict_at < 0:
            self.conflict_at = self.k

    def _fresh_command(self) -> None:
        """Realtime: a fresh command arrived; it feeds the watchdog and clears a trip."""
        if self.watchdog.feed(time.monotonic()):
            self._recovered()

    def _recovered(self) -> None:
        self.counters.add("watchdog_recoveries")
        self.get_logger().info("command watchdog: a fresh command arrived; the plant applies "
                               "the commands again")
        self._update_level()

    def _watchdog(self, now: float) -> int | None:
        """Realtime, each tick: the sample from which the fail-safe current applies (None: the
        watchdog has not tripped; hydro_plant.watchdog.CommandWatchdog)."""
        verdict = self.watchdog.check(now, self.k, self.safety.watchdog_timeout)
        if verdict.recovered:  # disabled live while tripped
            self._recovered()
        if verdict.tripped:
            self.counters.add("watchdog_trips")
            self.get_logger().warning(
                f"command watchdog: no fresh command for {self.safety.watchdog_timeout:g} s "
                f"(sample {verdict.failsafe_from}); applying the fail-safe current "
                f"{self.safety.failsafe_current:g} A until one arrives")
            self._update_level()
        return verdict.failsafe_from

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
        x1, x2, x3 = (float(v) for v in self.x)
        te_ns = self.te_ns
        sec, nanosec = cdr.stamp(k, te_ns)
        self.diagnostics.stamp = (sec, nanosec)
        if self.pub_truth is not None:
            self.pub_truth.publish(cdr.truth_cdr(k, te_ns, x1, x2, x3, self._S))
        if self.pub_clock is not None:
            self.pub_clock.publish(cdr.clock_cdr(sec, nanosec))
        y, pressure = x3, x1
        if self.sensors is not None:
            m = self.sensors.measure(k, x3, x1)
            if m is None:
                self.counters.add("dropped_samples", warn="the sensor dropped a sample (fault "
                                  "injection); the plant holds the last command over it")
                self.fresh = False
                return False
            y, pressure = m.position, m.pressure
        self.fresh = True
        if self.pub_pressure is not None:
            self.pub_pressure.publish(convert.pressure_msg(k, te_ns, pressure))
        self.pub_position.publish(
            cdr.position_cdr(k, te_ns, float(y), x2 if self._velocity else None))
        return True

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
        u_applied, saturated = self.plant.saturate(u)
        if self.coil is not None:
            u_applied, _ = self.coil.apply(k * self.te, u_applied)
        with np.errstate(all="ignore"):  # divergence is detected below, not warned
            x, guards = self.plant.step(self.x, u_applied, k * self.te, self.te)
        self.counters.add("guards", int(guards), warn="the valve square-root guard acted")
        self.counters.add("saturated", int(saturated), warn="the valve current saturated")
        if not self.plant.physical(x):
            self._diverged(k + 1, x)
            return False
        self.x = x
        if k + 1 >= self.samples:
            self.k = k + 1
            self._finish()
            return False
        return True

    def _diverged(self, k: int, x: Array) -> None:
        self.diverged_at = k
        reason = state_fault(x, self.plant.servo) or "the plant state is not physical"
        text = (f"{reason} at sample {k} (t = {k * self.te:.6g} s): "
                f"x = {list(map(float, x))}; the run stops (diverged_at = {k})")
        self.get_logger().error(text)
        self.exit_code = 1
        self._stop()
        self.diagnostics.fail(text)
        if not self.finished.done():
            self.finished.set_result(k)

    def _stop(self) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        if self._lockstep_timer is not None:
            self.destroy_timer(self._lockstep_timer)
            self._lockstep_timer = None

    def _finish(self) -> None:
        self._stop()
        self.check_command_publishers()  # the final report names every rogue publisher
        reasons = self._warnings()
        self.diagnostics.level = DiagnosticStatus.ERROR if self._fault else (
            DiagnosticStatus.WARN if reasons else DiagnosticStatus.OK)
        self.diagnostics.message = "; ".join([f"finished: {self.samples} samples", *reasons])
        self.diagnostics.publish(final=True)
        self.get_logger().info(
            f"finished after {self.samples} samples, x = {list(map(float, self.x))}")
        if not self.finished.done():
            self.finished.set_result(self.samples)

    def _on_command_cdr(self, data: bytes) -> None:
        if self.finished.done():
            return
        got = cdr.read_command(data, self.te_ns)
        if got is None:
            self._on_command(deserialize_message(data, JointState))
        elif self.arbitration.admit(*got):
            self._from(got[0], got[1])
            self._command(got[1], got[2])

    def _from(self, sender: str, k: int) -> None:
        """A controller commands each sample once: an admitted command for a sample its sender
        already commanded (among its last REPEAT_WINDOW) is someone publishing under its name
        (rclpy 7.1 cannot tell who): counted, the name reported as 'impersonated', and from then
        on the plant follows no command (the fail-safe current, ERROR), as for two actives."""
        recent = self._commanded.setdefault(sender, (deque(maxlen=REPEAT_WINDOW), set()))
        order, seen = recent
        if k not in seen:
            if len(order) == REPEAT_WINDOW:
                seen.discard(order[0])
            order.append(k)
            seen.add(k)
            return
        self.counters.add("repeated_commands", warn=f"a second command for sample {k} from "
                          f"{sender}: another node publishes under its name?", error=True)
        if sender not in self.impersonated:  # from now on the plant follows no command
            self.impersonated = tuple(sorted({*self.impersonated, sender}))
            self._update_level()
            self.diagnostics.publish()

    def _on_command(self, msg: JointState) -> None:
        if self.finished.done():
            return
        sender = msg.header.frame_id
        try:
            k, u = convert.read_command(msg, self.te_ns)
        except convert.MessageError as exc:
            bad_k = convert.nonfinite_command_index(msg, self.te_ns)
            if bad_k is None:
                self.counters.add("bad_messages", warn=f"ignoring a bad command: {exc}")
                return
            if not self.arbitration.admit(sender, bad_k, self.hold.u):
                return
            self._from(sender, bad_k)
            self.counters.add("rejected_commands",
                              warn=f"rejected a non-finite command for sample {bad_k}; "
                              "holding the last good command", error=True)
            k, u = bad_k, self.hold.u
            if self.timing == REALTIME:  # holds, but does not feed the watchdog
                self._realtime_command(k, u, fresh=False)
                return
        else:
            if not self.arbitration.admit(sender, k, u):
                return
            self._from(sender, k)
        self._command(k, u)

    def _readmitted(self, k: int, u: float, _received: float) -> None:
        self._command(k, u)

    def _command(self, k: int, u: float) -> None:
        if self.timing == REALTIME:
            self._realtime_command(k, u)
            return
        if not self.started or k != self.k or self._answer is not None:
            self.counters.add("stale_commands",
                              warn=f"ignoring a command for sample {k} while waiting for "
                              f"sample {self.k}")
            return
        if self.arbitration.conflict or self.impersonated:  # follow none: the fail-safe
            # current, not held
            self._conflict_sample()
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
        conflict = bool(self.arbitration.conflict or self.impersonated)
        if conflict:
            self._conflict_sample()
        trip = self._watchdog(now)
        behind = self.clock.behind(now, self.k)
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
        from rclpy.duration import Duration

        deadline = time.monotonic() + timeout_s
        self.diagnostics.publish(final=True)
        for pub in (self.pub_truth, self.pub_position, self.pub_pressure, self.diagnostics.pub):
            left = deadline - time.monotonic()
            if pub is not None and left > 0 and pub.get_subscription_count() > 0:
                pub.wait_for_all_acked(Duration(seconds=left))


def main(args: Sequence[str] | None = None) -> int:
    """``hydro_plant_node [--ros-args --params-file CONFIG -p name:=value ...]``.

    Exits 0 when the run finished, 1 when the plant diverged, 2 for a bad parameter.
    """
    return run_node_main(NODE_NAME, PlantNode, args, (ParameterError,))


if __name__ == "__main__":
    sys.exit(main())
