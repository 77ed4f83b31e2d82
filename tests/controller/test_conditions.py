"""The gain conditions are evaluated, and violations are reported with their margins."""

from __future__ import annotations

import numpy as np
import pytest

from hydro_controller.conditions import check_conditions, lyapunov_p
from hydro_controller.laws import LinearSMC, NestedSMC, SecondOrderSMC
from hydro_observer.smo import SlidingModeObserver
from hydro_plant.params import DesignBounds, ServoParams

P = ServoParams()
B = DesignBounds()


def by_eq(conds: list, eq: str):  # type: ignore[no-untyped-def]
    return next(c for c in conds if c.equation == eq)


def test_lyapunov_solution() -> None:
    a = np.array([[0.0, 1.0], [-2500.0, -100.0]])
    p = lyapunov_p(2500.0, 100.0)
    np.testing.assert_allclose(a.T @ p + p @ a, -np.eye(2), atol=1e-12)


def test_linear_conditions_margins() -> None:
    conds = check_conditions(LinearSMC(P, 0.2, lam=50.0, W=3.5e6), B)
    # (11): lambda > sqrt(25000/70) = 18.90
    assert by_eq(conds, "(11)").rhs == pytest.approx(18.898, rel=1e-4)
    # (8'): |C3| d + 4BS alpha P_d/V_t + |C2/m_t| dk x3 = 5000 + 1.8338e6 + 572321 = 2.4111e6
    leakage = 4 * 2.2e9 * 1.5e-3 / 9e-4 * 4.1816e-12 * 299e5
    assert by_eq(conds, "(8')").rhs == pytest.approx(5000 + leakage + 6410 / 70 * 25000 * 0.25,
                                                     rel=1e-9)
    low = check_conditions(LinearSMC(P, 0.2, lam=10.0, W=1e5), B)
    assert not by_eq(low, "(11)").holds and by_eq(low, "(11)").margin < 0
    assert "VIOLATED" in by_eq(low, "(8')").describe()


def test_condition_26_can_never_hold() -> None:
    """P A_W has rank one, so lambda_max(P A_W) = 0 and (26) fails for any gains (E6)."""
    for w1, w2 in ((5e4, 2.5e3), (1e6, 1e7)):
        c = by_eq(check_conditions(SecondOrderSMC(P, 0.2, W1=w1, W2=w2), B), "(26)")
        assert c.lhs == pytest.approx(0.0, abs=1e-9) and not c.holds


def test_nested_conditions() -> None:
    good = check_conditions(NestedSMC(P, 0.2), B)
    assert all(c.holds for c in good)
    bad = check_conditions(NestedSMC(P, 0.2, W2=0.05), B)
    w2 = next(c for c in bad if c.statement == "W2 > d_max")
    assert not w2.holds and w2.margin == pytest.approx(-0.05)


def test_condition_52_on_the_observer_gain() -> None:
    """(52): L1 > |f1(x) - f1(z)| with e3 = 0 and z~2 = x2 + d: the velocity offset d times
    4BS/V_t = 1.4667e9 Pa/s, plus the leakage at the (49) offset, 4B alpha (b d_max +
    dk_max x3_max)/(S V_t) = 4B/V_t * 4.1816e-12 * 4.206e6 = 1.72e8 Pa/s: 1.6386e9 in all.
    The printed L1 = 1000 misses it by six orders of magnitude (errata E19)."""
    offset = (590.0 * 0.1 + 25000.0 * 0.25) / 1.5e-3
    expected = 4 * 2.2e9 / 9e-4 * (1.5e-3 * 0.1 + 4.1816e-12 * offset)
    assert expected == pytest.approx(1.6386e9, rel=1e-4)
    printed = by_eq(check_conditions(NestedSMC(P, 0.2), B, observer=SlidingModeObserver(L1=1000.0)),
                    "(52)")
    assert printed.rhs == pytest.approx(expected, rel=1e-12)
    assert not printed.holds and printed.margin == pytest.approx(1000.0 - expected)
    assert by_eq(check_conditions(NestedSMC(P, 0.2), B, observer=SlidingModeObserver(L1=2e9)),
                 "(52)").holds
    assert all(c.equation != "(52)" for c in check_conditions(NestedSMC(P, 0.2), B))


def test_condition_of_estimate_feedback_on_w() -> None:
    """(50'): with z~ in (50) the law inverts a flow balance at z~2 = x2 + d and at the law's
    leakage alpha z~1: W > 4BS^2 d_max/V_t + 4BS alpha P_d/V_t = 2.2e6 + 1.8338e6 = 4.0338e6
    (errata E20). Reported only for a law fed the observer's estimates."""
    leakage = 4 * 2.2e9 * 1.5e-3 / 9e-4 * 4.1816e-12 * 299e5
    expected = 4 * 2.2e9 * 1.5e-3**2 / 9e-4 * 0.1 + leakage
    assert expected == pytest.approx(4.0338e6, rel=1e-4)
    fed = by_eq(check_conditions(NestedSMC(P, 0.2, W=3e6), B, observer_fed=True), "(50')")
    assert fed.rhs == pytest.approx(expected, rel=1e-12) and not fed.holds
    assert by_eq(check_conditions(NestedSMC(P, 0.2, W=4.5e6), B, observer_fed=True),
                 "(50')").holds
    assert all(c.equation != "(50')" for c in check_conditions(NestedSMC(P, 0.2), B))


def test_boundary_layers_must_be_wider_than_one_euler_step() -> None:
    """E18: L Te/phi < 2. The shipped layers at Te = 20 us: L1 Te/phi1 = 2e9 * 2e-5/1e6 = 0.04,
    L2 Te/phi2 = 0.02, L3 Te/phi3 = 0.2; at Te = 1 ms the z3 layer (10) is too thin."""
    obs = SlidingModeObserver(L1=2e9, phi1=1e6, phi2=0.1, phi3=1e-4)
    layers = [c for c in check_conditions(NestedSMC(P, 0.2), B, observer=obs, te=2e-5)
              if c.equation.startswith("(E18)")]
    assert [round(c.rhs, 12) for c in layers] == [0.04, 0.02, 0.2] and all(c.holds for c in layers)
    slow = check_conditions(NestedSMC(P, 0.2), B, observer=obs, te=1e-3)
    assert not by_eq(slow, "(E18) phi3").holds and by_eq(slow, "(E18) phi3").rhs == 10.0
    assert not any(c.equation.startswith("(E18)")
                   for c in check_conditions(NestedSMC(P, 0.2), B, observer=SlidingModeObserver()))
