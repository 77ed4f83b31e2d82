"""The observer node's parameters: one table, the bounds written once (Spec derives the
one-line error's "allowed" text from them), the defaults taken from the core's dataclass."""

from __future__ import annotations

from typing import Final

from hydro_node_common import Spec, common_specs, expected_subscribers_spec
from hydro_observer.smo import VALVE_BLEND_MAX, SlidingModeObserver
from hydro_plant.params import ServoParams

_SMO = SlidingModeObserver()  # the defaults

OBSERVER_SPECS: Final[tuple[Spec, ...]] = (
    *common_specs(ServoParams),
    Spec("L1", _SMO.L1, "injection gain of z1, eq. (37)", low=0.0, low_open=True),
    Spec("L2", _SMO.L2, "injection gain of z2, eq. (38)", low=0.0, low_open=True),
    Spec("L3", _SMO.L3, "injection gain of z3, eq. (39)", low=0.0, low_open=True),
    Spec("gate_tolerance", _SMO.gate_tolerance, "step-by-step gating: z1, z2 injections act "
         "once |x3 - z3| <= this [m]; 0 = always (docs/errata.md, E9)", low=0.0),
    Spec("output_filter_tau", _SMO.output_filter_tau, "low-pass time constant of the z3 "
         "injection in the estimate, sign(x3 - z3) or its layer tanh((x3 - z3)/phi3) [s]; "
         "0 = unfiltered (E10)", low=0.0, high=1.0),
    Spec("phi1", _SMO.phi1, "boundary layer of the z1 injection of (37), sign -> tanh(./phi1) "
         "[Pa]; 0 = sign (E18)", low=0.0),
    Spec("phi2", _SMO.phi2, "boundary layer of the z2 injection of (38) [m/s]; 0 = sign (E18)",
         low=0.0),
    Spec("phi3", _SMO.phi3, "boundary layer of the z3 injection of (39) [m]; 0 = sign (E18)",
         low=0.0),
    Spec("valve_blend", _SMO.valve_blend, "the valve model of (37) blends its two branches "
         "within |u| < this [A]: sign(u) -> u/valve_blend in the root, |u| smoothed in the "
         "leakage; 0 = as (1) (E23)", low=0.0, high=VALVE_BLEND_MAX),
    Spec("initial_state", [0.0, 0.0, 0.0], "z(0) = [z1 Pa, z2 m/s, z3 m]",
         "a list of 3 numbers [z1 Pa, z2 m/s, z3 m]", read_only=True),
    expected_subscribers_spec("estimate", 1),
)
"""The observer's parameters, in the order they are declared."""
