"""The runner reports the loop latency it measured at the recorder (hydro bench prints it)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hydro_bringup.running.graph import GraphRunner

CONFIG = Path(__file__).resolve().parents[3] / "config" / "fig7.yaml"


def test_latency_percentiles_are_measured(tmp_path: Path, ros_context: Any) -> None:
    with GraphRunner(CONFIG, None, duration=0.004, context=ros_context) as graph:
        result = graph.run()
    assert result.ok, result.error
    lat = result.latency_s
    # Every sample's command comes after its measurement, and a loop at ~1-5 k loops/s takes
    # well under a second: ordered percentiles between 0 and 1 s.
    assert 0.0 < lat["p50"] <= lat["p99"] <= lat["max"] < 1.0
    # The loop is sequential: sample k's latency lies inside its own period, so the whole run
    # takes at least the sum of the latencies, more than samples/2 times the median.
    assert result.wall_s >= lat["p50"] * (result.completed - 1) / 2


def test_a_realtime_summary_shows_the_command_latency() -> None:
    """The issue's bound (p99 < 1 ms at 1 kHz) is read off the summary of a realtime run; a
    lockstep run waits for each command, so its latency is no timing figure and not shown."""
    from hydro_bringup.rig.verdict import RunResult, format_summary

    def summary(timing: str) -> str:
        result = RunResult(CONFIG.with_name("fig5.yaml"), None, timing, True, 1000, 1000, 1.0,
                           0.1, 1e-3, 0.2)
        result.latency_s = {"p50": 2.5e-4, "p99": 6.25e-4, "max": 1.2e-2}
        return format_summary(result)

    assert ("  latency       command k after measurement k, at the recorder: p50 0.25 ms, "
            "p99 0.625 ms, max 12 ms") in summary("realtime").splitlines()
    assert "latency" not in summary("lockstep")


def test_a_realtime_run_takes_the_latency_the_plant_measured(
    tmp_path: Path, ros_context: Any
) -> None:
    """In realtime the plant times each sample's round trip on its own clock and reports it;
    the run's latency is that (the recorder's receipts are a fourth party's)."""
    from hydro_bringup.closed_loop.scenario import PLANT
    from hydro_plant.pacing import reported_latency

    with GraphRunner(CONFIG.with_name("fig5.yaml"), None, duration=0.1, timing="realtime",
                     params={"Te": 0.005, "u_max": 0.01}, context=ros_context) as graph:
        result = graph.run()
    assert result.error is None, result.error
    report = result.reports[PLANT]
    assert 0 < int(report["latency_samples"]) <= result.completed
    assert result.latency_s == reported_latency(report)
    lat = result.latency_s
    assert 0.0 < lat["p50"] <= lat["p99"] <= lat["max"] < 1.0
