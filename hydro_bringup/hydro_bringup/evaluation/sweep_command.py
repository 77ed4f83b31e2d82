"""``hydro sweep``: a grid or Monte-Carlo over a scenario's parameters on the compiled engine,
on every core or a Dask cluster; a table (CSV, JSON), heat maps and each point classified
(docs/analysis.md, Sweep)."""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from hydro_bringup.cli_support import (
    EXIT_OK,
    Subcommand,
    describe,
    positive_float,
    positive_int,
    usage_error,
)


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", type=Path, nargs="?", default=Path("fig7"),
                        help="the base scenario (default fig7)")
    parser.add_argument("--axis", action="append", default=[], metavar="NAME=VALUES",
                        help="a swept parameter: d, dk_l, x3_ref, B_scale, Ps_scale, "
                        "noise_std, quantization, seed, or a gain of the controller (W, W1, "
                        "...); VALUES v1,v2,... or lo:hi:n (repeatable)")
    parser.add_argument("--samples", type=positive_int, default=None, metavar="N",
                        help="Monte-Carlo: N points uniform within each axis' range "
                        "(default: the grid of every combination)")
    parser.add_argument("--seed", type=int, default=0, help="the Monte-Carlo draw's seed")
    parser.add_argument("--duration", type=positive_float, default=0.5,
                        help="simulated seconds per point (default 0.5)")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="processes on this machine (default: every core)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run on the Dask distributed cluster of this scheduler "
                        "(tcp://host:8786) instead of this machine")
    parser.add_argument("--out", type=Path, default=Path("sweep"),
                        help="directory for sweep.csv, sweep.json and the heat maps")


def _plain(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def write_table(rows: list[dict[str, Any]], out: Path) -> None:
    """sweep.csv and sweep.json (a non-finite number as an empty cell / null)."""
    with (out / "sweep.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows({k: "" if _plain(v) is None else v for k, v in r.items()}
                         for r in rows)
    (out / "sweep.json").write_text(json.dumps(
        [{k: _plain(v) for k, v in r.items()} for r in rows], indent=1) + "\n")


def sweep(args: argparse.Namespace) -> int:
    from hydro_bringup.closed_loop.scenario_files import resolve_scenario
    from hydro_bringup.closed_loop.strict import load_scenario
    from hydro_bringup.evaluation import distribute, grid, heatmaps, points
    from hydro_msgs_py.scenario import ScenarioError
    from hydro_plant.params import ParameterError

    try:
        axes = dict(grid.parse_axis(text) for text in args.axis)
        if not axes:
            raise ValueError("sweep: give at least one --axis NAME=VALUES")
        base = load_scenario(resolve_scenario(args.config), args.duration)
        chosen = grid.monte_carlo(axes, args.samples, args.seed) if args.samples \
            else grid.grid(axes)
        points.scenario_at(base, chosen[0])  # a bad name or value: refused before the run
        args.out.mkdir(parents=True, exist_ok=True)
    except (ScenarioError, ParameterError, ValueError, OSError) as exc:
        return usage_error(f"sweep: {describe(exc)}")
    start = time.perf_counter()
    if args.scheduler is not None:
        try:
            rows = distribute.run_dask(args.scheduler, base, chosen)
        except OSError as exc:
            return usage_error(f"sweep: --scheduler {args.scheduler}: {describe(exc)}")
    else:
        rows = distribute.run_local(base, chosen, args.workers)
    wall = time.perf_counter() - start
    write_table(rows, args.out)
    maps = heatmaps.heat_maps(rows, list(axes), args.out)
    counts = {o: sum(r["outcome"] == o for r in rows) for o in heatmaps.OUTCOMES}
    infeasible = sum(not r["feasible"] for r in rows)
    print(f"hydro sweep: {len(rows)} points x {args.duration:g} s in {wall:.2f} s "
          f"({'dask ' + args.scheduler if args.scheduler else 'local'}): "
          + ", ".join(f"{n} {o}" for o, n in counts.items())
          + f"; {infeasible} physically infeasible", file=sys.stderr)
    print(f"hydro sweep: {args.out}/sweep.csv, sweep.json, {len(maps)} heat maps")
    return EXIT_OK


SUBCOMMAND = Subcommand("sweep", "map where a controller holds: a grid or Monte-Carlo over the "
                        "scenario's parameters, on every core or a Dask cluster", _arguments,
                        sweep)
