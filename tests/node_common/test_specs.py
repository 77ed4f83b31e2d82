"""Spec: the "allowed" text of the one-line error is derived from the bounds, written once."""

from __future__ import annotations

import pytest
from rclpy.parameter import Parameter

from hydro_node_common import Spec, rig_specs
from hydro_node_common.specs import allowed_text

DOUBLE, INTEGER = Parameter.Type.DOUBLE, Parameter.Type.INTEGER


@pytest.mark.parametrize(("spec", "says"), [
    # the texts the nodes printed when they were written by hand (tests/*/test_node.py)
    (Spec("Te", 2e-5, "", low=0.0, low_open=True), "a finite number > 0"),
    (Spec("u_max", 0.0, "", low=0.0), "a finite number >= 0"),
    (Spec("x3_ref", 0.2, ""), "a finite number"),
    (Spec("substeps", 1, "", low=1, high=1000), "an integer in [1, 1000]"),
    (Spec("p", 0.5, "", low=0.0, high=1.0), "a finite number in [0, 1]"),
    (Spec("q", 0.5, "", low=0.0, high=1.0, low_open=True), "a finite number in (0, 1]"),
    (Spec("r", 0.5, "", high=2.5e-5), "a finite number <= 2.5e-05"),
    (Spec("timing", "lockstep", "", choices=("lockstep", "realtime")),
     "one of ['lockstep', 'realtime']"),
    (Spec("flag", False, ""), ""),
    (Spec("times", Parameter.Type.DOUBLE_ARRAY, ""), ""),
    (Spec("dk_l", 0.0, "", "a finite number > -model.kl"), "a finite number > -model.kl"),
])
def test_the_allowed_text_comes_from_the_bounds(spec: Spec, says: str) -> None:
    assert spec.allowed == says


def test_the_descriptor_carries_the_bounds_and_the_text() -> None:
    d = Spec("Te", 2e-5, "period", low=0.0, low_open=True).descriptor()
    assert d.additional_constraints == "a finite number > 0"
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) \
        == (0.0, float("inf"))  # closed: 0 itself is refused by the core, with the same text


def test_no_node_writes_by_hand_what_its_bounds_say() -> None:
    """A bounded or choice parameter of the rig's nodes states its rule only in its bounds."""
    hand_written = sorted(
        f"{node}: {s.name} says {s.allowed!r}"
        for node, specs in rig_specs().items() for s in specs
        if (s.low is not None or s.high is not None or s.choices)
        and s.allowed != allowed_text(s.type, s.low, s.high, s.low_open, s.choices))
    assert hand_written == []
    assert rig_specs(), "no node's specs found: the check is empty"
