"""The physical limits (hydro_plant.limits): the rated current, always on; the stroke; the
measurement ranges. Pure: no rclpy."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_plant.limits import (
    RATED_CURRENT,
    MeasurementRanges,
    physical_state,
    state_fault,
    stroke,
)
from hydro_plant.model import Plant, plant_from_params
from hydro_plant.params import ParameterError, ServoParams

CONFIG = Path(__file__).resolve().parents[2] / "config"
P = ServoParams()


def test_the_stroke_is_where_both_chamber_volumes_stay_nonnegative() -> None:
    # V1,2 = Vt/2 +- S x3 >= 0  <=>  |x3| <= Vt / (2 S) = 9e-4 / 3e-3 = 0.3 m
    assert stroke(P) == pytest.approx(0.3)
    half = float(stroke(P))
    assert P.Vt / 2 - P.S * half == pytest.approx(0.0, abs=1e-18)


@pytest.mark.parametrize("u", [1e6, -1e6, 1e300, -1e300, 2.0, math.inf, -math.inf])
def test_the_rated_current_is_always_on(u: float) -> None:
    plant = Plant()  # u_max = 0: the paper's "no saturation"
    applied, saturated = plant.saturate(u)
    assert applied == math.copysign(RATED_CURRENT, u) and saturated


def test_u_max_below_the_rated_current_is_the_one_that_acts_and_above_it_is_capped() -> None:
    assert Plant(u_max=0.01).saturate(0.5) == (0.01, True)
    assert Plant(u_max=5.0).saturate(3.0) == (RATED_CURRENT, True)
    assert Plant(u_max=5.0, rated_current=10.0).saturate(3.0) == (3.0, False)


def test_a_current_within_the_limits_comes_back_bit_for_bit() -> None:
    plant = Plant()
    for u in (0.0, -0.0, 1e-300, 0.116, -0.999999, RATED_CURRENT):
        applied, saturated = plant.saturate(u)
        assert np.float64(applied).tobytes() == np.float64(u).tobytes() and not saturated
    batch = np.array([0.1, -2.0, 3.0, 0.0])
    applied_a, saturated_a = plant.saturate(batch)
    np.testing.assert_array_equal(applied_a, [0.1, -1.0, 1.0, 0.0])
    np.testing.assert_array_equal(saturated_a, [False, True, True, False])


def test_the_rated_current_is_a_plant_parameter_never_above_the_valves() -> None:
    assert plant_from_params({"rated_current": 0.25}).rated_current == 0.25
    assert plant_from_params({}).rated_current == RATED_CURRENT
    for bad in (0.0, -1.0, math.nan, math.inf, 2.5, 1e6):
        with pytest.raises(ParameterError, match="rated_current"):
            plant_from_params({"rated_current": bad})


@pytest.mark.parametrize("name", ["fig2", "fig3", "fig4", "fig5", "fig6", "fig7"])
def test_the_papers_laws_stay_well_below_the_rated_current(name: str) -> None:
    """The rated current never acts in the paper's runs: they command at most 116 mA (fig3),
    under a tenth of it, so their trajectories are those of the paper's unlimited valve."""
    sc = Scenario.from_file(CONFIG / f"{name}.yaml", duration=0.2)
    tr = simulate(sc)
    assert float(np.max(np.abs(tr.u))) < RATED_CURRENT / 8
    unlimited = dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, rated_current=1e300))
    np.testing.assert_array_equal(simulate(unlimited).x, tr.x)


def test_a_state_beyond_the_stroke_or_not_finite_is_not_physical() -> None:
    assert physical_state(np.array([1e7, 0.5, 0.2999]), P)
    assert not physical_state(np.array([0.0, 0.0, 0.3001]), P)
    assert not physical_state(np.array([math.nan, 0.0, 0.0]), P)
    batch = np.array([[0.0, 0.0, 0.1], [0.0, math.inf, 0.1], [0.0, 0.0, -0.31]])
    np.testing.assert_array_equal(physical_state(batch, P), [True, False, False])
    assert state_fault(np.array([0.0, 0.0, 0.1]), P) is None
    assert "stroke" in str(state_fault(np.array([0.0, 0.0, -0.4]), P))
    assert "not finite" in str(state_fault(np.array([0.0, math.nan, 0.0]), P))


def test_measurement_ranges() -> None:
    ranges = MeasurementRanges.of(P)
    assert ranges.position_error(0.3) is None and ranges.position_error(-0.2) is None
    assert "stroke" in str(ranges.position_error(1e300))
    assert "stroke" in str(ranges.position_error(-0.30001))
    assert ranges.pressure_error(3e7) is None and ranges.pressure_error(-2.9e7) is None
    assert "P_s" in str(ranges.pressure_error(3.0001e7))
    assert ranges.position_error(math.nan) is not None
    assert ranges.pressure_error(math.nan) is not None
