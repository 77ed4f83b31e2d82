"""Where a sweep's points run: in this process, on every core of this machine (worker processes
forked once the compiled loop is loaded, points in chunks), or on a Dask distributed cluster.
Each point's row depends on the point alone, so every way gives the same rows bit for bit."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from itertools import repeat
from typing import Any

from hydro_bringup.closed_loop import compiled_loop as compiled
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_bringup.evaluation.grid import Point
from hydro_bringup.evaluation.points import run_points

CHUNKS_PER_WORKER = 4
"""Chunks per worker: enough to even out unequal points, few enough to cost nothing."""

Rows = list[dict[str, Any]]


def chunks(points: Sequence[Point], count: int) -> list[list[Point]]:
    """``points`` in ``count`` consecutive chunks (fewer when there are fewer points)."""
    count = max(1, min(count, len(points)))
    size, extra = divmod(len(points), count)
    out, start = [], 0
    for i in range(count):
        end = start + size + (1 if i < extra else 0)
        out.append(list(points[start:end]))
        start = end
    return out


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else \
        (os.cpu_count() or 1)


def run_local(base: Scenario, points: Sequence[Point], workers: int | None = None) -> Rows:
    """Every point on ``workers`` processes (default: every core; 1: this process)."""
    workers = cores() if workers is None else workers
    if workers <= 1 or len(points) <= 1:
        return run_points(base, points)
    compiled.available()  # loaded (or compiled) here once: the forked workers inherit it
    context = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(workers, mp_context=context) as pool:
        parts = pool.map(run_points, repeat(base), chunks(points, workers * CHUNKS_PER_WORKER))
        return [row for part in parts for row in part]


def run_dask(address: str, base: Scenario, points: Sequence[Point]) -> Rows:
    """Every point on the Dask distributed cluster whose scheduler is at ``address``
    ('tcp://host:8786'; the workers need this project installed), in chunks per worker.

    Raises:
        OSError: the scheduler cannot be reached (distributed's own error, one line).
    """
    from distributed import Client

    with Client(address, timeout="30s") as client:
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        shared = client.scatter(base, broadcast=True)
        futures = [client.submit(run_points, shared, part, pure=False)
                   for part in chunks(points, workers * CHUNKS_PER_WORKER)]
        parts = client.gather(futures)
    return [row for part in parts for row in part]
