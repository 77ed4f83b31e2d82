"""One point of a sweep: the base scenario with the point's values, run on the compiled engine,
measured and classified (docs/analysis.md, Sweep)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hydro_bringup.analysis.metrics import tail_length, tail_variation
from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_bringup.evaluation.grid import PLANT_AXES, SENSOR_AXES
from hydro_controller.conditions import check_conditions
from hydro_plant.disturbance import Constant
from hydro_plant.params import DesignBounds

HOLDS_ERROR = 1e-4
"""A point holds when max |x3 - x3ref| over the tail <= this [m] (the scorecard's)."""
SMOOTH_PEAK_TO_PEAK = 5e-4
"""... and holds smoothly when the current's peak to peak over the tail <= this [A]."""
TAIL = 0.1
COLUMNS = ("tail_error_mean", "tail_error_max", "tail_current_peak_to_peak",
           "tail_current_step_rms", "plant_guard_hits", "diverged_at", "rest_pressure",
           "feasible", "condition_52", "condition_50p", "outcome")
"""The measured and classified columns of a row, after the point's own."""


def scenario_at(base: Scenario, point: Mapping[str, float]) -> Scenario:
    """``base`` with the point's values: plant (d, dk_l, B and Ps scaled against the nominal
    model the observer and controller keep), encoder (noise, quantization, seed), reference
    and gains (fields of the controller).

    Raises:
        ParameterError: a value the cores refuse, or a gain the controller does not have.
    """
    plant, faults = base.plant, base.faults
    servo = plant.servo
    if "B_scale" in point or "Ps_scale" in point:
        servo = dataclasses.replace(servo, B=float(servo.B) * point.get("B_scale", 1.0),
                                    Ps=float(servo.Ps) * point.get("Ps_scale", 1.0))
    plant = dataclasses.replace(
        plant, servo=servo, dk_l=point.get("dk_l", plant.dk_l),
        disturbance=Constant(point["d"]) if "d" in point else plant.disturbance)
    sensed = {k: point[k] for k in SENSOR_AXES if k in point}
    if sensed:
        if "seed" in sensed:
            sensed["seed"] = int(sensed["seed"])
        faults = dataclasses.replace(faults, **sensed)  # type: ignore[arg-type]
    gains = {k: v for k, v in point.items() if k not in (*PLANT_AXES, *SENSOR_AXES)}
    controller = base.controller
    if gains:
        try:
            controller = dataclasses.replace(controller, **gains)  # type: ignore[type-var]
        except TypeError:
            from hydro_plant.params import ParameterError

            raise ParameterError(", ".join(gains), "sweep", "x3_ref or fields of the "
                                 f"controller {type(controller).__name__}") from None
    return dataclasses.replace(base, plant=plant, faults=faults, controller=controller)


def rest_pressure(scenario: Scenario) -> float:
    """x1 at rest on the reference (x2 = -d, x3 = x3ref in (2)-(3)):
    ((k_l + dk_l) x3ref - b d) / S, with the plant's true values [Pa]."""
    p, plant = scenario.plant.servo, scenario.plant
    d = float(np.asarray(plant.disturbance.value(0.0)))
    x3 = float(scenario.controller.x3_ref)
    return ((float(p.kl) + float(plant.dk_l)) * x3 - float(p.b) * d) / float(p.S)


def conditions_at(scenario: Scenario) -> tuple[bool | None, bool | None]:
    """(52) and (50') with the point's bounds (d_max = |d|, dk_max = |dk_l|, x3_max =
    |x3ref|) on the plant's true model and the point's gains; None where the law (50') or the
    setup (a full-state law for (52)) has none."""
    plant = scenario.plant
    base = scenario.params.get("hydro_controller", {})
    bounds = dataclasses.replace(
        DesignBounds.from_params(base), d_max=abs(float(np.asarray(plant.disturbance.bound))),
        dk_max=abs(float(plant.dk_l)), x3_max=abs(float(scenario.controller.x3_ref)))
    controller = dataclasses.replace(scenario.controller,  # type: ignore[type-var]
                                     servo=plant.servo)
    fed = scenario.state_source == "observer"
    found = {c.equation: c.holds for c in check_conditions(
        controller, bounds, observer_fed=fed, observer=scenario.observer if fed else None,
        te=scenario.te)}
    return found.get("(52)"), found.get("(50')")


def run_point(base: Scenario, point: Mapping[str, float]) -> dict[str, Any]:
    """The point's row: its values, then :data:`COLUMNS`."""
    scenario = scenario_at(base, point)
    run = simulate(scenario)
    e = run.x[:, 2] - float(scenario.controller.x3_ref)
    tail = e[-tail_length(e.size, TAIL):]
    variation = tail_variation(run.u, TAIL)
    diverged = int(run.diverged_at)
    finite = diverged < 0 and bool(np.all(np.isfinite(tail)))
    error_max = float(np.max(np.abs(tail))) if finite else math.inf
    pressure = rest_pressure(scenario)
    c52, c50 = conditions_at(scenario)
    holds = finite and error_max <= HOLDS_ERROR
    smooth = holds and variation["peak_to_peak"] <= SMOOTH_PEAK_TO_PEAK
    return {**point,
            "tail_error_mean": float(np.mean(tail)) if finite else math.nan,
            "tail_error_max": error_max,
            "tail_current_peak_to_peak": variation["peak_to_peak"],
            "tail_current_step_rms": variation["step_rms"],
            "plant_guard_hits": int(run.plant_guards),
            "diverged_at": diverged,
            "rest_pressure": pressure,
            "feasible": abs(pressure) <= float(scenario.plant.servo.Pd),
            "condition_52": c52, "condition_50p": c50,
            "outcome": "holds_smooth" if smooth else "holds" if holds else "fails"}


def run_points(base: Scenario, points: Sequence[Mapping[str, float]]) -> list[dict[str, Any]]:
    """The rows of ``points`` in order (one chunk of a sweep: what a worker runs)."""
    from hydro_bringup.evaluation.runner import conditions_quiet

    with conditions_quiet():
        return [run_point(base, p) for p in points]
