"""The plant core, eqs. (1)-(3): equilibria, integration order, guards, saturation, parameters."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hydro_msgs_py.parameters import sample_period
from hydro_plant.disturbance import Constant, Piecewise, Sine, Step, disturbance_from_params
from hydro_plant.model import (
    Plant,
    derivative,
    plant_from_params,
    rk4,
    rk4_valve,
    valve_current,
    valve_root,
)
from hydro_plant.params import ParameterError, ServoParams

P = ServoParams()


def test_paper_values_and_derived_constants() -> None:
    # Section 2: m_t = m + m0 = 70 kg, P_d = P_s - P_r = 299 bar.
    assert P.mt == 70.0
    assert P.Pd == pytest.approx(299e5)


def test_static_equilibrium_with_leakage() -> None:
    """At rest with the spring balanced, the valve must pass exactly the leakage flow.

    x2 = 0 and S x1 = (k_l + dk_l) x3 make (2) and (3) zero; (1) is zero when
    k u sqrt(P_d - x1) = alpha x1 / (1 + gamma u), solved here by bisection on u.
    """
    dk = 25000.0
    x3 = 0.2
    x1 = (P.kl + dk) * x3 / P.S

    def flow_balance(u: float) -> float:
        return P.k * u * math.sqrt(P.Pd - x1) - P.alpha * x1 / (1 + P.gamma * u)

    lo, hi = 0.0, 1e-2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if flow_balance(mid) < 0 else (lo, mid)
    xdot, guarded = derivative(np.array([x1, 0.0, x3]), lo, 0.0, P, dk)
    assert not guarded
    # dx1 relative to the size of one flow term, 4B/V_t * S * 1 mm/s.
    assert abs(xdot[0]) < 1e-9 * P.hydraulic_gain * P.S
    assert xdot[1] == pytest.approx(0.0, abs=1e-9)
    assert xdot[2] == 0.0


def test_perturbation_enters_position_only() -> None:
    x = np.array([1e6, 0.3, 0.05])
    a, _ = derivative(x, 1e-3, 0.0, P, 0.0)
    b, _ = derivative(x, 1e-3, 0.1, P, 0.0)
    np.testing.assert_array_equal(a[:2], b[:2])
    assert b[2] - a[2] == pytest.approx(0.1)


def test_stiffness_uncertainty_enters_force_balance() -> None:
    x = np.array([1e6, 0.3, 0.05])
    a, _ = derivative(x, 1e-3, 0.0, P, 0.0)
    b, _ = derivative(x, 1e-3, 0.0, P, 25000.0)
    assert b[1] - a[1] == pytest.approx(-25000.0 * 0.05 / P.mt)


def test_rk4_is_fourth_order_under_zero_order_hold() -> None:
    """Halving the substep divides the error by ~2^4 = 16 for a held current."""
    x0 = np.array([0.0, 0.0, 0.0])
    plant = Plant(P, 25000.0, Constant(0.1))

    def run(substeps: int) -> np.ndarray:
        p = dataclasses.replace(plant, substeps=substeps)
        x = x0
        for k in range(200):
            x, _ = p.step(x, 2e-3 * math.sin(k / 20.0), k * 2e-5, 2e-5)
        return x

    ref = run(32)
    e1 = np.abs(run(1) - ref)[0]
    e2 = np.abs(run(2) - ref)[0]
    assert 10.0 < e1 / e2 < 20.0


def test_valve_root_guard_counts_negative_argument() -> None:
    root, guarded = valve_root(np.array([P.Pd * 1.1, 0.0]), np.array([1.0, 1.0]), P.Pd)
    np.testing.assert_array_equal(guarded, [True, False])
    assert root[0] == 0.0
    plant = Plant(P, 0.0, Constant(0.0))
    x, guards = plant.step(np.array([P.Pd * 1.5, 0.0, 0.0]), 1e-3, 0.0, 2e-5)
    assert guards == 5  # all four RK4 stages hit it, and the step ends projected onto P_d
    assert x[0] == P.Pd


def test_the_load_pressure_stays_within_plus_minus_pd() -> None:
    """|x1| <= P_d after every step, however hard the valve is driven (full current into a
    saturated chamber: RK4 alone overshoots the valve root's zero), for one run and a batch;
    a step that stays inside is untouched, bit for bit."""
    plant = Plant(P, 0.0, Constant(0.0))
    x = np.array([0.99 * P.Pd, 0.0, 0.0])
    for u in (1.0, -1.0):
        y = x * np.sign(u)
        overshoots = 0
        for k in range(200):
            y, guards = plant.step(y, u, k * 2e-5, 2e-5)
            assert abs(y[0]) <= P.Pd
            overshoots += guards
        assert overshoots > 0 and y[0] == P.Pd * np.sign(u)  # it got there, and was held
    batch = np.array([[1.2 * P.Pd, 0.0, 0.0], [-1.2 * P.Pd, 0.0, 0.0], [1e6, 0.01, 0.1]])
    stepped, guards = plant.step(batch, np.array([1.0, -1.0, 1e-3]), 0.0, 2e-5)
    np.testing.assert_array_equal(stepped[:2, 0], [P.Pd, -P.Pd])
    assert guards[2] == 0
    inside, _ = plant.step(batch[2], 1e-3, 0.0, 2e-5)  # one run on floats, as the node does
    np.testing.assert_array_equal(stepped[2], inside)


def test_saturation_clips_and_flags() -> None:
    plant = Plant(P, 0.0, Constant(0.0), u_max=0.01)
    u, sat = plant.saturate(np.array([0.02, -0.05, 0.005]))
    np.testing.assert_array_equal(u, [0.01, -0.01, 0.005])
    np.testing.assert_array_equal(sat, [True, True, False])
    off = Plant(P, 0.0, Constant(0.0))  # u_max off: only the rated current (1 A) acts
    assert off.saturate(np.array(0.5))[0] == 0.5
    assert off.saturate(np.array(5.0))[0] == 1.0


def test_disturbance_shapes() -> None:
    assert Step(0.1, 0.5).value(0.49) == 0.0
    assert Step(0.1, 0.5).value(0.5) == 0.1
    assert Sine(0.1, 1.0, 0.05).value(0.25) == pytest.approx(0.15)
    pw = Piecewise((0.0, 0.1), (0.1, -0.2))
    assert (pw.value(0.05), pw.value(0.2), pw.bound) == (0.1, -0.2, 0.2)
    d = disturbance_from_params({"disturbance.kind": "piecewise", "disturbance.times": [0.0, 1.0],
                                 "disturbance.values": [0.1, 0.0]})
    assert d.value(0.5) == 0.1


@pytest.mark.parametrize(
    ("params", "name"),
    [
        ({"model.m": -20.0}, "model.m"),
        ({"model.B": float("nan")}, "model.B"),
        ({"model.Pr": 400e5}, "model.Ps"),
        ({"model.mass": 1.0}, "model.mass"),
        ({"substeps": 0}, "substeps"),
        ({"dk_l": -200000.0}, "dk_l"),
        ({"u_max": -1.0}, "u_max"),
        ({"model.S": 1.34e154}, "model.S"),  # 4BS^2/V_t overflowed the gain conditions
        ({"model.B": 2.2e9 * 1e6 * 1.01}, "model.B"),
        ({"disturbance.kind": "gust"}, "disturbance.kind"),
        ({"disturbance.kind": "piecewise", "disturbance.times": [1.0, 0.0],
          "disturbance.values": [0.1, 0.2]}, "disturbance.times"),
    ],
)
def test_bad_plant_parameters_name_the_parameter(params: dict[str, object], name: str) -> None:
    with pytest.raises(ParameterError) as err:
        plant_from_params(params)
    assert f"'{name}'" in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("te", [0.0, -1e-5, float("inf"), "fast"])
def test_bad_sample_period(te: object) -> None:
    with pytest.raises(ParameterError, match="'Te'"):
        sample_period({"Te": te})


def test_a_model_up_to_a_million_times_the_paper_s_is_accepted() -> None:
    params = ServoParams(S=1.5e-3 * 1e6, B=2.2e9 * 1e6)
    assert params.S == 1.5e3


def test_the_spool_lag_is_a_first_order_lag_and_off_is_the_ideal_valve() -> None:
    """valve.bandwidth f: the valve's current follows a held command as 1 - exp(-2 pi f t),
    carried from sample to sample; 0 is the paper's ideal valve, bit for bit."""
    ideal, lag = Plant(), Plant(valve_bandwidth=100.0)
    te, x = 2e-5, (1e6, 0.01, 0.1)
    assert rk4_valve(ideal, *x, 0.3e-3, 1e-3, 0.0, te)[:3] == rk4(ideal, *x, 1e-3, 0.0, te)[:3]
    assert valve_current(ideal, 0.0, 1e-3, te) == 1e-3
    i_v = 0.0
    for k in range(500):  # 10 ms = one time constant and a half at 100 Hz
        i_v = rk4_valve(lag, *x, i_v, 1e-3, k * te, te)[3]
    assert i_v == pytest.approx(1e-3 * (1.0 - math.exp(-2.0 * math.pi * 100.0 * 0.01)),
                                rel=1e-9)
    with pytest.raises(ParameterError, match="valve.bandwidth"):
        plant_from_params({"valve.bandwidth": -1.0})
