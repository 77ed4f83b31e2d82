"""The one-screen summary that ``hydro run`` and ``hydro record`` print after a graph run."""

from __future__ import annotations

import math
from typing import Any

from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT
from hydro_plant.pacing import reported_latency


def _ms(value: float) -> str:
    return f"{value * 1e3:.4g} ms"


def where_measured(result: Any) -> str:
    """Where the run's command latency was measured: the plant's own clock in realtime across
    processes, else the recorder's receipts."""
    return ", at the plant" if reported_latency(result.reports.get(PLANT, {})) \
        else ", at the recorder"


def format_summary(result: Any) -> str:
    """The one-screen summary of a graph run (a hydro_bringup.running.result.RunResult)."""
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
    for i, event in enumerate(r.events):  # what cut the loop off (running.events)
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
