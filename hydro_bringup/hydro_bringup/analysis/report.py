"""``hydro report BAG... [--out DIR]``: metrics, plots and a Markdown report of recorded runs.

One bag: OUT/metrics.json, OUT/report.md and the plots; several: one folder per run and a
comparison in OUT. ``--engine CONFIG`` adds a direct-engine run. Exit 0; 2 with one line on
stderr. The files and the metrics: docs/analysis.md, "Reading a report", "Metric definitions".
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hydro_bringup.analysis import plots
from hydro_bringup.analysis.bagdata import DataError, RunData, load_bag
from hydro_bringup.analysis.engine_runs import run_engine
from hydro_bringup.analysis.metrics import (
    PA_PER_BAR,
    current_metrics,
    observer_metrics,
    run_metrics,
    tail_variation,
)
from hydro_bringup.cli_support import Subcommand, check_new_directory, finite_float, positive_float

DEFAULT_TAIL = 0.1
HELP = "metrics, plots and a Markdown report of recorded runs"
"""One-line help of ``hydro report``."""

# (key, label, unit, scale to the shown unit, format)
RUN_ROWS: tuple[tuple[str, str, str, float, str], ...] = (
    ("steady_state_error", "steady-state error", "mm", 1e3, ".4g"),
    ("settling_time_2pct", "settling time (2 %)", "ms", 1e3, ".4g"),
    ("settling_time_5pct", "settling time (5 %)", "ms", 1e3, ".4g"),
    ("overshoot_pct", "overshoot", "%", 1.0, ".3g"),
    ("rms_current", "RMS current", "mA", 1e3, ".4g"),
    ("peak_current", "peak current", "mA", 1e3, ".4g"),
    ("chattering_index", "chattering index", "-", 1.0, ".3g"),
    ("time_in_saturation", "time in saturation (valve clips)", "ms", 1e3, ".4g"),
    ("time_at_rating", "time at the rating (abs(u) = u_max)", "ms", 1e3, ".4g"),
    ("final_position", "final position", "cm", 1e2, ".5g"),
)
OBSERVER_ROWS: tuple[tuple[str, str, str, float, str], ...] = (
    ("position_error_mean_abs", "mean abs(z3 - x3), tail", "mm", 1e3, ".3g"),
    ("position_error_max_abs", "max abs(z3 - x3), tail", "mm", 1e3, ".3g"),
    ("position_error_max_abs_run", "max abs(z3 - x3), run", "mm", 1e3, ".3g"),
    ("velocity_error_mean", "mean z~2 - x2, tail", "m/s", 1.0, ".4g"),
    ("pressure_error_mean_bar", "mean z~1 - x1, tail", "bar", 1.0, ".4g"),
)

# (key in metrics.json "tail_variation", label, unit, scale to the shown unit)
TAIL_SIGNALS: tuple[tuple[str, str, str, float], ...] = (
    ("u", "u commanded", "mA", 1e3),
    ("x3", "x3 - x3ref", "um", 1e6),
    ("z3", "z3 (estimate)", "mm", 1e3),
    ("z~2", "z~2 (estimate)", "m/s", 1.0),
    ("z~1", "z~1 (estimate)", "bar", 1.0 / PA_PER_BAR),
)


class ReportError(RuntimeError):
    """Something the report cannot do; one line."""


def _finite_or_none(value: Any) -> Any:
    """JSON has no NaN: NaN and infinities become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    return value


