"""The gain conditions are evaluated, and violations are reported with their margins."""

from __future__ import annotations

import numpy as np
import pytest

from hydro_controller.conditions import check_conditions, lyapunov_p
from hydro_controller.laws import LinearSMC, NestedSMC, SecondOrderSMC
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
