"""Speed of the direct engine: one run, a batch of runs, and a plain loop of single runs, all on
the compiled cores, beside one run of the Python cores (the reference, compiled=False) and the
first call's cost (compiling, or loading the cached compiled loop), all measured in one process
so the figures compare (timings here are noisy: compare within one run of this script, never
across machines)."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from hydro_bringup.closed_loop import compiled_loop as compiled
from hydro_bringup.closed_loop.engine import simulate, sweep
from hydro_bringup.closed_loop.scenario import Scenario


@dataclasses.dataclass(frozen=True)
class EngineFigures:
    """Simulated seconds per wall second, and the batch's wall time."""

    single_sim_s_per_s: float
    single_samples_per_s: float
    batch_runs: int
    batch_duration_s: float
    batch_wall_s: float
    batch_sim_s_per_s: float
    loop_runs_measured: int
    loop_sim_s_per_s: float
    loop_wall_s_extrapolated: float
    compiled: bool  # whether the compiled cores ran (numba present, HYDRO_COMPILED not 0)
    first_call_s: float  # the first compiled run: numba's import and compile or cache load
    compiled_us_per_sample: float
    python_us_per_sample: float  # the Python cores over python_samples samples
    python_samples: int
    compiled_speedup: float  # python_us_per_sample / compiled_us_per_sample


def _timed(scenario: Scenario, shape: tuple[int, ...] = (), fast: bool = True) -> float:
    start = time.perf_counter()
    simulate(scenario, shape, compiled=fast)
    return time.perf_counter() - start


def bench_engine(config: Path, runs: int = 1000, duration: float = 0.5,
                 single_duration: float = 0.5, loop_runs: int = 3,
                 python_duration: float = 0.05, compiled_duration: float = 1.0) -> EngineFigures:
    """Time one run of `single_duration`, a batch of `runs` x `duration` (a sweep of dk_l over
    0..50000 N/m) and a plain loop of `loop_runs` single runs of `duration`, extrapolated to
    `runs`; the first call before them, the compiled cores over `compiled_duration` (long
    enough that a call's fixed cost, ~0.1 ms, does not count) and the Python cores over
    `python_duration`."""
    first = _timed(Scenario.from_file(config, duration=0.001))
    single = Scenario.from_file(config, duration=single_duration)
    wall_single = _timed(single)
    long = Scenario.from_file(config, duration=compiled_duration)
    compiled_us = _timed(long) / long.samples * 1e6
    python = Scenario.from_file(config, duration=python_duration)
    python_us = _timed(python, fast=False) / python.samples * 1e6
    base = Scenario.from_file(config, duration=duration)
    batch, shape = sweep(base, dk_l=np.linspace(0.0, 50000.0, runs))
    wall_batch = _timed(batch, shape)
    wall_loop = 0.0
    for dk in np.linspace(0.0, 50000.0, loop_runs):
        wall_loop += _timed(dataclasses.replace(
            base, plant=dataclasses.replace(base.plant, dk_l=float(dk))))
    return EngineFigures(
        single_sim_s_per_s=single_duration / wall_single,
        single_samples_per_s=single.samples / wall_single,
        batch_runs=runs,
        batch_duration_s=duration,
        batch_wall_s=wall_batch,
        batch_sim_s_per_s=runs * duration / wall_batch,
        loop_runs_measured=loop_runs,
        loop_sim_s_per_s=loop_runs * duration / wall_loop,
        loop_wall_s_extrapolated=wall_loop / loop_runs * runs,
        compiled=compiled.available(),
        first_call_s=first,
        compiled_us_per_sample=compiled_us,
        python_us_per_sample=python_us,
        python_samples=python.samples,
        compiled_speedup=python_us / compiled_us,
    )
