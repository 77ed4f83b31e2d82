"""The four laws against the paper's closed forms, on the direct engine.

Each steady-state value below is derived in docs/reproduction.md; the tolerances are justified
next to each assertion. Runs are batched (one simulate call per test) to keep the suite fast.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from hydro_bringup.closed_loop.engine import simulate, sweep
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_controller.laws import (
    LinearSMC,
    NestedSMC,
    SecondOrderSMC,
    invert_valve,
    make_controller,
)
from hydro_plant.params import ParameterError, ServoParams

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "{}.yaml")
X3_REF = 0.2
MT = 70.0


def tail_mean(x: np.ndarray, fraction: float = 0.1) -> np.ndarray:
    n = int(fraction * x.shape[0])
    return np.asarray(x[-n:].mean(axis=0))


def test_linear_surface_equilibrium_under_d_and_dkl() -> None:
    """Eqs. (12)-(13) combined: on sigma = 0 with x2 = -d and x2dot = 0,

    x3ref - x3 = (dk_l/m_t x3ref - 2 lambda d) / (lambda^2 + dk_l/m_t).
    With dk_l = 0 it is (13), e = -2d/lambda; with d = 0 it is (12).
    """
    sc = Scenario.from_file(CONFIG.format("fig2"), duration=0.3)
    dk = np.array([0.0, 25000.0, 0.0, 25000.0, -25000.0])
    d = np.array([0.0, 0.0, 0.1, 0.1, 0.05])
    batch, shape = sweep(sc, dk_l=dk, d=d)
    tr = simulate(batch, shape)
    lam = 50.0
    predicted = (dk / MT * X3_REF - 2 * lam * d) / (lam**2 + dk / MT)
    measured = X3_REF - tail_mean(tr.x[..., 2])
    # Tolerance: in discrete time sigma chatters in a band |sigma| <= W T_e (70 N); an offset of
    # its mean inside half that band moves the equilibrium by (W T_e / 2) / (C3 + k_l + dk_l),
    # about 0.2 mm (1 % of the 2 cm error of Figure 2).
    c = batch.controller
    assert isinstance(c, LinearSMC)
    band = c.W * sc.te / 2 / (c.C3 + c.servo.kl + dk)
    assert np.all(np.abs(measured - predicted) <= band)
    # The paper's Figure 2 case: more than 2 cm of error.
    assert measured[3] > 0.02


def test_second_order_smc_error_is_d_over_h() -> None:
    """Eq. (27): on sigma_h = 0, e3 = x3 - x3ref -> d/h whatever dk_l (robust to it)."""
    sc = Scenario.from_file(CONFIG.format("fig3"), duration=0.25)
    d = np.array([0.1, 0.1, 0.05, -0.1])
    dk = np.array([25000.0, 0.0, -25000.0, 25000.0])
    h = np.array([100.0, 100.0, 50.0, 100.0])
    batch, shape = sweep(sc, dk_l=dk, d=d, h=h)
    tr = simulate(batch, shape)
    measured = tail_mean(tr.x[..., 2]) - X3_REF
    # Tolerance: e3 = (sigma_h + d)/h at rest, and sigma_h chatters at Te = 20 us in a band of
    # about +/-0.01 m/s (standard deviation 0.002-0.011 m/s measured over these runs, driven by
    # W2 sign(z2)); the mean stays inside it, so |e3 - d/h| <= 0.01/h (0.1 mm for h = 100).
    assert np.all(np.abs(measured - d / h) <= 0.01 / h)
    assert measured[0] == pytest.approx(0.001, rel=0.01)  # Figure 3: 0.1 cm


@pytest.mark.parametrize("name", ["fig4", "fig5"])
def test_nested_smc_steady_state(name: str) -> None:
    """Section 3: the nested SMC removes the error that d and dk_l cause in Figures 2-3.

    sign(): zero error up to the chattering limit cycle (its mean stays within 0.2 mm, 0.1 % of
    the step; the cycle itself is about +/-0.5 mm at Te = 20 us).
    tanh(): a small closed-form residual. With x2 = -d and x2dot = 0 at rest, (28) gives
    tanh(mu_s1 sigma_1) = (W3 d - dk_l x3/m_t)/W1, then (31) gives
    W3 e + W2 tanh(mu_e e) = d + sigma_1, solved for e by bisection; 5 % tolerance covers the
    neglected outer-surface offset atanh(.)/mu_sigma.
    """
    sc = Scenario.from_file(CONFIG.format(name))
    tr = simulate(sc)
    e = float(tail_mean(tr.x[..., 2])) - X3_REF
    c = sc.controller
    assert isinstance(c, NestedSMC)
    if name == "fig4":
        assert abs(e) < 2e-4
        return
    d, dk = 0.1, 25000.0
    sigma1 = math.atanh((c.W3 * d - dk * X3_REF / MT) / c.W1) / c.mu_sigma1
    lo, hi = 0.0, 0.01
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        f = c.W3 * mid + c.W2 * math.tanh(c.mu_e * mid) - (d + sigma1)
        lo, hi = (mid, hi) if f < 0 else (lo, mid)
    assert e == pytest.approx(lo, rel=0.05)
    assert abs(e) < 1e-3  # and far below the 2 cm of Figure 2


def nominal_scenario(name: str, samples: int) -> Scenario:
    """The scenario on the plant the law was designed for: no d, no dk_l, leakage as designed.

    The linear law (10) neglects leakage (alpha -> 0); (16) and (35) model it as alpha x1,
    i.e. gamma -> 0 in (1).
    """
    sc = Scenario.from_file(CONFIG.format(name), duration=samples * 2e-5)
    servo = sc.plant.servo
    servo = dataclasses.replace(servo, alpha=1e-30) if name == "fig2" else \
        dataclasses.replace(servo, gamma=1e-30)
    plant = dataclasses.replace(sc.plant, servo=servo, dk_l=0.0, disturbance=type(
        sc.plant.disturbance)(0.0))
    return dataclasses.replace(sc, plant=plant)


@pytest.mark.parametrize("name", ["fig2", "fig4"])
def test_reaching_law_is_realised(name: str) -> None:
    """(9) and (34) impose sigma_dot = -W sign(sigma): sigma falls at exactly W per second."""
    sc = nominal_scenario(name, 50)
    tr = simulate(sc)
    c = sc.controller
    x = tr.x
    sigma = c.surface(x) if isinstance(c, LinearSMC) else c.surface(x, x[..., 2])
    assert np.all(np.sign(sigma) == np.sign(sigma[0]))  # still reaching
    slope = np.diff(sigma) / sc.te
    # 1 %: u is solved so that sigma_dot(t_k) = -W and then held over T_e (zero-order hold);
    # sigma_dot drifts by about 0.3 % of W across one period as x1 moves.
    np.testing.assert_allclose(slope, -c.W * np.sign(sigma[0]), rtol=1e-2)


def test_second_order_law_realises_its_z_dynamics() -> None:
    """(19) on the nominal plant gives (20) without Delta a1:
    z2_dot = -K1 z1 - K2 z2 - W1 sign z1 - W2 sign z2, checked by finite differences."""
    sc = nominal_scenario("fig3", 200)
    tr = simulate(sc)
    c = sc.controller
    assert isinstance(c, SecondOrderSMC)
    z1, z2 = c.sliding_variables(tr.x)
    rhs = -c.K1 * z1 - c.K2 * z2 - c.W1 * np.sign(z1) - c.W2 * np.sign(z2)
    z2_dot = np.diff(z2) / sc.te
    # Compare away from sign switches (the forward difference straddles them there).
    steady = (np.sign(z1[:-1]) == np.sign(z1[1:])) & (np.sign(z2[:-1]) == np.sign(z2[1:]))
    assert steady.sum() > 150
    # 2 % of the largest term: the same zero-order-hold drift as for sigma (u held over T_e
    # while z2_dot moves by ~1.5 % per period here); a wrong a1 or a2 is off by far more.
    scale = np.abs(rhs).max()
    np.testing.assert_allclose(z2_dot[steady], rhs[:-1][steady], atol=2e-2 * scale)


def test_valve_inversion_branches_follow_the_sign_of_n() -> None:
    """(9)/(34): u >= 0 uses sqrt(P_d - x1), u < 0 uses sqrt(P_d + x1) (errata E1)."""
    p = ServoParams()
    c = 4 * p.B * p.S * p.k / p.Vt
    x1 = 1e7
    u, guard = invert_valve(np.array([1e5, -1e5]), np.array([x1, x1]), p)
    np.testing.assert_allclose(u, [1e5 / (c * math.sqrt(p.Pd - x1)),
                                   -1e5 / (c * math.sqrt(p.Pd + x1))])
    assert not guard.any()


@pytest.mark.parametrize(
    ("params", "name"),
    [
        ({"variant": "pid"}, "variant"),
        ({"variant": "linear_smc", "linear_smc.W": -1.0}, "linear_smc.W"),
        ({"variant": "linear_smc", "linear_smc.lambda": float("nan")}, "linear_smc.lambda"),
        ({"variant": "nested_smc", "nested_smc.W5": 1.0}, "nested_smc.W5"),
        ({"variant": "nested_smc_tanh", "nested_smc_tanh.mu_e": 0.0}, "nested_smc_tanh.mu_e"),
        ({"variant": "nested_smc", "model.S": 0.0}, "model.S"),
        # beyond a million times the default: lambda^2 m_t of (7) overflowed (a traceback)
        ({"variant": "linear_smc", "linear_smc.lambda": 1e200}, "linear_smc.lambda"),
        ({"variant": "nested_smc_tanh", "nested_smc_tanh.mu_e": 2.1e9}, "nested_smc_tanh.mu_e"),
        ({"variant": "second_order_smc", "second_order_smc.h": 1.01e8}, "second_order_smc.h"),
    ],
)
def test_bad_controller_parameters(params: dict[str, object], name: str) -> None:
    with pytest.raises(ParameterError) as err:
        make_controller(params)
    assert f"'{name}'" in str(err.value)


def test_gains_up_to_a_million_times_the_defaults_are_accepted() -> None:
    law = make_controller({"variant": "linear_smc", "linear_smc.lambda": 5e7})
    assert isinstance(law, LinearSMC) and law.lam == 5e7
