"""The scorecard: every contestant through every case, as JSON and Markdown (docs/analysis.md,
Scorecard)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from hydro_bringup.evaluation.battery import DURATION, Case
from hydro_bringup.evaluation.contestants import Contestant
from hydro_bringup.evaluation.runner import Record, run_case
from hydro_bringup.evaluation.scoring import METRICS, TAIL, Thresholds, case_metrics, verdict

SCALES = {"steady_state_error_mean": (1e3, "mm"), "steady_state_error_max": (1e3, "mm"),
          "settling_time_2pct": (1.0, "s"), "overshoot_pct": (1.0, "%"),
          "rms_current": (1e3, "mA"), "peak_current": (1e3, "mA"),
          "tail_current_peak_to_peak": (1e3, "mA"), "tail_current_step_rms": (1e3, "mA"),
          "chattering_index": (1.0, ""), "time_at_rating": (1.0, "s"),
          "time_saturated": (1.0, "s"), "plant_guard_hits": (1.0, ""),
          "observer_guard_hits": (1.0, ""), "controller_guard_hits": (1.0, ""),
          "diverged_at_s": (1.0, "s")}
"""How the Markdown shows each metric (the JSON keeps SI units)."""


def evaluate(contestants: Sequence[Contestant], cases: Sequence[Case],
             base: Mapping[str, Any], duration: float = DURATION,
             limits: Thresholds | None = None,
             keep: Callable[[str, str, Record], None] | None = None) -> dict[str, Any]:
    """The scorecard as a JSON-able dict; ``keep(contestant, case, record)`` sees each run
    (the plots)."""
    limits = limits or Thresholds()
    card: dict[str, Any] = {
        "duration_s": duration, "tail_fraction": TAIL, "thresholds": limits.as_dict(),
        "metrics": list(METRICS),
        "cases": [{"name": c.name, "title": c.title} for c in cases],
        "contestants": [{"name": c.name, "title": c.title, "plugin": c.is_plugin}
                        for c in contestants],
        "results": {},
    }
    for contestant in contestants:
        rows: dict[str, Any] = {}
        for case in cases:
            record = run_case(contestant, case, base, duration)
            moving = case.sine is not None
            metrics = case_metrics(record, moving)
            rows[case.name] = {"metrics": metrics, **verdict(metrics, moving, limits)}
            if keep is not None:
                keep(contestant.name, case.name, record)
        passed = sum(r["passed"] for r in rows.values())
        card["results"][contestant.name] = {"cases": rows, "passed": passed,
                                            "of": len(cases)}
    return card


def _cell(value: float, metric: str) -> str:
    if math.isnan(value):
        return "-"
    scale, _ = SCALES[metric]
    v = value * scale
    return f"{v:.0f}" if metric.endswith("guard_hits") else f"{v:.3g}"


def markdown(card: Mapping[str, Any]) -> str:
    """The scorecard for people: a summary table (pass count, per case PASS/fail), then one
    table per contestant with every metric."""
    cases = [c["name"] for c in card["cases"]]
    t = card["thresholds"]
    lines = ["# Scorecard", "",
             f"Each case runs {card['duration_s']:g} s; the tail is the last "
             f"{card['tail_fraction']:.0%}. A case passes when the rod stays physical, max "
             f"|x3 - x3ref| over the tail <= {t['steady_state_max_error'] * 1e3:g} mm "
             f"({t['tracking_max_error'] * 1e3:g} mm for a moving reference), 2 % settling "
             f"<= {t['settling_time_2pct']:g} s, overshoot <= {t['overshoot_pct']:g} %, the "
             f"current's peak to peak over the tail <= "
             f"{t['tail_current_peak_to_peak'] * 1e3:g} mA and the plant's guard hits <= "
             f"{t['plant_guard_hits']:g} (for a moving reference only the error, the "
             "stroke and the guards count).",
             "", "| case | " + " | ".join(c["name"] for c in card["contestants"]) + " |",
             "|---|" + "---|" * len(card["contestants"])]
    for case in cases:
        cells = []
        for c in card["contestants"]:
            row = card["results"][c["name"]]["cases"][case]
            m = row["metrics"]
            failed = [k for k, ok in row["checks"].items() if not ok]
            mark = "pass" if row["passed"] else "FAIL (" + ", ".join(failed) + ")"
            cells.append(f"{mark}: {m['steady_state_error_max'] * 1e3:.3g} mm, "
                         f"{m['tail_current_peak_to_peak'] * 1e3:.2g} mA p-p")
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    lines.append("| **passed** | " + " | ".join(
        f"**{card['results'][c['name']]['passed']}/{card['results'][c['name']]['of']}**"
        for c in card["contestants"]) + " |")
    lines += ["", "Cases:", ""] + [f"- `{c['name']}`: {c['title']}" for c in card["cases"]]
    for c in card["contestants"]:
        lines += ["", f"## {c['name']}", "", c["title"], "",
                  "| case | " + " | ".join(
                      f"{m} [{SCALES[m][1]}]" if SCALES[m][1] else m
                      for m in card["metrics"]) + " |",
                  "|---|" + "---|" * len(card["metrics"])]
        for case in cases:
            m = card["results"][c["name"]]["cases"][case]["metrics"]
            lines.append(f"| {case} | " + " | ".join(_cell(m[k], k) for k in card["metrics"])
                         + " |")
    return "\n".join(lines) + "\n"
