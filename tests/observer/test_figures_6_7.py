"""Figures 6 and 7 with the observer designed from its conditions: steady estimates, a
controller fed by them that rests at x3ref on a constant current, with and without saturation.

Closed forms (docs/reproduction.md, docs/errata.md E11, E18-E20):
- at rest (x2 = -d, e3 = 0) the boundary-layer injections settle at their equivalent values, so
  z~2 - x2 = d (44) and z~1 - x1 = (b d - dk_l x3)/S (49) hold exactly;
- the law fed z~ sees the flow-balance mismatch M of (50') at rest; its tanh reaching law then
  rests where W tanh(mu_sigma sigma) = M, which fixes sigma, sigma_1 and the position error e.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from hydro_bringup.analysis.metrics import tail_length
from hydro_bringup.closed_loop.engine import Trajectory, simulate
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_controller.laws import NestedSMC

CONFIG = Path(__file__).resolve().parents[2] / "config"
D, DK = 0.1, 25000.0
BLOCK = 500  # samples in 10 ms at Te = 20 us


def _run(name: str, u_max: float | None = None, **controller: float) -> tuple[Scenario,
                                                                             Trajectory]:
    sc = Scenario.from_file(CONFIG / f"{name}.yaml")
    ctrl = sc.controller
    if u_max is not None:  # -p u_max:=... reaches the plant and the controller alike
        sc = dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, u_max=u_max))
        ctrl = dataclasses.replace(ctrl, u_max=u_max)  # type: ignore[type-var]
    sc = dataclasses.replace(sc, controller=dataclasses.replace(ctrl, **controller))
    return sc, simulate(sc)


@pytest.fixture(scope="module")
def fig7() -> tuple[Scenario, Trajectory]:
    return _run("fig7")


@pytest.fixture(scope="module")
def fig7_unsaturated() -> tuple[Scenario, Trajectory]:
    return _run("fig7", u_max=0.0)


def rest_error(law: NestedSMC, x3: float) -> float:
    """The closed-form resting error x3 - x3ref of the observer-fed tanh law (see module doc).

    The plant's flow balance at rest fixes the holding current u (u < 0: the rod pushes the
    oil back against x2 = -d): k u sqrt(P_d + x1) = alpha x1/(1 + gamma|u|) - S d, with
    S x1 = (k_l + dk_l) x3 - b d. The law computes M = -S (4B/V_t)(k u sqrt(P_d + z~1) -
    alpha z~1) at z~1 = x1 + (b d - dk_l x3)/S, z~2 = 0.
    """
    p = law.servo
    x1 = ((p.kl + DK) * x3 - p.b * D) / p.S
    u = 0.0
    for _ in range(100):  # a contraction: |d/du| ~ 0.1
        u = (p.alpha * x1 / (1.0 + p.gamma * abs(u)) - p.S * D) / (p.k * math.sqrt(p.Pd + x1))
    z1 = x1 + (p.b * D - DK * x3) / p.S
    m = -4.0 * p.B * p.S / p.Vt * (p.k * u * math.sqrt(p.Pd + z1) - p.alpha * z1)
    sigma = math.atanh(m / law.W) / law.mu_sigma
    sigma1 = math.atanh(sigma / (p.mt * law.W1)) / law.mu_sigma1
    e = sigma1 / (law.W3 + law.W2 * law.mu_e)  # tanh(mu_e e) = mu_e e to 1e-6 at e ~ 1 um
    return e


def _tail(tr: Trajectory) -> slice:
    return slice(tr.t.size - tail_length(tr.t.size), None)


@pytest.mark.parametrize("case", ["fig7", "fig7_unsaturated"])
def test_figure_7_rests_at_the_reference_on_a_constant_current(
    case: str, request: pytest.FixtureRequest
) -> None:
    """|x3 - x3ref| <= 0.05 mm over the tail, at the closed-form resting error (0.69 um) to 2 %;
    the tail's current is constant: peak to peak <= 0.1 mA, chattering index <= 0.01. The same
    with the 10 mA rating and without (`-p u_max:=0.0`)."""
    sc, tr = request.getfixturevalue(case)
    assert not tr.diverged() and int(tr.plant_guards) == 0
    tail = _tail(tr)
    e = tr.x[tail, 2] - sc.controller.x3_ref
    assert np.abs(e).max() <= 0.05e-3
    law = sc.controller
    assert isinstance(law, NestedSMC)
    expected = rest_error(law, sc.controller.x3_ref)
    assert 0.5e-6 < expected < 1e-6
    assert e.mean() == pytest.approx(expected, rel=0.02)
    u = tr.u[tail]
    assert np.ptp(u) <= 0.1e-3
    assert np.mean(np.abs(np.diff(u))) / np.sqrt(np.mean(u**2)) <= 0.01


def test_saturated_and_unsaturated_runs_rest_at_the_same_place(
    fig7: tuple[Scenario, Trajectory], fig7_unsaturated: tuple[Scenario, Trajectory]
) -> None:
    """The rest point does not depend on the path: the two tails agree to 1 nm and 1 uA."""
    (_, sat), (_, free) = fig7, fig7_unsaturated
    tail = _tail(sat)
    assert abs(sat.x[tail, 2].mean() - free.x[tail, 2].mean()) < 1e-9
    assert abs(sat.u[tail].mean() - free.u[tail].mean()) < 1e-6
    assert np.abs(free.u).max() > 0.01  # without the rating the transient does exceed it


def test_anti_windup_controller_observer_and_valve_share_one_current(
    fig7: tuple[Scenario, Trajectory]
) -> None:
    """The law limits its own command to the 10 mA rating: the valve never has to clip it, so
    the current the observer advances with (the command) is the one the valve gets."""
    sc, tr = fig7
    rating = sc.plant.u_max
    assert rating == sc.controller.u_max == 0.01  # type: ignore[attr-defined]
    assert np.abs(tr.u).max() == rating  # the limit acts in the transient
    np.testing.assert_array_equal(tr.u, tr.u_applied)
    assert int(tr.saturated) == 0


def test_below_the_estimate_feedback_condition_the_loop_finds_no_rest() -> None:
    """(50'): at rest the law must dominate the mismatch M = 2.93e6 N/s. With W = 2.5e6 < M the
    tanh reaching law cannot balance it and x3 drifts off by millimetres."""
    sc, tr = _run("fig7", W=2.5e6)
    law = sc.controller
    assert isinstance(law, NestedSMC)
    with pytest.raises(ValueError):  # atanh(M/W) with M > W: no resting point exists
        rest_error(law, law.x3_ref)
    assert abs(tr.x[_tail(tr), 2].mean() - law.x3_ref) > 1e-3


def test_figure_6_observer_is_steady() -> None:
    """Figure 6: z3 converges from 10 cm by 0.1 s ((41)-(42): 10 cm / L3) and stays within
    1 mm of x3 from then on; over the tail, every 10 ms block mean of z~1 - x1 is within 1.5 bar
    of (49) and of z~2 - x2 within 0.1 % of d. (The gated sign observer with the printed L1 burst
    every ~25 ms: block means from -70 to -15 bar.)"""
    sc, tr = _run("fig6")
    x, z = tr.x, tr.z_hat
    e3 = np.abs(z[:, 2] - x[:, 2])
    converged = int(np.argmax(e3 <= 1e-3))
    assert 0 < tr.t[converged] < 0.1
    assert e3[converged:].max() <= 1e-3
    tail = _tail(tr)
    p = sc.plant.servo
    predicted = (p.b * D - DK * x[tail, 2].mean()) / p.S
    assert predicted == pytest.approx(-32.99e5, abs=0.01e5)
    blocks1 = (z[tail, 0] - x[tail, 0]).reshape(-1, BLOCK).mean(axis=1)
    blocks2 = (z[tail, 1] - x[tail, 1]).reshape(-1, BLOCK).mean(axis=1)
    assert np.abs(blocks1 - predicted).max() <= 1.5e5
    assert np.abs(blocks2 - D).max() <= 1e-4


def test_printed_observer_gain_bursts() -> None:
    """The contrast: with L1 = 1000 (52) is violated by 1.6e9 and z1 cannot follow x1: the
    10 ms block means of z~1 - x1 spread over more than 10 bar."""
    sc = Scenario.from_file(CONFIG / "fig6_gated.yaml")
    tr = simulate(sc)
    tail = _tail(tr)
    blocks = (tr.z_hat[tail, 0] - tr.x[tail, 0]).reshape(-1, BLOCK).mean(axis=1)
    assert np.ptp(blocks) > 10e5