def run_summary(run: RunData, tail: float = DEFAULT_TAIL) -> dict[str, Any]:
    """Every figure of one run, as the metrics.json object (NaN as null)."""
    u = run.u if run.u is not None else np.full(run.samples, np.nan)
    m = run_metrics(
        run.t, run.position, u, run.x3_ref, run.te, run.saturated_samples or 0, tail
    ).as_dict()
    metrics: dict[str, float | None] = dict(m)
    if run.saturated_samples is None:
        metrics["time_in_saturation"] = None
    # With the anti-windup the law limits its own command, so the valve never clips: the time
    # the command sits at the rating tells how long the current was limited.
    metrics["time_at_rating"] = (None if run.u_max is None or run.u is None else
                                 float(np.count_nonzero(np.abs(run.u) >= run.u_max)) * run.te
                                 if run.u_max > 0 else 0.0)
    summary: dict[str, Any] = {
        "run": run.name,
        "source": run.source,
        "status": run.status.split(":")[0],
        "status_line": run.status,
        "samples": run.samples,
        "Te": run.te,
        "duration": run.samples * run.te,
        "x3_ref": run.x3_ref,
        "u_max": run.u_max,
        "variant": run.variant,
        "controller": run.controller,
        "state_source": run.state_source,
        "config_origin": run.config.origin,
        "tail_fraction": tail,
        "metrics": metrics,
        "saturated_samples": run.saturated_samples,
        "observer": None,
        "redrive": None,
        "guards": dict(run.guards),
        "missing_samples": dict(run.missing),
        "notes": list(run.notes),
        "controllers": [{"node": node, "from_sample": a, "to_sample": b, "from_s": a * run.te,
                         "to_s": (b + 1) * run.te} for node, a, b in run.controllers],
    }
    if run.z_hat is not None and run.has_truth:
        summary["observer"] = observer_metrics(run.x, run.z_hat, tail).as_dict()
    summary["tail_variation"] = tail_signals(run, tail)
    if run.u_redrive is not None:
        redrive = current_metrics(run.u_redrive, tail)
        if run.u is not None:
            redrive["max_abs_difference_to_recorded"] = float(np.max(np.abs(run.u_redrive - run.u)))
        summary["redrive"] = redrive
    return dict(_finite_or_none(summary))


def tail_signals(run: RunData, tail: float = DEFAULT_TAIL) -> dict[str, dict[str, float]]:
    """tail_variation of the commanded current, of x3 - x3ref and of each estimate [SI units]:
    the report never hides chattering behind a mean."""
    signals: dict[str, Any] = {"x3": run.position - run.x3_ref}
    if run.u is not None:
        signals["u"] = run.u
    if run.z_hat is not None:
        signals.update({"z3": run.z_hat[:, 2], "z~2": run.z_hat[:, 1], "z~1": run.z_hat[:, 0]})
    return {key: tail_variation(signals[key], tail) for key, *_ in TAIL_SIGNALS if key in signals}


def _tail_table(variation: dict[str, dict[str, float | None]]) -> list[str]:
    lines = ["| signal | unit | mean | peak to peak | step peak to peak | step RMS |",
             "|---|---|---:|---:|---:|---:|"]
    for key, label, unit, scale in TAIL_SIGNALS:
        if key in variation:
            v = variation[key]
            cells = [_fmt(v[k], scale, ".4g")
                     for k in ("mean", "peak_to_peak", "step_peak_to_peak", "step_rms")]
            lines.append(f"| {label} | {unit} | " + " | ".join(cells) + " |")
    return lines


def _fmt(value: Any, scale: float, spec: str) -> str:
    if value is None:
        return "n/a"
    return format(value * scale, spec)


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "run"


def _unique_names(runs: Sequence[RunData]) -> list[str]:
    names: list[str] = []
    for run in runs:
        base = _slug(run.name)
        name, i = base, 2
        while name in names:
            name, i = f"{base}_{i}", i + 1
        names.append(name)
    return names


def _table(
    rows: Sequence[tuple[str, str, str, float, str]],
    columns: Sequence[dict[str, Any] | None],
    headers: Sequence[str],
) -> list[str]:
    lines = [
        "| metric | unit | " + " | ".join(headers) + " |",
        "|---|---|" + "---:|" * len(headers),
    ]
    for key, label, unit, scale, spec in rows:
        cells = [_fmt(c.get(key) if c else None, scale, spec) for c in columns]
        lines.append(f"| {label} | {unit} | " + " | ".join(cells) + " |")
    return lines


