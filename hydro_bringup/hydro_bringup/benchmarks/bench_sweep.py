"""Speed of hydro sweep beside a plain loop of single compiled runs of the same points, measured
one after the other in one process (docs/performance.md; compare within one run only)."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_bringup.evaluation import distribute, grid, points


@dataclasses.dataclass(frozen=True)
class SweepFigures:
    """Wall seconds of ``runs`` points of ``duration`` each way, and their ratio."""

    runs: int
    duration_s: float
    workers: int
    plain_loop_wall_s: float  # simulate() once per point, one after the other
    sweep_wall_s: float  # distribute.run_local: every core, metrics and classes included
    ratio: float  # sweep / plain loop


def bench_sweep(config: Path, runs: int = 1000, duration: float = 0.5,
                workers: int | None = None) -> SweepFigures:
    """Both over a dk_l grid of ``runs`` points from 0 to 50000 N/m (the bench's batch)."""
    base = Scenario.from_file(config, duration=duration)
    chosen = grid.grid({"dk_l": [float(v) for v in np.linspace(0.0, 50000.0, runs)]})
    simulate(points.scenario_at(base, chosen[0]))  # the compiled loop loaded before either
    start = time.perf_counter()
    for point in chosen:
        simulate(points.scenario_at(base, point))
    plain = time.perf_counter() - start
    start = time.perf_counter()
    distribute.run_local(base, chosen, workers)
    swept = time.perf_counter() - start
    return SweepFigures(runs, duration, workers or distribute.cores(), plain, swept,
                        swept / plain)
