"""The compiled cores (hydro_bringup.closed_loop.compiled_loop) give the Python cores' samples
bit for bit.

Every Trajectory field is compared exactly (states, estimates, commands, currents, guard and
saturation counts, diverged_at): for every scenario in config/, with each disturbance kind and
RK4 substeps, with every sensor fault and the coil fault, in a stressed run that hits the guards
and diverges, and for batches; and the nodes' per-sample kernels (hydro_plant.compiled.PlantStep,
hydro_observer.compiled.ObserverStep, hydro_controller.compiled.LawStep), compiled and as their
Python fallback, replaying the engine's loop sample by sample as the nodes call them. No timing
here: speed is `hydro bench`'s.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hydro_bringup.closed_loop import compiled_loop as compiled
from hydro_bringup.closed_loop.engine import Trajectory, simulate, sweep
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_controller.compiled import LawStep
from hydro_msgs_py.scenario import load_params_file
from hydro_observer.compiled import ObserverStep
from hydro_plant.compiled import PlantStep
from hydro_plant.faults import FaultConfig
from hydro_plant.limits import rated
from hydro_plant.model import saturate

CONFIG = Path(__file__).resolve().parents[3] / "config"
SCENARIOS = sorted(p.stem for p in CONFIG.glob("fig*.yaml"))
DURATION = 0.02  # 1000 samples at Te = 20 us


@pytest.fixture(scope="module", autouse=True)
def _numba() -> None:
    if not compiled.available():
        pytest.fail("numba is pinned in requirements.txt: the compiled cores must be available")


def assert_identical(python: Trajectory, fast: Trajectory) -> None:
    for field in dataclasses.fields(Trajectory):
        a, b = getattr(python, field.name), getattr(fast, field.name)
        assert a.shape == b.shape, field.name
        assert a.dtype == b.dtype, field.name
        # equal_nan: a diverged run's NaN states must be NaN in both (NaN != NaN otherwise)
        assert np.array_equal(a, b, equal_nan=True), (
            f"{field.name}: first difference at {np.argwhere(a != b)[:1].tolist()}")


def scenario(name: str, duration: float = DURATION, **overrides: dict[str, Any]) -> Scenario:
    """config/<name>.yaml with parameters replaced per node: node='{"key": value}'."""
    per_node = load_params_file(CONFIG / f"{name}.yaml")
    for node, values in overrides.items():
        per_node[f"/{node}"] = {**per_node.get(f"/{node}", {}), **values}
    return Scenario.from_params(per_node, duration)


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_is_bit_identical(name: str) -> None:
    sc = scenario(name)
    assert_identical(simulate(sc, compiled=False), simulate(sc))


DISTURBANCES = {
    "step": {"disturbance.kind": "step", "disturbance.value": -0.07, "disturbance.t_step": 0.006},
    "sine": {"disturbance.kind": "sine", "disturbance.amplitude": 0.1,
             "disturbance.frequency": 120.0, "disturbance.offset": 0.02},
    "piecewise": {"disturbance.kind": "piecewise", "disturbance.times": [0.002, 0.01, 0.015],
                  "disturbance.values": [0.1, -0.05, 0.0]},
}


@pytest.mark.parametrize("kind", sorted(DISTURBANCES))
@pytest.mark.parametrize("name", ["fig2", "fig7"])
def test_disturbances_and_substeps(name: str, kind: str) -> None:
    sc = scenario(name, hydro_plant={**DISTURBANCES[kind], "substeps": 3})
    assert_identical(simulate(sc, compiled=False), simulate(sc))


FAULTS = {
    "bias_quantized": {"faults.bias": 2e-4, "faults.quantization": 1e-6},
    "noisy_delayed": {"faults.seed": 7, "faults.noise_std": 2e-6,
                      "faults.pressure_noise_std": 3e4, "faults.delay_samples": 3},
    "dropped_coil": {"faults.seed": 11, "faults.drop_probability": 0.2,
                     "faults.coil_open_at": 0.015},
    "all": {"faults.seed": 3, "faults.bias": -1e-4, "faults.noise_std": 1e-6,
            "faults.quantization": 5e-7, "faults.delay_samples": 2,
            "faults.drop_probability": 0.1, "faults.pressure_noise_std": 1e4,
            "faults.coil_open_at": 0.012},
}


@pytest.mark.parametrize("fault", sorted(FAULTS))
@pytest.mark.parametrize("name", ["fig5", "fig7"])
def test_faults(name: str, fault: str) -> None:
    """fig5 feeds the law the (faulted) measured pressure and position, fig7 the observer
    (0.1 s: in its first 20 ms fig7's gated, saturated observer does not see a bias)."""
    sc = scenario(name, 0.1, hydro_plant=FAULTS[fault])
    python = simulate(sc, compiled=False)
    assert_identical(python, simulate(sc))
    clean = simulate(scenario(name, 0.1))
    assert not np.array_equal(python.z_hat, clean.z_hat)  # the faults acted


def test_guards_saturation_and_divergence() -> None:
    """An estimate far beyond the supply pressure (observer and controller root guards), the
    valve rating acting, and a run that leaves the stroke: counted alike, diverged alike."""
    sc = scenario("fig2", 0.06, hydro_observer={"initial_state": [4e7, 0.0, 0.0]},
                  hydro_controller={"state_source": "observer", "u_max": 0.0},
                  hydro_plant={"u_max": 0.002, "initial_state": [0.0, 30.0, 0.28]})
    python = simulate(sc, compiled=False)
    assert_identical(python, simulate(sc))
    assert python.plant_guards > 0 and python.observer_guards > 0 and python.controller_guards > 0
    assert python.saturated > 0 and python.diverged_at >= 0


@pytest.mark.parametrize("name", ["fig2", "fig3", "fig4"])
def test_batch_is_bit_identical(name: str) -> None:
    """A batch of sign() laws and a sign() observer: numpy's array tanh is not libm's, so a
    Python batch with tanh differs from its own single runs in the last bits (numeric.py)."""
    sc = scenario(name, 0.01, hydro_observer={"phi1": 0.0, "phi2": 0.0, "phi3": 0.0})
    gain = {"fig2": "W", "fig3": "W1", "fig4": "W3"}[name]
    base = getattr(sc.controller, gain)
    batch, shape = sweep(sc, dk_l=np.array([[0.0], [25000.0]]), d=np.array([0.05, 0.1, 0.0]),
                         **{gain: np.array([base, 1.1 * base, 0.9 * base])})
    assert shape == (2, 3)
    assert_identical(simulate(batch, shape, compiled=False), simulate(batch, shape))


def test_compiled_batch_equals_compiled_single_runs() -> None:
    """With tanh (fig7) the compiled batch is its compiled single runs, run by run."""
    sc = scenario("fig7", 0.01)
    d = np.array([0.1, -0.05])
    batch, shape = sweep(sc, d=d)
    together = simulate(batch, shape)
    for i, value in enumerate(d):
        alone = simulate(sweep(sc, d=np.array(value))[0])
        np.testing.assert_array_equal(together.x[:, i], alone.x)
        np.testing.assert_array_equal(together.z_hat[:, i], alone.z_hat)
        np.testing.assert_array_equal(together.u[:, i], alone.u)


def test_progress_reaches_the_end() -> None:
    seen: list[tuple[int, int]] = []
    sc = scenario("fig7", 0.4)
    tr = simulate(sc, progress=lambda k, n: seen.append((k, n)))
    assert seen[-1] == (sc.samples, sc.samples) and len(seen) > 1
    assert tr.x.shape == (sc.samples, 3)


@pytest.mark.parametrize(("how", "prefix", "env", "warning"), [
    ("disabled", "", {"HYDRO_COMPILED": "0"}, "HYDRO_COMPILED=0"),
    ("no numba", "import sys; sys.modules['numba'] = None; ", {}, "numba is not importable"),
])
def test_without_compiled_cores_one_warning_and_the_python_cores(
        how: str, prefix: str, env: dict[str, str], warning: str) -> None:
    """HYDRO_COMPILED=0 or numba missing: one warning line, and the Python cores run."""
    code = (prefix + "import numpy as np; "
            "from hydro_bringup.closed_loop.engine import simulate; "
            "from hydro_bringup.closed_loop.scenario import Scenario; "
            f"sc = Scenario.from_file({str(CONFIG / 'fig7.yaml')!r}, duration=0.002); "
            "a, b = simulate(sc), simulate(sc, compiled=False); "
            "print(np.array_equal(a.x, b.x), a.x.shape)")
    clean = {k: v for k, v in os.environ.items() if k != "HYDRO_COMPILED"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**clean, **env}, timeout=120, check=True)
    assert done.stdout.split() == ["True", "(100,", "3)"], how
    warned = [line for line in done.stderr.splitlines() if warning in line]
    assert len(warned) == 1 and "Python cores" in warned[0], done.stderr