def _run_markdown(summary: dict[str, Any], images: dict[str, Path], out: Path) -> str:
    u_max = summary["u_max"]
    saturation = "unknown" if u_max is None else ("off" if u_max == 0 else f"{u_max * 1e3:g} mA")
    lines = [
        f"# Run report: {summary['run']}",
        "",
        f"- status: {summary['status_line']}",
        f"- source: `{summary['source']}`",
        f"- samples: {summary['samples']} at Te = {summary['Te'] * 1e6:g} us "
        f"({summary['duration']:g} s)",
        f"- controller: {summary['controller']}, state source "
        f"{summary['state_source'] or 'unknown'}; x3ref = {summary['x3_ref'] * 100:g} cm; "
        f"valve saturation {saturation}",
        f"- configuration: {summary['config_origin']}",
        f"- tail window (steady state): last {summary['tail_fraction'] * 100:g} % of the run",
        "",
        "## Control",
        "",
        *_table(RUN_ROWS, [summary["metrics"]], ["value"]),
        "",
    ]
    if summary["observer"] is not None:
        lines += [
            "## Observer (estimate - truth)",
            "",
            *_table(OBSERVER_ROWS, [summary["observer"]], ["value"]),
            "",
        ]
    lines += [
        "## Steady state, sample to sample (tail)",
        "",
        "A mean can hide a band: the step columns are over s_k - s_(k-1) in the tail window.",
        "",
        *_tail_table(summary["tail_variation"]),
        "",
    ]
    if summary["redrive"] is not None:
        r = summary["redrive"]
        lines += [
            "## Redrive command (open loop, not applied to the plant)",
            "",
            f"- RMS {r['rms_current'] * 1e3:.4g} mA, peak {r['peak_current'] * 1e3:.4g} mA, "
            f"chattering index {r['chattering_index']:.3g}",
        ]
        if "max_abs_difference_to_recorded" in r:
            lines.append(
                f"- max abs(u_redrive - u_recorded) = "
                f"{r['max_abs_difference_to_recorded'] * 1e3:.4g} mA"
            )
        lines.append("")
    if summary["controllers"]:
        lines += ["## Controllers (who drove the valve)", "",
                  "| controller | samples | time [s] |", "|---|---|---|"]
        lines += [f"| {c['node']} | {c['from_sample']}-{c['to_sample']} | "
                  f"{c['from_s']:.6g}-{c['to_s']:.6g} |" for c in summary["controllers"]]
        lines.append("")
    guards = summary["guards"]
    lines += ["## Guards and event counters", ""]
    if guards:
        lines += [f"- {k}: {v}" for k, v in sorted(guards.items())]
    else:
        lines.append("- none recorded in the bag")
    lines.append("")
    if images:
        lines += ["## Plots", ""]
        for name, path in images.items():
            lines += [f"![{name}]({path.relative_to(out).as_posix()})", ""]
    if summary["notes"] or summary["missing_samples"]:
        lines += ["## Notes", ""]
        lines += [f"- {note}" for note in summary["notes"]]
        lines += [
            f"- {topic}: {n} samples missing (NaN)"
            for topic, n in summary["missing_samples"].items()
        ]
        lines.append("")
    return "\n".join(lines)


def _write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def report_run(
    run: RunData, out: Path, tail: float = DEFAULT_TAIL, with_plots: bool = True
) -> dict[str, Any]:
    """Write metrics.json, report.md and the plots of one run to ``out``; return the summary."""
    out.mkdir(parents=True, exist_ok=True)
    summary = run_summary(run, tail)
    images = plots.run_plots([run], out) if with_plots else {}
    _write_json(out / "metrics.json", summary)
    (out / "report.md").write_text(_run_markdown(summary, images, out), encoding="utf-8")
    return summary


