"""The runner reports the loop latency it measured at the recorder (hydro bench prints it)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hydro_bringup.running.graph import GraphRunner

CONFIG = Path(__file__).resolve().parents[2] / "config" / "fig7.yaml"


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
