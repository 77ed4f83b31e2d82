"""The controller node's parameters: one table, the bounds written once (Spec derives the
one-line error's "allowed" text from them), the defaults taken from the laws and the cores."""

from __future__ import annotations

from dataclasses import fields
from typing import Final, cast

from hydro_controller.laws import (
    DEFAULT_TANH_SLOPES,
    GAIN_NAMES,
    STATE_SOURCES,
    VARIANTS,
    LinearSMC,
    NestedSMC,
    SecondOrderSMC,
)
from hydro_msgs_py.arbitration import ACTIVE, INACTIVE
from hydro_node_common import Spec, common_specs, expected_subscribers_spec
from hydro_plant.params import DesignBounds, ServoParams

START_STATES: tuple[str, ...] = (ACTIVE, INACTIVE, "unconfigured")
_LAW_CLASSES = {"linear_smc": LinearSMC, "second_order_smc": SecondOrderSMC,
                "nested_smc": NestedSMC, "nested_smc_tanh": NestedSMC}
_BOUNDS = DesignBounds()


def gain_defaults(variant: str) -> dict[str, float]:
    """The law's default gains under their parameter names (what make_controller falls back to)."""
    defaults = {f.name: f.default for f in fields(_LAW_CLASSES[variant])}
    defaults["lambda"] = defaults.get("lam")
    if variant == "nested_smc_tanh":
        defaults.update(DEFAULT_TANH_SLOPES)
    return {g: float(cast(float, defaults[g])) for g in GAIN_NAMES[variant]}


CONTROLLER_SPECS: Final[tuple[Spec, ...]] = (
    *common_specs(ServoParams),
    Spec("x3_ref", 0.2, "position reference x3ref [m] (may change live: a new step)"),
    Spec("variant", "nested_smc", "the control law (may change live)", choices=VARIANTS),
    Spec("lifecycle.start", ACTIVE, "the lifecycle state the node takes on its own at start-up: "
         "active (drives the valve), inactive (standby: tracks the state), unconfigured (waits "
         "for configure)", read_only=True, choices=START_STATES),
    Spec("state_source", "observer", "observer: feed back z~ of /hydro/observer/estimate; "
         "full_state: the measured [x1, x2, x3] (needs the plant's ideal_state_sensor)",
         read_only=True, choices=STATE_SOURCES),
    # every law's gains (laws.GAIN_NAMES), each > 0, under '<variant>.<gain>'
    *(Spec(f"{variant}.{gain}", default, f"gain {gain} of {variant}", low=0.0, low_open=True)
      for variant in VARIANTS for gain, default in gain_defaults(variant).items()),
    Spec("u_max", 0.0, "the valve's rating [A]: the law limits its command to +-u_max "
         "(anti-windup; the plant's u_max); 0 = no limit", low=0.0),
    Spec("bounds.d_max", _BOUNDS.d_max, "design bound d_max the gain conditions are checked for",
         low=0.0),
    Spec("bounds.dk_max", _BOUNDS.dk_max, "design bound dk_max the gain conditions are checked "
         "for", low=0.0),
    Spec("bounds.x3_max", _BOUNDS.x3_max, "design bound x3_max the gain conditions are checked "
         "for", low=0.0),
    Spec("bounds.v_max", _BOUNDS.v_max, "design bound v_max the gain conditions are checked for",
         low=0.0),
    expected_subscribers_spec("command", 2),  # the plant and the observer
)
"""The controller's parameters, in the order they are declared."""
