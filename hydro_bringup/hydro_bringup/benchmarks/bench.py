"""``hydro bench``: the rig's speed figures, measured in one run on one machine.

Prints a table and writes JSON: every layout in lockstep and realtime, the recorder, the bag,
the cost curve of namespaced rigs and the direct engine, each ROS figure beside its rclpy
floor. What each row is and what limits it: docs/performance.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydro_bringup.benchmarks.bench_composed import composed_lockstep, composed_realtime
from hydro_bringup.benchmarks.bench_engine import bench_engine
from hydro_bringup.benchmarks.bench_floor import TOPOLOGIES, measure_floor
from hydro_bringup.benchmarks.bench_rigs import cost_point
from hydro_bringup.benchmarks.bench_sweep import bench_sweep
from hydro_bringup.cli_support import (
    EXIT_FAILED,
    EXIT_OK,
    Subcommand,
    positive_float,
    positive_int,
    usage_error,
)
from hydro_bringup.closed_loop.scenario import PLANT
from hydro_bringup.closed_loop.strict import load_scenario
from hydro_bringup.running.graph import RunResult, run_graph
from hydro_msgs_py import topics
from hydro_msgs_py.bag import read_messages
from hydro_msgs_py.scenario import ScenarioError
from hydro_plant.params import ParameterError

REALTIME_PERIODS_S = (5e-3, 2e-3, 1e-3, 5e-4, 2e-4)  # the observer's Euler step diverges at 10 ms
# Realtime runs measure the transport, not the control: the paper's gains are tuned for
# Te = 20 us and diverge at 1-5 ms, so these runs use the full-state tanh law (no observer to
# blow up) with the valve saturated at its rating, which keeps the plant bounded at any rate.
REALTIME_CONFIG = Path(__file__).resolve().parents[3] / "config" / "fig5.yaml"
REALTIME_PARAMS = {"u_max": 0.01}


@dataclasses.dataclass(frozen=True)
class GraphFigures:
    """One lockstep graph run."""

    processes: bool
    paired: bool  # processes: the observer and the controller in one process
    samples: int
    loops_per_s: float
    recorded_messages: int
    lossless: bool  # every recorded rig topic holds one message per sample
    latency_us: dict[str, float]  # measurement -> command at the recorder: p50, p99, max
    recorder_messages_per_s: float
    bag_bytes_per_sim_s: float


@dataclasses.dataclass(frozen=True)
class RealtimeFigures:
    """One realtime run at a given sample period."""

    rate_hz: float
    paired: bool  # plant | observer + controller (running.observer_controller), else three
    rt_priority: int  # the SCHED_FIFO priority the rig ran at (0: the normal policy)
    samples: int
    missing: int  # samples whose command had not come by the next tick (late ones among them)
    missing_fraction: float
    plant_overruns: int  # samples the plant itself started behind its wall-clock schedule
    missed_fraction: float  # missing + overruns over the run's samples (the verdict's)
    held: bool  # RunResult.timing_held: the same definition as hydro run's status
    # measurement k sent to command k received, both at the plant (its own clock: the round
    # trip its deadline is kept on; hydro_plant.pacing.CommandLatency): p50, p99, max [us]
    latency_us: dict[str, float]


def _bag_size(bag: Path) -> int:
    return sum(f.stat().st_size for f in bag.glob("*.mcap"))


def _graph(config: Path, out: Path, duration: float, processes: bool, paired: bool = False
           ) -> GraphFigures:
    result = run_graph(config, out, duration=duration, processes=processes, paired=paired)
    _require(result)
    per_topic = Counter(m.topic for m in read_messages(out, topics=topics.ALL_TOPICS))
    messages = sum(per_topic.values())
    return GraphFigures(
        processes=processes,
        paired=paired,
        samples=result.completed,
        loops_per_s=result.loops_per_s,
        recorded_messages=messages,
        lossless=all(n == result.completed for n in per_topic.values()),
        latency_us={name: value * 1e6 for name, value in result.latency_s.items()},
        recorder_messages_per_s=messages / result.wall_s,
        bag_bytes_per_sim_s=_bag_size(out) / (result.completed * result.te),
    )


def _require(result: RunResult) -> None:
    if not result.ok:
        raise RuntimeError(f"benchmark run failed: {result.error}")


def _realtime(out: Path, period: float, duration: float, paired: bool = False,
              fifo: str = "auto") -> RealtimeFigures:
    result = run_graph(REALTIME_CONFIG, out, duration=duration, timing="realtime",
                       processes=True, paired=paired, fifo=fifo,
                       params={**REALTIME_PARAMS, "Te": period})
    if result.error is not None or result.diverged_at >= 0:
        raise RuntimeError(f"benchmark run failed: {result.error}")
    # The plant steps on the wall clock whether or not answers come; the samples the recorder
    # missed (best-effort QoS in realtime) are not the plant's: count from its own report.
    samples = result.counter(PLANT, "published")
    if samples == 0:
        raise RuntimeError(f"no final report from the plant at {1.0 / period:.0f} Hz")
    missing = result.counter(PLANT, "missing_commands")
    return RealtimeFigures(1.0 / period, paired, result.rt_priority, samples, missing,
                           missing / samples,
                           result.counter(PLANT, "overruns"),
                           result.missed / max(result.samples, 1), result.timing_held,
                           {name: value * 1e6 for name, value in result.latency_s.items()})


def run_bench(config: Path, work: Path, duration: float, batch_runs: int,
              realtime_duration: float, rigs: Sequence[int] = (1, 2, 4),
              composed_duration: float = 2.0, composed_realtime_s: float = 60.0
              ) -> dict[str, Any]:
    """Every figure, as one JSON-able dict."""
    # the realtime rows first, on a rested machine: after the throughput rows (both CPUs busy
    # for a minute) a VM's host takes time back as steal (docs/performance.md)
    composed_rt = composed_realtime(config, work / "composed_rt", composed_realtime_s)
    realtime = [_realtime(work / f"rt{i}", period, realtime_duration)
                for i, period in enumerate(REALTIME_PERIODS_S)]
    realtime_paired = [_realtime(work / f"rtp{i}", period, realtime_duration, paired=True)
                       for i, period in enumerate(REALTIME_PERIODS_S)]
    no_fifo = [_realtime(work / f"rtn{i}", 1e-3, realtime_duration, paired=p, fifo="off")
               for i, p in enumerate((False, True))]
    engine = bench_engine(config, runs=batch_runs, duration=0.5, single_duration=duration)
    swept = bench_sweep(config, runs=batch_runs, duration=0.5)
    composed = composed_lockstep(config, work / "composed", composed_duration)
    # each floor right after its graph rows: the ratio compares one moment of a shared machine
    one = _graph(config, work / "one", duration, processes=False)
    floor = [measure_floor(t, processes=False) for t in TOPOLOGIES]
    three = _graph(config, work / "three", duration, processes=True)
    paired = _graph(config, work / "paired", duration, processes=True, paired=True)
    floor += [measure_floor(t, processes=True) for t in TOPOLOGIES]
    held = [r.rate_hz for r in realtime if r.held]
    held_paired = [r.rate_hz for r in realtime_paired if r.held]
    curve = [cost_point(config, work / f"rigs{n}", duration, n) for n in rigs]
    return {
        "config": str(config),
        "engine": dataclasses.asdict(engine),
        "sweep": dataclasses.asdict(swept),
        "lockstep_one_process": dataclasses.asdict(one),
        "lockstep_three_processes": dataclasses.asdict(three),
        "lockstep_paired": dataclasses.asdict(paired),
        "ratio_to_engine": {
            "one_process": one.loops_per_s / engine.single_samples_per_s,
            "three_processes": three.loops_per_s / engine.single_samples_per_s,
            "paired": paired.loops_per_s / engine.single_samples_per_s,
        },
        "realtime_three_processes": [dataclasses.asdict(r) for r in realtime],
        "realtime_paired": [dataclasses.asdict(r) for r in realtime_paired],
        "realtime_no_fifo": [dataclasses.asdict(r) for r in no_fifo],
        "realtime_highest_rate_held_hz": max(held) if held else 0.0,
        "realtime_paired_highest_rate_held_hz": max(held_paired) if held_paired else 0.0,
        "cost_curve": [dataclasses.asdict(point) for point in curve],
        "rclpy_floor": [dataclasses.asdict(f) for f in floor],
        # one process: against 'rig' (the rig's topics, every one over DDS) and 'rig_tap'
        # (the same with the recorder's topics taken in-process, as the graph now does)
        "ratio_to_floor": {"one_process": one.loops_per_s / floor[0].loops_per_s,
                           "one_process_tap": one.loops_per_s / floor[1].loops_per_s,
                           "three_processes":
                               three.loops_per_s / floor[len(TOPOLOGIES)].loops_per_s,
                           "composed": composed.loops_per_s / floor[0].loops_per_s},
        "composed_lockstep": dataclasses.asdict(composed),
        "composed_realtime": dataclasses.asdict(composed_rt),
        "composed_ratio_to_engine": composed.loops_per_s / engine.single_samples_per_s,
    }


def format_table(figures: dict[str, Any]) -> str:
    """The figures for people, one line each."""
    e, one, three = (figures["engine"], figures["lockstep_one_process"],
                     figures["lockstep_three_processes"])
    ratio = figures["ratio_to_engine"]
    c, cr = figures["composed_lockstep"], figures["composed_realtime"]
    lines = [
        f"hydro bench: {figures['config']}",
        f"  engine, one run          {e['single_samples_per_s']:10.0f} samples/s "
        f"({e['single_sim_s_per_s']:.3f} sim-s/s), "
        f"{'compiled' if e['compiled'] else 'PYTHON CORES (numba unavailable or disabled)'}",
        f"  engine, compiled cores   {e['compiled_us_per_sample']:10.3f} us/sample, "
        f"first call {e['first_call_s']:.2f} s (compile or cache load)",
        f"  engine, Python cores     {e['python_us_per_sample']:10.3f} us/sample "
        f"({e['python_samples']} samples; compiled {e['compiled_speedup']:.0f} x faster)",
        f"  engine, batch {e['batch_runs']} x {e['batch_duration_s']} s  "
        f"{e['batch_wall_s']:8.2f} s wall ({e['batch_sim_s_per_s']:.1f} sim-s/s)",
        f"  plain loop of runs       {e['loop_sim_s_per_s']:10.3f} sim-s/s "
        f"(batch of {e['batch_runs']} would take {e['loop_wall_s_extrapolated']:.0f} s)",
        f"  sweep {figures['sweep']['runs']} x {figures['sweep']['duration_s']} s       "
        f"{figures['sweep']['sweep_wall_s']:8.2f} s wall on {figures['sweep']['workers']} "
        f"cores, plain loop of the same runs {figures['sweep']['plain_loop_wall_s']:.2f} s "
        f"(ratio {figures['sweep']['ratio']:.2f})",
        f"  lockstep, one process    {one['loops_per_s']:10.0f} loops/s "
        f"({ratio['one_process']:.3f} x engine), recording on",
        f"  lockstep, 3 processes    {three['loops_per_s']:10.0f} loops/s "
        f"({ratio['three_processes']:.3f} x engine), recording on",
        f"  lockstep, paired         {figures['lockstep_paired']['loops_per_s']:10.0f} loops/s "
        f"({ratio['paired']:.3f} x engine), plant | observer + controller",
        f"  composed, lockstep       {c['loops_per_s']:10.0f} loops/s "
        f"({figures['composed_ratio_to_engine']:.3f} x engine, "
        f"{figures['ratio_to_floor']['composed']:.1f} x the one-process floor), recording on: "
        f"{c['us_per_sample']:.2f} us/sample, of which the bag "
        f"{c['recording_us_per_sample']:.2f} ({c['no_bag_loops_per_s']:.0f} loops/s without), "
        f"{'no loss' if c['lossless'] else 'LOST MESSAGES'}, "
        f"{c['bag_bytes_per_sim_s'] / 1e6:.2f} MB per simulated s",
        f"  composed, realtime       {cr['rate_hz']:10.0f} Hz for {cr['wall_s']:.1f} s: "
        f"real-time factor {cr['realtime_factor']:.3f}, {cr['overruns']} overruns "
        f"({cr['overrun_fraction'] * 100:.3g} %; {'held' if cr['held'] else 'not held'})",
        f"  recorder                 {one['recorder_messages_per_s']:10.0f} msg/s, "
        f"{'no loss' if one['lossless'] else 'LOST MESSAGES'} "
        f"({one['recorded_messages']} messages), "
        f"{one['bag_bytes_per_sim_s'] / 1e6:.2f} MB per simulated s",
    ]
    for name, g in (("one process", one), ("3 processes", three),
                    ("paired", figures["lockstep_paired"])):
        lat = g["latency_us"]
        if lat:
            lines.append(f"  loop latency, {name:11s} p50 {lat['p50']:7.0f} us, "
                         f"p99 {lat['p99']:7.0f} us, max {lat['max']:7.0f} us")
    for r in [*figures["realtime_three_processes"], *figures["realtime_paired"],
              *figures["realtime_no_fifo"]]:
        layout = "paired " if r["paired"] else "3 proc."
        fifo = f"FIFO {r['rt_priority']}" if r["rt_priority"] else "no FIFO"
        lines.append(f"  realtime {r['rate_hz']:7.0f} Hz, {layout} {fifo:8s} "
                     f"{r['missing_fraction'] * 100:9.3f} % missing commands, "
                     f"{r['plant_overruns']} plant overruns "
                     f"({'held' if r['held'] else 'not held'}: "
                     f"{r['missed_fraction'] * 100:.3g} % missed)")
        lat = r["latency_us"]
        if lat:
            lines.append(f"    command latency          p50 {lat['p50']:7.0f} us, "
                         f"p99 {lat['p99']:7.0f} us, max {lat['max']:7.0f} us")
    lines.append(f"  realtime: highest rate held {figures['realtime_highest_rate_held_hz']:.0f} Hz"
                 f" (3 processes), {figures['realtime_paired_highest_rate_held_hz']:.0f} Hz "
                 "(paired)")
    if figures["cost_curve"]:
        lines.append("  cost curve (lockstep, one process per rig, recording on):")
        lines.append("    rigs  aggregate loops/s  per rig mean   min  overlap  max RSS  total")
    for c in figures["cost_curve"]:
        lines.append(f"    {c['rigs']:4d}  {c['aggregate_loops_per_s']:17.0f}  "
                     f"{c['mean_loops_per_s']:12.0f} {c['min_loops_per_s']:5.0f}  "
                     f"{c['overlap']:7.2f}  {c['max_rss_mb']:3.0f} MiB  "
                     f"{c['total_rss_mb']:3.0f} MiB")
    lines.append("  rclpy floor (the rig's topics, QoS and messages, no work; bench_floor):")
    for f in figures["rclpy_floor"]:
        lat = f["latency_us"]
        where = "processes" if f["processes"] else "1 process"
        lines.append(f"    {f['topology']:16s} {where:9s} {f['loops_per_s']:8.0f} loops/s "
                     f"({f['publishes_per_sample']} pub., {f['deliveries_per_sample']:2d} "
                     f"deliveries), round trip p50 {lat['p50']:5.0f} us, p99 {lat['p99']:6.0f} us")
    ratio = figures["ratio_to_floor"]
    lines.append(f"  lockstep as a fraction of the rig floor: one process "
                 f"{ratio['one_process']:.2f} (of rig_tap {ratio['one_process_tap']:.2f}), "
                 f"processes {ratio['three_processes']:.2f}")
    return "\n".join(lines)


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=Path("config/fig7.yaml"))
    parser.add_argument("--duration", type=positive_float, default=0.1,
                        help="simulated seconds of each lockstep run (default 0.1)")
    parser.add_argument("--batch-runs", type=positive_int, default=1000)
    parser.add_argument("--realtime-duration", type=positive_float, default=2.0,
                        help="wall seconds of each realtime run (default 2)")
    parser.add_argument("--rigs", type=_rig_counts, default=(1, 2, 4), metavar="N,N,...",
                        help="rig counts of the cost curve (default 1,2,4; '' for none)")
    parser.add_argument("--composed-duration", type=positive_float, default=2.0,
                        help="simulated seconds of the composed lockstep run (default 2)")
    parser.add_argument("--composed-realtime", type=positive_float, default=60.0,
                        metavar="SECONDS",
                        help="wall seconds of the composed realtime run at the config's Te "
                        "(default 60)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")


def _rig_counts(text: str) -> tuple[int, ...]:
    """'1,2,4' -> (1, 2, 4); '' -> ()."""
    try:
        counts = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected N,N,... (positive integers); got {text!r}") from None
    if any(n < 1 for n in counts):
        raise argparse.ArgumentTypeError(f"rig counts must be >= 1; got {text!r}")
    return counts


def bench(args: argparse.Namespace) -> int:
    try:
        load_scenario(args.config, args.duration)
    except (ScenarioError, ParameterError) as exc:
        return usage_error(f"bench: {exc}" if isinstance(exc, ScenarioError)
                           else f"bench: {args.config}: {exc}")
    if args.json is not None and (args.json.is_dir() or not args.json.absolute().parent.is_dir()):
        return usage_error(f"bench: --json {args.json}: not a file in an existing directory")
    with tempfile.TemporaryDirectory(prefix="hydro-bench-") as work:
        try:
            figures = run_bench(args.config, Path(work), args.duration, args.batch_runs,
                                args.realtime_duration, args.rigs, args.composed_duration,
                                args.composed_realtime)
        except RuntimeError as exc:
            print(f"hydro bench: {exc}", file=sys.stderr)
            return EXIT_FAILED
    print(format_table(figures))
    text = json.dumps(figures, indent=2)
    if args.json is not None:
        args.json.write_text(text + "\n")
    print(text)
    return EXIT_OK


SUBCOMMAND = Subcommand("bench", "measure the rig's speed (table and JSON)", _arguments, bench)
