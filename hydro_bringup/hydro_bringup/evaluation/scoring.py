"""A run's scorecard entry: its metrics (analysis.metrics reused) and its verdict against the
stated thresholds (docs/analysis.md, Scorecard)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from hydro_bringup.analysis.metrics import (
    current_metrics,
    run_metrics,
    tail_length,
    tail_variation,
)
from hydro_bringup.evaluation.battery import RATING
from hydro_bringup.evaluation.runner import Record

TAIL = 0.1
"""The tail window: the last 10 % of the run (50 ms of 0.5 s)."""


@dataclass(frozen=True)
class Thresholds:
    """What a case must meet to pass (SI units); the scorecard states them."""

    steady_state_max_error: float = 1e-4  # max |x3 - x3ref| over the tail [m]
    tracking_max_error: float = 1e-3  # the same for a moving reference [m]
    settling_time_2pct: float = 0.25  # [s]
    overshoot_pct: float = 10.0
    tail_current_peak_to_peak: float = 5e-4  # [A]
    plant_guard_hits: int = 0

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


METRICS = (
    "steady_state_error_mean", "steady_state_error_max", "settling_time_2pct", "overshoot_pct",
    "rms_current", "peak_current", "tail_current_peak_to_peak", "tail_current_step_rms",
    "chattering_index", "time_at_rating", "time_saturated", "plant_guard_hits",
    "observer_guard_hits", "controller_guard_hits", "diverged_at_s",
)
"""Every metric of a case, in the scorecard's order (units: m, s, %, A, counts)."""


def case_metrics(record: Record, moving_reference: bool) -> dict[str, float]:
    """The metrics of one run (:data:`METRICS`); settling and overshoot are NaN for a moving
    reference; diverged_at_s is NaN for a run that stayed physical."""
    e = record.x3 - record.reference
    n_tail = tail_length(e.size, TAIL)
    tail_e = e[-n_tail:]
    finite = bool(np.all(np.isfinite(record.x3)))
    nan = math.nan
    if moving_reference or not finite:
        settling = overshoot = nan
    else:
        m = run_metrics(record.t, record.x3, record.u, float(record.reference[0]), record.te,
                        tail=TAIL)
        settling, overshoot = m.settling_time_2pct, m.overshoot_pct
    current = current_metrics(record.u, TAIL)
    variation = tail_variation(record.u, TAIL)
    at_rating = int(np.count_nonzero(np.abs(record.u_applied) >= RATING * (1.0 - 1e-9)))
    return {
        "steady_state_error_mean": float(np.mean(tail_e)),
        "steady_state_error_max": float(np.max(np.abs(tail_e))),
        "settling_time_2pct": settling,
        "overshoot_pct": overshoot,
        "rms_current": current["rms_current"],
        "peak_current": current["peak_current"],
        "tail_current_peak_to_peak": variation["peak_to_peak"],
        "tail_current_step_rms": variation["step_rms"],
        "chattering_index": current["chattering_index"],
        "time_at_rating": at_rating * record.te,
        "time_saturated": record.saturated * record.te,
        "plant_guard_hits": float(record.plant_guards),
        "observer_guard_hits": float(record.observer_guards),
        "controller_guard_hits": float(record.controller_guards),
        "diverged_at_s": record.diverged_at * record.te if record.diverged_at >= 0 else nan,
    }


def verdict(metrics: dict[str, float], moving_reference: bool, limits: Thresholds
            ) -> dict[str, Any]:
    """Each criterion's pass (True/False) and the case's: all of them. A NaN (no settling)
    fails; a moving reference has no settling, overshoot or tail current criterion."""
    error_limit = limits.tracking_max_error if moving_reference else limits.steady_state_max_error
    checks = {
        "stays_physical": math.isnan(metrics["diverged_at_s"]),
        "steady_state_error": metrics["steady_state_error_max"] <= error_limit,
        "plant_guard_hits": metrics["plant_guard_hits"] <= limits.plant_guard_hits,
    }
    if not moving_reference:  # a moving reference needs a moving current
        checks["tail_current_peak_to_peak"] = \
            metrics["tail_current_peak_to_peak"] <= limits.tail_current_peak_to_peak
        checks["settling_time_2pct"] = metrics["settling_time_2pct"] <= limits.settling_time_2pct
        checks["overshoot_pct"] = metrics["overshoot_pct"] <= limits.overshoot_pct
    return {"passed": all(checks.values()), "checks": checks}
