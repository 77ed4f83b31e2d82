"""The battery's cases: each one change to the Figure 7 scenario (docs/analysis.md, Scorecard).

A case edits the loaded parameter file (node -> parameters) and may add an event the file
cannot state: a step of dk_l mid-run, or a sinusoidal reference (closed loop: runner)."""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

SHARED, PLANT, OBSERVER, CONTROLLER = "/**", "/hydro_plant", "/hydro_observer", "/hydro_controller"
RATING = 0.01
"""The valve's 10 mA rating [A] of config/fig7.yaml."""
MID_RUN = 0.25
"""When the mid-run steps happen [s] (the battery's runs last 0.5 s)."""
DURATION = 0.5

Params = dict[str, dict[str, Any]]


@dataclass(frozen=True)
class Sine:
    """x3ref(t) = offset + amplitude sin(2 pi frequency t)."""

    offset: float
    amplitude: float
    frequency: float

    def at(self, t: float) -> float:
        import math

        return self.offset + self.amplitude * math.sin(2.0 * math.pi * self.frequency * t)


@dataclass(frozen=True)
class Case:
    """One case: what it changes in fig7.yaml's sections, and its mid-run event if any."""

    name: str
    title: str
    shared: Mapping[str, Any] = field(default_factory=dict)
    plant: Mapping[str, Any] = field(default_factory=dict)
    rated: bool = True
    dk_step: tuple[float, float] | None = None  # (time [s], dk_l [N/m] from then on)
    sine: Sine | None = None

    def apply(self, per_node: Mapping[str, Mapping[str, Any]]) -> Params:
        """The parameter file of this case from the battery's base (fig7.yaml as loaded)."""
        out: Params = {k: dict(v) for k, v in copy.deepcopy(dict(per_node)).items()}
        for section in (SHARED, PLANT, CONTROLLER):
            out.setdefault(section, {})
        out[SHARED].update(self.shared)
        out[PLANT].update(self.plant)
        limit = RATING if self.rated else 0.0
        out[PLANT]["u_max"] = limit
        out[CONTROLLER]["u_max"] = limit
        if self.sine is not None:
            out[SHARED]["x3_ref"] = self.sine.offset
        return out


def _off(name: str, factor: float, base: Mapping[str, Any]) -> float:
    return float(base[SHARED][name]) * factor


def cases(base: Mapping[str, Mapping[str, Any]]) -> list[Case]:
    """The battery on the base scenario ``base`` (fig7.yaml: d = 0.1 m/s, dk_l = 25000 N/m,
    x3ref = 0.2 m, the valve rated 10 mA, the observer's z3(0) = -10 cm)."""
    return [
        Case("fig7", "Figure 7 as config/fig7.yaml (x3ref 20 cm, d 0.1, dk_l 25000, 10 mA)"),
        Case("no_disturbance", "d = 0, dk_l = 0",
             plant={"disturbance.kind": "constant", "disturbance.value": 0.0, "dk_l": 0.0}),
        Case("d_step", f"d 0 -> 0.1 m/s at {MID_RUN} s (dk_l 25000)",
             plant={"disturbance.kind": "step", "disturbance.value": 0.1,
                    "disturbance.t_step": MID_RUN}),
        Case("dk_step", f"dk_l 0 -> 25000 N/m at {MID_RUN} s (d 0.1)",
             plant={"dk_l": 0.0}, dk_step=(MID_RUN, 25000.0)),
        Case("sine_ref", "x3ref = 15 + 2 sin(2 pi 2 t) cm",
             sine=Sine(0.15, 0.02, 2.0)),
        Case("encoder", "encoder: 1 um RMS noise, 1 um quantization (seed 1)",
             plant={"faults.noise_std": 1e-6, "faults.quantization": 1e-6, "faults.seed": 1}),
        Case("unrated", "no rating: the ideal valve of Figures 2-6 (u_max 0)", rated=False),
        Case("delay", "one sample of measurement delay",
             plant={"faults.delay_samples": 1}),
        Case("model_off", "plant B and Ps 10 % below the controller's and observer's model",
             plant={"model.B": _off("model.B", 0.9, base),
                    "model.Ps": _off("model.Ps", 0.9, base)}),
        Case("x3ref_05", "x3ref 5 cm", shared={"x3_ref": 0.05}),
        Case("x3ref_28", "x3ref 28 cm", shared={"x3_ref": 0.28}),
        Case("valve_100hz", "a servo valve of 100 Hz: a first-order spool lag "
             "(valve.bandwidth)", plant={"valve.bandwidth": 100.0}),
    ]


def case_named(base: Mapping[str, Mapping[str, Any]], names: list[str]) -> list[Case]:
    """The cases of ``names`` in battery order (all of them for an empty list).

    Raises:
        ValueError: a name that is no case (one line, with the known ones).
    """
    known = cases(base)
    if not names:
        return known
    unknown = [n for n in names if n not in {c.name for c in known}]
    if unknown:
        raise ValueError(f"no case {', '.join(unknown)} (cases: "
                         f"{', '.join(c.name for c in known)})")
    return [c for c in known if c.name in names]
