"""The direct engine: batches equal single runs, step halving is bounded, guards are counted."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from hydro_bringup.closed_loop.engine import simulate, sweep
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_plant.faults import faults_from_params
from hydro_plant.params import ParameterError

CONFIG = Path(__file__).resolve().parents[3] / "config"


def test_batch_equals_single_runs_bit_for_bit() -> None:
    """One code path for one run and many: the sign() law has no tanh, whose float and numpy
    implementations may differ in the last bit, so the match must be exact."""
    sc = Scenario.from_file(CONFIG / "fig4.yaml", duration=0.004)
    dk = np.array([0.0, 25000.0, -10000.0])
    batch, shape = sweep(sc, dk_l=dk)
    together = simulate(batch, shape)
    for i, value in enumerate(dk):
        alone = simulate(
            dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, dk_l=float(value)))
        )
        np.testing.assert_array_equal(together.x[:, i], alone.x)
        np.testing.assert_array_equal(together.u[:, i], alone.u)
        np.testing.assert_array_equal(together.z_hat[:, i], alone.z_hat)


@pytest.mark.parametrize("name", ["fig2", "fig7"])
def test_halving_the_step_changes_little(name: str) -> None:
    """Stated bound: over 0.05 s, 2 RK4 substeps instead of 1 move x3 by < 1 nm and x1 by
    < 1 Pa (of ~2e7 Pa). RK4's 4th order makes each halving ~16x smaller still."""
    sc = Scenario.from_file(CONFIG / f"{name}.yaml", duration=0.05)
    one = simulate(sc)
    two = simulate(dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, substeps=2)))
    assert np.abs(one.x[:, 2] - two.x[:, 2]).max() < 1e-9
    assert np.abs(one.x[:, 0] - two.x[:, 0]).max() < 1.0


@pytest.mark.parametrize("name", ["fig2", "fig3", "fig4", "fig5", "fig7"])
def test_halving_the_step_over_the_whole_run(name: str) -> None:
    """Over the full 0.5 s the bound depends on the law (docs/reproduction.md). A sign() law
    (fig2-4) switches on sample boundaries: halving the step may shift a switch by one sample,
    which moves x3 by at most one sample of its fastest motion, max |x3_{k+1} - x3_k|
    (72, 140, 54 um; measured 0.5, 35, 4 um); the shifts average out in the tail mean, which
    moves by < 2 um (measured 0.06, 0.47, 0.99 um). A smooth law (fig5, fig7; fig6 runs fig5's
    loop) has no switching phase: RK4's own error stays < 10 nm (measured 1 nm, 6 nm)."""
    sc = Scenario.from_file(CONFIG / f"{name}.yaml")
    one = simulate(sc)
    two = simulate(dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, substeps=2)))
    moved = np.abs(one.x[:, 2] - two.x[:, 2]).max()
    n = one.t.size // 10
    tail_shift = abs(one.x[-n:, 2].mean() - two.x[-n:, 2].mean())
    if name in ("fig5", "fig7"):
        assert moved < 1e-8
        assert tail_shift < 1e-9
    else:
        assert moved <= np.abs(np.diff(one.x[:, 2])).max()
        assert tail_shift < 2e-6


def test_guards_and_saturation_are_counted() -> None:
    """Start beyond the supply pressure: the first step ends projected onto P_d (a guard hit),
    and the load pressure stays within +-P_d from then on; a 1 mA limit saturates the Figure 2
    law."""
    sc = Scenario.from_file(CONFIG / "fig2.yaml", duration=0.002)
    sc = dataclasses.replace(
        sc, x0=np.array([350e5, 0.0, 0.0]), plant=dataclasses.replace(sc.plant, u_max=1e-3)
    )
    tr = simulate(sc)
    assert tr.plant_guards >= 1
    assert np.all(np.abs(tr.x[1:, 0]) <= sc.plant.servo.Pd) and tr.x[0, 0] == 350e5
    assert tr.saturated > 0
    assert np.all(np.abs(tr.u_applied) <= 1e-3)


def test_absurd_gains_saturate_the_pressure_within_the_supply() -> None:
    """fig2 with W = 3e12 drives the valve at its rating into a saturated chamber: the load
    pressure stays within +-P_d (before the bound RK4 overshot P_s and the graph's controller
    refused the measurement, a 30 s lockstep stall); a single run, as the nodes take it."""
    sc = Scenario.from_file(CONFIG / "fig2.yaml", duration=0.02)
    absurd, _ = sweep(sc, W=np.array(3e12))
    tr = simulate(absurd)
    pd = sc.plant.servo.Pd
    assert tr.plant_guards > 0 and int(tr.diverged_at) == -1
    assert np.max(np.abs(tr.x[..., 0])) == pd  # it gets to the bound, never past it


def test_sweep_rejects_unknown_gain() -> None:
    sc = Scenario.from_file(CONFIG / "fig2.yaml", duration=0.001)
    with pytest.raises(ParameterError, match="W9"):
        sweep(sc, W9=np.array([1.0, 2.0]))


def test_scenario_rejects_mismatched_sample_periods(tmp_path: Path) -> None:
    text = (CONFIG / "fig2.yaml").read_text()
    text = text.replace(
        "hydro_observer:\n  ros__parameters:\n",
        "hydro_observer:\n  ros__parameters:\n    Te: 1.0e-4\n",
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    with pytest.raises(ParameterError, match="Te"):
        Scenario.from_file(bad)


def test_faults_reach_the_loop_and_off_is_identity() -> None:
    """Sensor faults change what the loop sees, never the truth; a coil open circuit zeroes the
    applied current from its time on; dropped samples hold the last command."""
    sc = Scenario.from_file(CONFIG / "fig4.yaml", duration=0.01)
    clean = simulate(sc)
    faulted_params = {
        **sc.params["hydro_plant"],
        "faults.drop_probability": 0.3,
        "faults.seed": 7,
        "faults.coil_open_at": 0.008,
    }
    faulted = simulate(dataclasses.replace(sc, faults=faults_from_params(faulted_params)))
    k_open = int(round(0.008 / sc.te))
    assert np.all(faulted.u_applied[k_open:] == 0.0)
    assert np.any(faulted.u_applied[:k_open] != 0.0)
    held = faulted.u[1:] == faulted.u[:-1]
    assert 0.2 < held.mean() < 0.4  # ~30 % of samples dropped, each holds the command
    assert np.any(faulted.x != clean.x)
    off = simulate(dataclasses.replace(sc, faults=faults_from_params({})))
    np.testing.assert_array_equal(off.x, clean.x)


def test_violated_gain_conditions_are_logged(caplog: pytest.LogCaptureFixture) -> None:
    """Building a scenario checks the law's conditions: (26) can never hold (errata E6)."""
    with caplog.at_level("WARNING", logger="hydro.engine"):
        Scenario.from_file(CONFIG / "fig3.yaml", duration=0.001)
    assert any("(26)" in r.getMessage() and "VIOLATED" in r.getMessage()
               for r in caplog.records)
    caplog.clear()
    with caplog.at_level("WARNING", logger="hydro.engine"):
        Scenario.from_file(CONFIG / "fig4.yaml", duration=0.001)
    assert not caplog.records  # every nested-SMC condition holds with the shipped gains
