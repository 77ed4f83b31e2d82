"""What a run did, for both runners: :class:`RunResult` (completion, speed, counters, losses,
status), what cut its loop off (watchdog trips, forged stamps, outside lifecycle calls), its
one-screen summary (:func:`format_summary`) and its records in the bag (``hydro_run``,
``hydro_summary``: hydro_msgs_py.bag.run_records); docs/design.md, "The data's way"."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, cast

import numpy as np

from hydro_bringup.analysis.metrics import RunMetrics
from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT, Scenario
from hydro_bringup.rig.ledger import Loss
from hydro_msgs_py.bag.run_records import REPORT_PREFIX, RunRecord, SummaryRecord, encode
from hydro_msgs_py.qos import REALTIME
from hydro_plant.pacing import reported_latency
from hydro_plant.params import GainCondition
from hydro_plant.stamp_window import parse_senders

MISSED_COUNTERS: Final = ("missing_commands", "overruns")
"""The plant's counters of the samples that missed their deadline, each sample once: a missing
command (none had come for the sample when the next tick came) or an overrun (a sample the
plant integrated unpublished). A late command (its 'late_commands') is one that came after
that tick: its sample is already among the missing, and adding the two counted it twice
(fig5 at 1 kHz under load said '118 %' of its samples)."""
WINDOW: Final = 1 << 17
"""Samples of x3_k and u_k a run keeps for its RunResult (the recorder's window, the composed
rig's series; 131 072, 2.6 s at Te = 20 us, ~4.5 MB): a longer run keeps its last WINDOW
samples and summarises the rest on the way (metrics.RunningMetrics)."""
DEFAULT_MAX_MISSED: Final = 0.005
"""The share of a realtime run's samples that may miss their deadline (MISSED_COUNTERS) with
the run still OK: 0.5 %,
the target across processes in docs/performance.md. ``hydro run --max-missed`` sets it. The one
definition of a realtime run's timing: ``hydro run``'s status and ``hydro bench``'s "held" both
read RunResult.timing_held."""


@dataclass
class RunResult:
    """What a run did: completion, speed, counters, and the recorded x3_k and u_k (at the
    samples k the recorder got both of)."""

    config: Path
    bag: Path | None
    timing: str
    processes: bool
    samples: int
    completed: int
    wall_s: float  # from sample 0 to the last sample, as the recorder received them
    setup_s: float  # from the start of the runner to sample 0
    te: float
    x3_ref: float
    diverged_at: int = -1
    interrupted: bool = False
    error: str | None = None
    reports: dict[str, dict[str, str]] = field(default_factory=dict)
    parameters: dict[str, dict[str, Any]] = field(default_factory=dict)
    conditions: list[GainCondition] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    usage_error: bool = False  # a node rejected its parameters (exit code 2)
    log_dir: Path | None = None  # processes: the children's ROS_LOG_DIR and output files
    faults: str = "faults: off"  # hydro_plant.faults.FaultConfig.describe()
    k: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    x3: np.ndarray = field(default_factory=lambda: np.empty(0))
    u: np.ndarray = field(default_factory=lambda: np.empty(0))
    metrics: RunMetrics | None = None
    latency_s: dict[str, float] = field(default_factory=dict)  # recorder.Recorder.latency_s
    namespace: str = ""  # the rig's namespace ('' for none)
    losses: list[Loss] = field(default_factory=list)  # samples k < completed not in the bag
    accounted: list[str] = field(default_factory=list)  # the topics checked for every sample
    max_missed: float = DEFAULT_MAX_MISSED  # realtime: the share of samples that may miss
    composed: bool = False  # the composed rig (hydro_bringup.composed): one compiled loop
    paired: bool = False  # processes: the observer and the controller in one process
    rt_priority: int = 0  # the SCHED_FIFO priority the rig's processes ran at (0: none)
    kept_awake: int = 0  # CPUs kept out of halt during the run (hydro_node_common.keep_awake)
    compile_s: float = 0.0  # composed: loading (or compiling) the compiled loop, before start-up
    compiled_now: bool = False  # composed: compiled in this run (not in numba's disk cache)

    @property
    def loops_per_s(self) -> float:
        """Closed-loop samples per wall-clock second."""
        return (self.completed - 1) / self.wall_s if self.wall_s > 0 and self.completed else 0.0

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.loops_per_s * self.te

    @property
    def ok(self) -> bool:
        """Finished, every sample in the bag (realtime too: none lost to an overrun)."""
        return self.status == "OK" and self.completed == self.samples

    @property
    def status(self) -> str:
        """FAILED (an error, a divergence, samples short), DEGRADED (samples missing from the
        bag, a realtime run that did not hold its timing, or a loop cut off: a watchdog trip,
        a hang, forged stamps refused; :attr:`events`), INTERRUPTED (stopped, complete up to
        where it stopped) or OK."""
        if self.error is not None or self.diverged_at >= 0:
            return "FAILED"
        if self.losses or not self.timing_held or self.events:
            return "DEGRADED"
        if self.interrupted:
            return "INTERRUPTED"
        # realtime: a sample an overrun skipped is counted there, not a failure
        return "OK" if self.completed == self.samples or self.timing == REALTIME else "FAILED"

    def status_line(self) -> str:
        """The status word and why, in one line (the summary's, metrics.json's, the report's)."""
        status = self.status
        if self.error is not None:
            return f"FAILED: {self.error}"
        if self.diverged_at >= 0:
            return (f"FAILED: diverged at sample {self.diverged_at} "
                    f"(t = {self.diverged_at * self.te:.6g} s)")
        stopped = f"interrupted at sample {self.completed}; the bag is closed and kept"
        if status == "DEGRADED":
            return "DEGRADED: " + "; ".join(
                [loss.describe() for loss in self.losses]
                + ([] if self.timing_held else [self._timing_line()])
                + self.events
                + ([stopped] if self.interrupted else []))
        if status == "INTERRUPTED":
            return f"INTERRUPTED at sample {self.completed}; the bag is closed and kept"
        if status == "FAILED":
            return f"FAILED: {self.completed} of {self.samples} samples"
        return "OK"

    @property
    def events(self) -> list[str]:
        """What cut the loop off, from the plant's final report (loop_events, below):
        each watchdog trip, with the hang or handover behind it, and refused forged stamps."""
        return loop_events(self.reports.get(PLANT, {}), self.te)

    @property
    def missed(self) -> int:
        """Realtime: the samples that missed their deadline (MISSED_COUNTERS of the plant's final
        report); lockstep: 0 (every sample waits for its command)."""
        if self.timing != REALTIME:
            return 0
        return sum(self.counter(PLANT, name) for name in MISSED_COUNTERS)

    @property
    def timing_held(self) -> bool:
        """Whether at most ``max_missed`` of the run's samples missed their deadline."""
        return self.missed <= self.max_missed * max(self.samples, 1)

    def _timing_line(self) -> str:
        missing, overruns = (self.counter(PLANT, name) for name in MISSED_COUNTERS)
        late = self.counter(PLANT, "late_commands")
        share = 100.0 * self.missed / max(self.samples, 1)
        return (f"realtime timing not held: {missing} missing commands ({late} of them came "
                f"late), {overruns} overruns in {self.samples} samples ({share:.3g} % > "
                f"{100.0 * self.max_missed:.3g} %, --max-missed)")

    def counter(self, node: str, name: str) -> int:
        """A counter of a node's final report (0 when absent)."""
        try:
            return int(self.reports.get(node, {}).get(name, 0))
        except ValueError:
            return 0


def run_record(config: Path, timing: str, processes: bool, scenario: Scenario,
               namespace: str, paired: bool = False) -> RunRecord:
    """``hydro_run``: how the rig ran (``paired``: observer and controller in one process, for
    ``--from-bag`` to run again so), and what made it (:func:`provenance`)."""
    revision, python, packages = _provenance()
    record = RunRecord(config=str(config), timing=timing, processes=processes,
                       duration=float(scenario.duration), Te=scenario.te,
                       samples=scenario.samples, state_source=scenario.state_source,
                       controller=type(scenario.controller).__name__, namespace=namespace,
                       git_revision=revision, python=python, packages=packages)
    if paired:
        record["paired"] = True
    return record


def summary_record(result: RunResult) -> SummaryRecord:
    """``hydro_summary``: the run's outcome (the reports go beside it: write_summary)."""
    summary = SummaryRecord(
        completed=result.completed, samples=result.samples, diverged_at=result.diverged_at,
        interrupted=result.interrupted, error=result.error or "",
        loops_per_s=float(f"{result.loops_per_s:.6g}"), status=result.status,
        status_line=result.status_line(),
        losses={loss.topic: loss.lost for loss in result.losses},
        accounted_topics=list(result.accounted),
        violated_conditions=[c.describe() for c in result.conditions if not c.holds])
    if result.metrics is not None:  # RunMetrics' fields are the schema's (test_report)
        summary.update(cast(SummaryRecord, result.metrics.as_dict()))
    return summary


def summary_metadata(result: RunResult) -> dict[str, str]:
    """``hydro_summary`` as MCAP metadata: :func:`summary_record` and each node's report."""
    entries = encode(summary_record(result))
    for node, report in result.reports.items():
        entries[REPORT_PREFIX + node] = json.dumps(report, sort_keys=True)
    return entries


def _provenance() -> tuple[str, str, dict[str, str]]:
    """(git revision of this checkout, Python version, key packages' versions)."""
    from importlib import metadata

    root = Path(__file__).resolve().parents[3]
    try:
        revision = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty",
                                   "--abbrev=40"], capture_output=True, text=True,
                                  timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        revision = ""
    versions = {}
    for dist in ("ros-jazzy-rclpy", "numpy", "mcap", "hydro_plant", "hydro_controller",
                 "hydro_observer", "hydro_node_common", "hydro_msgs_py", "hydro_bringup"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = "not installed"
    return revision or "unknown", sys.version.split()[0], versions


def provenance() -> dict[str, str]:
    """What made the run, as ``hydro_run``'s entries: git revision, Python, key packages."""
    revision, python, packages = _provenance()
    return {"git_revision": revision, "python": python, "packages": json.dumps(packages)}


DISABLED = "(disabled)"
"""The plant's recovery sender for a trip cleared by disabling the watchdog (timeout 0)."""


def _ints(value: str | None) -> list[int]:
    try:
        return [int(v) for v in (value or "").split()]
    except ValueError:
        return []


@dataclass(frozen=True)
class WatchdogTrip:
    """One trip of the plant's command watchdog."""

    trip: int  # the sample from which the fail-safe current applied
    fed: int | None  # the sample of the last fresh command before it (None: not reported)
    recovered: int | None  # the sample at which a fresh command cleared it (None: never)
    sender: str  # who sent that last fresh command ('none': no command before the trip)
    resumed_by: str  # who sent the command that cleared it ('' when none did)

    def describe(self, te: float) -> str:
        """The trip in one sentence: a hang (the same controller answered again), a handover
        (another one did), or commands that never came back."""
        trip = (f"the watchdog tripped at sample {self.trip} (t = {self.trip * te:.6g} s) and "
                "applied the fail-safe current")
        if self.sender == "none" or self.fed is None:
            who = "no command came" if self.sender == "none" else "the commands stopped"
            until = (f" until sample {self.recovered}" if self.recovered is not None
                     else " to the end of the run")
            return f"{who}: {trip}{until}"
        stopped = (f"{self.sender} stopped answering at sample {self.fed} "
                   f"(t = {self.fed * te:.6g} s)")
        if self.recovered is None:
            return f"{stopped}: {trip} to the end of the run"
        lasted = (self.recovered - self.fed) * te
        if self.resumed_by == DISABLED:
            return f"{stopped}: {trip} until the watchdog was disabled at sample {self.recovered}"
        if self.resumed_by in ("", self.sender):
            return (f"hang or lost link: {stopped} for {lasted:.4g} s: {trip} until sample "
                    f"{self.recovered}")
        return (f"{stopped}: {trip} until {self.resumed_by} commanded at sample "
                f"{self.recovered}, {lasted:.4g} s later")


def watchdog_trips(report: Mapping[str, str]) -> list[WatchdogTrip]:
    """The trips in a plant report (hydro_plant.watchdog.CommandWatchdog.report and the
    plant's ``watchdog_trip_senders``/``watchdog_recovery_senders``); a report that only
    counts them (``watchdog_trips``, the composed rig) gives trips of unknown samples (-1)."""
    trips = _ints(report.get("watchdog_trip_samples"))
    fed = _ints(report.get("watchdog_fed_samples"))
    recovered = _ints(report.get("watchdog_recovered_samples"))
    senders = (report.get("watchdog_trip_senders") or "").split()
    resumed = (report.get("watchdog_recovery_senders") or "").split()
    if not trips:
        count = _ints(report.get("watchdog_trips"))
        return [WatchdogTrip(-1, None, None, "?", "")] * (count[0] if count else 0)
    return [WatchdogTrip(k, fed[i] if i < len(fed) else None,
                         recovered[i] if i < len(recovered) else None,
                         senders[i] if i < len(senders) else "?",
                         resumed[i] if i < len(resumed) else "")
            for i, k in enumerate(trips)]


def foreign_transitions(report: Mapping[str, str]) -> list[str]:
    """The plant's ``foreign_transition_samples`` (``node:state:sample`` each; 'none'), as
    sentences: a controller taken out of 'active' by a lifecycle call from outside the rig."""
    found = []
    for item in (report.get("foreign_transition_samples") or "none").split():
        node, _, rest = item.partition(":")
        state, _, sample = rest.rpartition(":")
        if item != "none" and node and state and sample.isdigit():
            found.append(f"{node} was made {state} at sample {sample} by a lifecycle call "
                         "from outside the rig (not hydro switch or the runner)")
    return found


def loop_events(report: Mapping[str, str], te: float) -> list[str]:
    """The events of a plant report that cut the loop off or forged its commands, each a
    clause of the run's status line: every lifecycle change from outside the rig, every
    watchdog trip (a hang named as one) and the commands refused as stamped for samples not
    yet measured, with their senders."""
    trips = watchdog_trips(report)
    unplaced = sum(trip.trip < 0 for trip in trips)
    events = foreign_transitions(report)
    events += [trip.describe(te) for trip in trips if trip.trip >= 0]
    if unplaced:
        events.append(f"the watchdog tripped {unplaced} time{'s' * (unplaced != 1)} and "
                      "applied the fail-safe current")
    future = parse_senders(report.get("future_senders", ""))
    try:
        count = int(report.get("future_commands", 0))
    except ValueError:
        count = 0
    if count or future:
        named = ", ".join(f"{n} from {s}" for s, n in future.items())
        n = max(count, sum(future.values()))
        events.append(f"refused {n} command{'s' * (n != 1)} stamped for samples the plant "
                      "had not measured (a forged stamp)"
                      + (f": {named}" if named else ""))
    return events


def _ms(value: float) -> str:
    return f"{value * 1e3:.4g} ms"


def where_measured(result: Any) -> str:
    """Where the run's command latency was measured: the plant's own clock in realtime across
    processes, else the recorder's receipts."""
    return ", at the plant" if reported_latency(result.reports.get(PLANT, {})) \
        else ", at the recorder"


def format_summary(result: Any) -> str:
    """The one-screen summary of a graph run (a hydro_bringup.rig.verdict.RunResult)."""
    r = result
    where = "three processes" if r.processes else "one process"
    where = "composed, one compiled loop" if getattr(r, "composed", False) else where
    where = "two processes, observer + controller paired" if r.paired else where
    where += f", SCHED_FIFO {r.rt_priority}" if r.rt_priority else ""
    where += f", {r.kept_awake} CPUs kept awake" if r.kept_awake else ""
    where += f", namespace {r.namespace}" if r.namespace else ""
    lines = [f"hydro run: {r.config} -> {r.bag or '(no bag)'} ({r.timing}, {where})"]
    lines.append(
        f"  samples       {r.completed} / {r.samples} (Te = {r.te:g} s, "
        f"{r.completed * r.te:.4g} s simulated) in {r.wall_s:.3g} s: {r.loops_per_s:.0f} "
        f"loops/s, real-time factor {r.realtime_factor:.3g}; start-up {r.setup_s:.2f} s")
    if r.compile_s > 0:
        lines.append(f"  compile       {r.compile_s:.2f} s, before start-up: " + (
            "the loop compiled (numba; cached on disk for the next runs)" if r.compiled_now
            else "the compiled loop loaded from numba's disk cache"))
    m = r.metrics
    if m is not None:
        settle = "not settled" if math.isnan(m.settling_time_2pct) \
            else f"{m.settling_time_2pct:.4g} s"
        lines += [
            f"  final error   x3 - x3ref = {m.final_position - r.x3_ref:+.4e} m "
            f"(x3 = {m.final_position:.6g} m, x3ref = {r.x3_ref:g} m)",
            f"  settling 2 %  {settle}; overshoot {m.overshoot_pct:.3g} %; steady-state error "
            f"{m.steady_state_error:+.3e} m",
            f"  current       peak {m.peak_current * 1e3:.4g} mA, rms "
            f"{m.rms_current * 1e3:.4g} mA; saturated {r.counter(PLANT, 'saturated')} samples "
            f"({_ms(m.time_in_saturation)})",
        ]
    lines.append(
        f"  guards        plant {r.counter(PLANT, 'guards')}, observer "
        f"{r.counter(OBSERVER, 'guards')}, controller {r.counter(CONTROLLER, 'guards')}")
    lines.append(
        f"  commands      stale {r.counter(PLANT, 'stale_commands')}, rejected non-finite "
        f"{r.counter(PLANT, 'rejected_commands')}, late {r.counter(PLANT, 'late_commands')}, "
        f"missing {r.counter(PLANT, 'missing_commands')}"
        + (f", plant overruns {r.counter(PLANT, 'overruns')}" if r.timing == "realtime" else "")
        + "; bad messages "
        + ", ".join(f"{n.removeprefix('hydro_')} {r.counter(n, 'bad_messages')}"
                    for n in (PLANT, OBSERVER, CONTROLLER)))
    latency = r.latency_s
    if r.timing == "realtime" and latency:
        lines.append(
            f"  latency       command k after measurement k{where_measured(r)}: p50 "
            f"{_ms(latency['p50'])}, p99 {_ms(latency['p99'])}, max {_ms(latency['max'])}")
    for node, report in sorted(r.reports.items()):
        if report.get("handover_sample"):
            lines.append(
                f"  handover      {node} active from sample {report['handover_sample']}: jump "
                f"{float(report['handover_jump']) * 1e3:+.4g} mA, its law's own step "
                f"{float(report['handover_law_step']) * 1e3:+.4g} mA")
    foreign = r.counter(PLANT, "foreign_commands")
    rogues = r.reports.get(PLANT, {}).get("rogue_publishers", "none")
    if foreign or rogues != "none":
        lines.append(f"  arbitration   refused {foreign} commands of unannounced senders; rogue "
                     f"publishers: {rogues}")
    for i, event in enumerate(r.events):  # what cut the loop off (loop_events)
        lines.append(f"  {'events' if i == 0 else '':<14}{event}")
    if r.faults != "faults: off":
        lines.append(f"  faults        {r.faults.removeprefix('faults: ')}; dropped "
                     f"{r.counter(PLANT, 'dropped_samples')} samples")
    violated = [c for c in r.conditions if not c.holds]
    if violated:
        lines.append(f"  conditions    {len(violated)} of {len(r.conditions)} VIOLATED:")
        lines += [f"                {c.describe()}" for c in violated]
    elif r.conditions:
        lines.append(f"  conditions    all {len(r.conditions)} of the paper's gain conditions hold")
    if r.accounted:
        lost = sum(loss.lost for loss in r.losses)
        lines.append(f"  recorded      {len(r.accounted)} topic{'s' * (len(r.accounted) != 1)} "
                     "checked for every sample: "
                     + (f"{lost} samples missing" if lost else "none missing"))
    lines.append(f"  status        {r.status_line()}")
    if r.log_dir is not None:
        lines.append(f"  node logs     {r.log_dir}")
    return "\n".join(lines)