def test_the_engine_and_its_batches_run_compiled_by_default(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Else every comparison above would compare the Python cores with themselves."""
    calls: list[tuple[int, ...]] = []
    real = compiled.simulate

    def counted(scenario: Scenario, batch_shape: tuple[int, ...] = (),
                progress: Any = None) -> dict[str, Any]:
        calls.append(batch_shape)
        return real(scenario, batch_shape, progress)

    monkeypatch.setattr(compiled, "simulate", counted)
    sc = scenario("fig7", 0.002)
    simulate(sc)
    simulate(*sweep(sc, d=np.array([0.1, 0.05])))
    simulate(sc, compiled=False)
    assert calls == [(), (2,)]


def test_the_cache_key_covers_every_compiled_source() -> None:
    """numba checks only compiled.py's own timestamp: the digest in the key must cover the
    module of every function the loop compiles, or an edited core could load a stale loop."""
    covered = {m.__name__ for m in compiled.CORES} | {compiled.__name__}
    assert {f.__module__ for f in compiled.JITTED} <= covered


@dataclasses.dataclass(frozen=True)
class Delegating:
    """A Controller of the protocol's own (any object with `command`): not compiled."""

    law: Any

    @property
    def servo(self) -> Any:
        return self.law.servo

    @property
    def x3_ref(self) -> float:
        return float(self.law.x3_ref)

    def command(self, xhat: Any, y: Any) -> Any:
        return self.law.command(xhat, y)


def test_a_controller_of_its_own_runs_as_python() -> None:
    sc = scenario("fig7", 0.004)
    own = dataclasses.replace(sc, controller=Delegating(sc.controller))
    assert compiled.supports(sc) and not compiled.supports(own)
    assert_identical(simulate(own), simulate(sc))


# --- the nodes' per-sample kernels --------------------------------------------------------

STEP_DURATION = 0.01  # 500 samples at Te = 20 us


def replay(sc: Scenario, compiled: bool) -> dict[str, np.ndarray]:
    """engine.simulate's loop through the nodes' steps (no sensor faults: y = x3)."""
    plant, observer, law = PlantStep(sc.plant), ObserverStep(sc.observer), LawStep(sc.controller)
    if not compiled:
        plant.kernel, law.kernel = None, None
        observer._estimate = observer._advance = None
    else:
        assert plant.kernel is not None and law.kernel is not None
        assert observer._estimate is not None and observer._advance is not None
    x1, x2, x3 = (float(v) for v in sc.x0)
    z1, z2, z3 = (float(v) for v in sc.z0)
    s_filtered, te, limit = 0.0, sc.te, sc.plant.current_limit
    out: dict[str, list[object]] = {"x": [], "z_hat": [], "u": [], "u_applied": []}
    for k in range(sc.samples):
        y = x3
        zt = observer.estimate(z1, z2, z3, s_filtered, y)
        if sc.state_source == "observer":
            u, _ = law.command(*zt, y)
        else:
            u, _ = law.command(x1, x2, y, y)
        u_applied, _ = saturate(u, limit)
        for name, value in (("x", (x1, x2, x3)), ("z_hat", zt), ("u", u),
                            ("u_applied", u_applied)):
            out[name].append(value)
        x1, x2, x3, _ = plant.step(x1, x2, x3, u_applied, k * te, te)
        z1, z2, z3, s_filtered, _ = observer.advance(z1, z2, z3, s_filtered, rated(u), y, te)
    return {name: np.array(values) for name, values in out.items()}


def assert_replayed(sc: Scenario) -> None:
    engine = simulate(sc, compiled=False)
    for kernels in (True, False):
        steps = replay(sc, kernels)
        for name, values in steps.items():
            reference = getattr(engine, name)
            assert np.array_equal(reference, values), (
                f"{name} (compiled={kernels}): first difference at "
                f"{np.argwhere(reference != values)[:1].tolist()}")


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_step_by_step(name: str) -> None:
    # the replay measures y = x3: a scenario's sensor faults (fig7_encoder) are left out
    sc = scenario(name, STEP_DURATION)
    assert_replayed(dataclasses.replace(sc, faults=FaultConfig()))


@pytest.mark.parametrize("kind", sorted(DISTURBANCES))
def test_disturbances_and_substeps_step_by_step(kind: str) -> None:
    assert_replayed(scenario("fig7", STEP_DURATION, hydro_plant={**DISTURBANCES[kind],
                                                            "substeps": 3}))


def test_the_replay_can_fail() -> None:
    """A law off by one ulp in its gain makes the replay differ: the comparison sees it."""
    sc = scenario("fig7", 0.002)
    other = scenario("fig7", 0.002, hydro_controller={
        "nested_smc_tanh.W": float(np.nextafter(4.5e6, 5e6))})
    with pytest.raises(AssertionError, match="first difference"):
        engine = simulate(sc, compiled=False)
        steps = replay(other, True)
        for name, values in steps.items():
            assert np.array_equal(getattr(engine, name), values), f"{name}: first difference"


@pytest.mark.parametrize("name", ["fig3", "fig7"])
def test_a_lagging_valve_is_bit_identical_in_every_form(name: str) -> None:
    """The spool lag (valve.bandwidth) in the Python loop, the compiled loop and the nodes'
    kernels; a batch's compiled runs are the single runs."""
    sc = scenario(name, STEP_DURATION, hydro_plant={"valve.bandwidth": 100.0})
    assert sc.plant.valve_bandwidth == 100.0
    assert_identical(simulate(sc, compiled=False), simulate(sc))
    assert_replayed(sc)
    lagged = simulate(sc)
    assert not np.array_equal(lagged.x, simulate(scenario(name, STEP_DURATION)).x)
