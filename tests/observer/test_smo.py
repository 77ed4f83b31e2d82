"""The sliding-mode observer (37)-(40) against the closed forms of Section 4."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hydro_bringup.closed_loop.engine import Trajectory, simulate
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_observer.smo import SlidingModeObserver, observer_from_params
from hydro_plant.params import ParameterError, ServoParams

CONFIG = Path(__file__).resolve().parents[2] / "config"


@pytest.fixture(scope="module")
def fig7() -> tuple[Scenario, Trajectory]:
    sc = Scenario.from_file(CONFIG / "fig7.yaml")
    return sc, simulate(sc)


def test_estimate_offsets_match_eq_49(fig7: tuple[Scenario, Trajectory]) -> None:
    """At rest with e3 = 0: z~2 = x2 + d (44) and, from e2_dot = 0,
    z~1 - x1 = (b d - dk_l x3)/S (eq. (49) with its sign corrected, docs/errata.md E11):
    -32.9 bar for the paper's scenario, the "33 bar" of Figure 6."""
    sc, tr = fig7
    n = tr.x.shape[0] // 10
    x, z = tr.x[-n:], tr.z_hat[-n:]
    d, dk, p = 0.1, 25000.0, sc.plant.servo
    predicted = (p.b * d - dk * x[:, 2].mean()) / p.S
    # The boundary-layer injections (E18) settle at their equivalent values: at rest (49)
    # holds exactly; 0.01 bar is what the last nanometres of motion in the tail leave.
    assert np.abs(z[:, 0] - x[:, 0] - predicted).max() < 1e3
    assert (p.b * d - dk * 0.2) / p.S == pytest.approx(-32.94e5, abs=0.01e5)
    # z~2 = z2 + L3 tanh(e3/phi3): its equivalent value x2 + d, to 1e-5 m/s at every sample.
    assert np.abs(z[:, 1] - x[:, 1] - d).max() < 1e-5
    # The first step slides: e3 within the gate tolerance for the whole tail.
    assert np.abs(z[:, 2] - x[:, 2]).max() < sc.observer.gate_tolerance


def test_observer_fed_nested_smc_reaches_reference(fig7: tuple[Scenario, Trajectory]) -> None:
    """(46): with sigma_1 built on z~2 = x2 + d, x3 -> x3ref despite d (Figure 7)."""
    sc, tr = fig7
    assert not tr.diverged()
    n = tr.x.shape[0] // 10
    # 0.05 mm: the target (the closed form, 0.69 um: test_figures_6_7.py).
    assert abs(tr.x[-n:, 2].mean() - 0.2) < 0.05e-3
    assert tr.x[0, 2] == 0.0 and tr.z_hat[0, 2] == -0.1  # started apart, as in the paper


def test_literal_observer_feedback_diverges_and_is_flagged() -> None:
    """config/fig7_as_printed.yaml (no gating, no saturation) leaves the finite numbers;
    the engine reports where instead of returning a silently wrong run."""
    sc = Scenario.from_file(CONFIG / "fig7_as_printed.yaml")
    tr = simulate(sc)
    assert tr.diverged()
    assert 0 < int(tr.diverged_at) < sc.samples


def test_first_step_converges_in_finite_time() -> None:
    """(41)-(42): with |e2 + d| < L3, e3 reaches 0 at rate >= L3 - sup|e2 + d|: from 10 cm
    with L3 = 1 m/s it takes at least 0.1 s; the gated observer slides by 0.1 s (+10 %)."""
    sc = Scenario.from_file(CONFIG / "fig6.yaml", duration=0.12)
    tr = simulate(sc)
    e3 = np.abs(tr.z_hat[:, 2] - tr.x[:, 2])
    first = int(np.argmax(e3 < 1e-3))
    assert e3[first] < 1e-3
    assert 0.08 <= tr.t[first] <= 0.11


def test_raw_injection_equals_sign_of_e3() -> None:
    """sign(z-bar2 - z2) = sign(L3 sign(e3)) = sign(e3) in (40)."""
    obs = SlidingModeObserver(ServoParams())
    state = obs.start(np.array([1e6, 0.2, 0.1]))
    p = obs.servo
    for y in (0.15, 0.05):
        zt = obs.estimate(state, y)
        s = np.sign(y - 0.1)
        assert zt[1] == 0.2 + obs.L3 * s
        assert zt[0] == pytest.approx(1e6 + p.kl / p.S * (y - 0.1) + p.mt / p.S * obs.L2 * s)


@pytest.mark.parametrize(("name", "value"), [("L1", -1.0), ("L3", 0.0), ("gate_tolerance", -1.0),
                                             ("output_filter_tau", 5.0)])
def test_bad_observer_parameters(name: str, value: float) -> None:
    with pytest.raises(ParameterError, match=f"'{name}'"):
        observer_from_params({name: value})