def report_comparison(
    runs: Sequence[RunData], out: Path, tail: float = DEFAULT_TAIL, with_plots: bool = True
) -> list[dict[str, Any]]:
    """Per-run reports in out/<run>/ plus the comparison (table, overlaid plots) in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    names = _unique_names(runs)
    summaries = [
        report_run(run, out / name, tail, with_plots) for run, name in zip(runs, names, strict=True)
    ]
    images = plots.run_plots(runs, out, prefix="compare_") if with_plots else {}
    _write_json(out / "metrics.json", {"runs": summaries})
    headers = [s["run"] for s in summaries]
    lines = [
        "# Comparison of runs",
        "",
        "| run | source | controller | state source | samples | Te [us] |",
        "|---|---|---|---|---:|---:|",
    ]
    for name, s in zip(names, summaries, strict=True):
        lines.append(
            f"| [{s['run']}]({name}/report.md) | `{s['source']}` | {s['controller']} | "
            f"{s['state_source']} | {s['samples']} | {s['Te'] * 1e6:g} |"
        )
    lines += [
        "",
        "## Control",
        "",
        *_table(RUN_ROWS, [s["metrics"] for s in summaries], headers),
        "",
    ]
    if any(s["observer"] for s in summaries):
        lines += [
            "## Observer (estimate - truth)",
            "",
            *_table(OBSERVER_ROWS, [s["observer"] for s in summaries], headers),
            "",
        ]
    guard_keys = sorted({k for s in summaries for k in s["guards"]})
    if guard_keys:
        lines += [
            "## Guards and event counters",
            "",
            "| counter | " + " | ".join(headers) + " |",
            "|---|" + "---:|" * len(headers),
        ]
        for key in guard_keys:
            lines.append(
                f"| {key} | "
                + " | ".join(str(s["guards"].get(key, "n/a")) for s in summaries)
                + " |"
            )
        lines.append("")
    if len({s["Te"] for s in summaries}) > 1 or len({s["x3_ref"] for s in summaries}) > 1:
        lines += ["Note: the runs differ in Te or x3ref; compare with care.", ""]
    if images:
        lines += ["## Overlaid plots", ""]
        for name, path in images.items():
            lines += [f"![{name}]({path.relative_to(out).as_posix()})", ""]
    (out / "report.md").write_text("\n".join(lines), encoding="utf-8")
    return summaries


def make_report(
    runs: Sequence[RunData], out: Path, tail: float = DEFAULT_TAIL, with_plots: bool = True
) -> list[dict[str, Any]]:
    """One run: report_run; several: report_comparison."""
    if not runs:
        raise ReportError("no runs to report")
    if len(runs) == 1:
        return [report_run(runs[0], out, tail, with_plots)]
    return report_comparison(runs, out, tail, with_plots)


def default_out(inputs: Sequence[str]) -> Path:
    """reports/<bag name> for one input, reports/comparison for several."""
    if len(inputs) == 1:
        return Path("reports") / _slug(Path(inputs[0]).name or "run")
    return Path("reports") / "comparison"


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bags", nargs="*", metavar="BAG", help="rosbag2 directories to report")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output directory (default reports/<bag> or reports/comparison)",
    )
    parser.add_argument(
        "--engine",
        action="append",
        default=[],
        metavar="CONFIG",
        help="also report a direct-engine run of this parameter file (repeatable)",
    )
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        help="duration [s] of --engine runs (default: the file's)",
    )
    parser.add_argument(
        "--tail",
        type=finite_float,
        default=DEFAULT_TAIL,
        help="steady-state window, fraction of the run (default 0.1)",
    )
    parser.add_argument(
        "--x3-ref",
        type=finite_float,
        default=None,
        help="reference [m] when a bag does not store its configuration",
    )
    parser.add_argument(
        "--no-plots", action="store_true", help="metrics.json and report.md only (faster)"
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="write into an --out directory that is not empty (its report files are replaced)",
    )


def _error(message: str) -> int:
    print(f"hydro report: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """Entry point of ``hydro report``."""
    if not args.bags and not args.engine:
        return _error("give at least one BAG (or --engine CONFIG)")
    if not 0.0 < args.tail <= 1.0:
        return _error(f"--tail must be in (0, 1]; got {args.tail}")
    runs: list[RunData] = []
    try:
        for path in args.bags:
            runs.append(load_bag(path, x3_ref=args.x3_ref))
        for config in args.engine:
            if not Path(config).is_file():
                raise DataError(f"{config}: no such parameter file")
            runs.append(run_engine(config, args.duration))
    except (DataError, ValueError, OSError) as exc:
        return _error(" ".join(str(exc).split()))
    out = args.out if args.out is not None else default_out([*args.bags, *args.engine])
    try:
        if not (args.force and out.is_dir()):
            check_new_directory(out)
    except ValueError as exc:
        return _error(f"{exc}{'' if out.is_file() else '; --force writes into it'}")
    try:
        summaries = make_report(runs, out, args.tail, not args.no_plots)
    except (ReportError, OSError) as exc:
        return _error(" ".join(str(exc).split()))
    for s in summaries:
        m = s["metrics"]
        sse = m["steady_state_error"]
        print(
            f"{s['run']}: steady-state error "
            f"{'n/a' if sse is None else format(sse * 1e3, '.4g')} mm, "
            f"settling (2 %) {_fmt(m['settling_time_2pct'], 1e3, '.4g')} ms, "
            f"chattering {_fmt(m['chattering_index'], 1.0, '.3g')}"
        )
    print(f"report: {out / 'report.md'}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hydro_bringup.analysis.report``: the same as ``hydro report``."""
    parser = argparse.ArgumentParser(prog="hydro report", description=__doc__.split("\n\n")[0])
    configure_parser(parser)
    return run(parser.parse_args(argv))


SUBCOMMAND = Subcommand("report", HELP, configure_parser, run)

if __name__ == "__main__":
    raise SystemExit(main())
