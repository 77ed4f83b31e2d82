"""Figure 7 on a realistic encoder (config/fig7_encoder.yaml), the observer's filtered layer
and its blended valve model near u = 0, on the compiled direct engine."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_msgs_py.scenario import load_params_file
from hydro_observer.smo import SlidingModeObserver, smo_valve_flow

CONFIG = Path(__file__).resolve().parents[3] / "config"
GRID = list(itertools.product((0.0, 0.05, 0.1), (0.0, 25000.0, 50000.0), (0.05, 0.2, 0.28)))


def _scenario(name: str, duration: float, **sections: dict[str, Any]) -> Scenario:
    per = load_params_file(CONFIG / f"{name}.yaml")
    for node, values in sections.items():
        per["/**" if node == "all" else f"/{node}"].update(values)
    return Scenario.from_params(per, duration)


def _feasible(d: float, dk_l: float, x3_ref: float, sc: Scenario) -> bool:
    """The rest pressure ((k_l + dk_l) x3ref - b d)/S within +-P_d: the valve can hold it."""
    p = sc.plant.servo
    return abs(((p.kl + dk_l) * x3_ref - p.b * d) / p.S) < p.Pd


def _tail(sc: Scenario, fraction: float = 0.1) -> tuple[float, float]:
    """(max abs(x3 - x3ref), peak to peak of u) over the last ``fraction`` of the run."""
    tr = simulate(sc)
    assert not tr.diverged()
    k = int(round(sc.samples * (1.0 - fraction)))
    return (float(np.max(np.abs(tr.x[k:, 2] - sc.controller.x3_ref))),
            float(np.ptp(tr.u[k:])))


def _grid(name: str, duration: float, seeds: tuple[int, ...], **extra: dict[str, Any]
          ) -> list[tuple[float, float, float, int, float, float]]:
    rows = []
    for d, dk_l, x3_ref in GRID:
        for seed in seeds:
            plant = {"disturbance.value": d, "dk_l": dk_l, "faults.seed": seed,
                     **extra.get("hydro_plant", {})}
            sc = _scenario(name, duration, hydro_plant=plant, all={"x3_ref": x3_ref},
                           hydro_observer=extra.get("hydro_observer", {}))
            if _feasible(d, dk_l, x3_ref, sc):
                rows.append((d, dk_l, x3_ref, seed, *_tail(sc)))
    return rows


def test_figure_7_holds_on_a_realistic_encoder() -> None:
    """Over the last 0.15 s of 1.5 s, 3 seeds: max error <= 0.05 mm (measured 8.7 um), current
    peak to peak <= 0.5 mA (measured 0.07-0.08 mA); over the feasible points of the grid (24 of
    27, 3 seeds each) max error <= 0.05 mm (measured 22 um). fig7.yaml on the same encoder
    fails both (59 um, 3.8 mA): the test can fail."""
    sc = _scenario("fig7_encoder", 1.5)
    assert sc.faults.noise_std == 1e-6 and sc.faults.quantization == 1e-6
    for seed in (0, 1, 2):
        error, pp = _tail(dataclasses.replace(sc, faults=dataclasses.replace(sc.faults,
                                                                             seed=seed)))
        assert error <= 5e-5 and pp <= 5e-4, (seed, error, pp)
    rows = _grid("fig7_encoder", 1.5, (0, 1, 2))
    assert len(rows) == 24 * 3
    assert max(r[4] for r in rows) <= 5e-5, max(rows, key=lambda r: r[4])
    plain = _scenario("fig7", 1.5, hydro_plant={"faults.noise_std": 1e-6,
                                                "faults.quantization": 1e-6})
    assert _tail(plain)[1] > 5e-4


def test_the_encoder_design_on_a_clean_sensor_rests_near_the_reference() -> None:
    """Its cost: the clean-sensor rest error 8.6 um (fig7.yaml: 0.69 um); bound 10 um."""
    sc = _scenario("fig7_encoder", 1.0, hydro_plant={"faults.noise_std": 0.0,
                                                     "faults.quantization": 0.0})
    error, pp = _tail(sc)
    assert 1e-6 < error <= 1e-5 and pp <= 1e-9


def test_the_output_filter_low_passes_the_layer_in_use() -> None:
    """output_filter_tau with phi3 > 0 filters tanh(e3/phi3), the injection that acts: Figure
    7 with a 1 ms filter rests within 0.05 mm (low-passing sign(e3) instead, it rested 82 mm
    off)."""
    sc = _scenario("fig7", 0.5, hydro_observer={"output_filter_tau": 1e-3})
    error, _ = _tail(sc)
    assert error <= 5e-5


def test_the_blended_valve_model_smooths_a_near_zero_holding_current() -> None:
    """fig7.yaml's d = 0.05 points of the grid: a holding current near 0 switched the
    observer's valve model between its branches (0.16-0.42 mA peak to peak); blended
    within 0.2 mA, each peak to peak <= 0.1 mA (measured 0). 1 s runs, last 0.1 s."""
    blended = [r for r in _grid("fig7", 1.0, (0,)) if r[0] == 0.05]
    assert len(blended) == 8 and max(r[5] for r in blended) <= 1e-4, blended
    literal = [r for r in _grid("fig7", 1.0, (0,), hydro_observer={"valve_blend": 0.0})
               if r[0] == 0.05]
    assert max(r[5] for r in literal) > 1e-4


def test_the_blend_leaves_figure_7_within_its_tolerance() -> None:
    """The blend acts only while abs(u) < 0.2 mA, in Figure 7 only in the transient: x3 moves by
    at most 2 um (measured 1.1 um) and the rest is the same to 1 nm and 1 nA (measured
    1e-16 m)."""
    a = simulate(_scenario("fig7", 0.5))
    b = simulate(_scenario("fig7", 0.5, hydro_observer={"valve_blend": 0.0}))
    assert np.max(np.abs(a.x[:, 2] - b.x[:, 2])) <= 2e-6
    assert np.max(np.abs(a.x[-2500:, 2] - b.x[-2500:, 2])) <= 1e-9
    assert np.max(np.abs(a.u[-2500:] - b.u[-2500:])) <= 1e-9


@pytest.mark.parametrize("x1", [-2e7, 0.0, 2.3e7])
def test_the_blended_valve_flow_is_continuous_and_unchanged_outside_its_band(x1: float
                                                                            ) -> None:
    plain, blend = SlidingModeObserver(), SlidingModeObserver(valve_blend=2e-4)
    for u in (-1e-2, -2e-4, 2e-4, 3e-4, 5e-3):
        assert smo_valve_flow(blend, x1, u) == smo_valve_flow(plain, x1, u)
    h = 1e-7  # the slope either side of u = 0: equal with the blend, apart without it
    for o, apart in ((blend, False), (plain, x1 != 0.0)):
        right = (smo_valve_flow(o, x1, h)[0] - smo_valve_flow(o, x1, 0.0)[0]) / h
        left = (smo_valve_flow(o, x1, 0.0)[0] - smo_valve_flow(o, x1, -h)[0]) / h
        assert (abs(right - left) > 0.1 * abs(right)) == apart, (o.valve_blend, left, right)
    u = np.linspace(-4e-4, 4e-4, 801)  # a batch computes what single runs do
    flow = np.array([smo_valve_flow(blend, x1, float(v))[0] for v in u])
    batch, _ = smo_valve_flow(blend, np.full(u.shape, x1), u)
    assert np.array_equal(batch, flow)
