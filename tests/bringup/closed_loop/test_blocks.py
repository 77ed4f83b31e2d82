"""The compiled loop in blocks (hydro_bringup.closed_loop.blocks) is the one-call loop, sample
for sample: the state carried between blocks loses nothing, whatever the block sizes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hydro_bringup.closed_loop import compiled_loop as compiled
from hydro_bringup.closed_loop.blocks import BlockLoop
from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_plant.faults import SensorChain

CONFIG = Path(__file__).resolve().parents[3] / "config"
FAULTS = ("    faults: {seed: 5, bias: 1.0e-04, noise_std: 1.0e-05, quantization: 1.0e-06, "
          "delay_samples: 3, drop_probability: 0.3, pressure_noise_std: 500.0, "
          "coil_open_at: 0.004}\n")

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")


def _blocks(scenario: Scenario, sizes: list[int]) -> dict[str, np.ndarray]:
    loop = BlockLoop(scenario, max(sizes))
    parts: dict[str, list[np.ndarray]] = {"x": [], "z_hat": [], "u": [], "u_applied": [],
                                          "measured": []}
    i = 0
    while not loop.done:
        block = loop.step(sizes[i % len(sizes)])
        i += 1
        for name, values in parts.items():
            values.append(getattr(block, name).copy())
    assert loop.k == scenario.samples and loop.step(10).n == 0
    return {name: np.concatenate(values) for name, values in parts.items()}


@pytest.mark.parametrize("name", ["fig2", "fig5", "fig7", "fig7_faults"])
def test_blocks_are_the_engine_bit_for_bit(name: str, tmp_path: Path) -> None:
    """Blocks of 1, 37 and 500 samples in turn give the Python engine's samples, and the
    measurement the plant would publish: the sensor chain's, 0 in the flag column where it
    drops the sample."""
    path = CONFIG / f"{name.removesuffix('_faults')}.yaml"
    if name.endswith("_faults"):
        text = path.read_text().replace("hydro_plant:\n  ros__parameters:\n",
                                        "hydro_plant:\n  ros__parameters:\n" + FAULTS)
        path = tmp_path / f"{name}.yaml"
        path.write_text(text)
    scenario = Scenario.from_file(path, 0.01)
    got = _blocks(scenario, [1, 37, 500])
    traj = simulate(scenario, compiled=False)
    for field in ("x", "z_hat", "u", "u_applied"):
        np.testing.assert_array_equal(got[field], getattr(traj, field), err_msg=field)
    sensor = SensorChain(scenario.faults)
    for k in range(scenario.samples):
        m = sensor.measure(k, float(traj.x[k, 2]), float(traj.x[k, 0]))
        if m is None:
            assert tuple(got["measured"][k, 2:]) == (0.0, 0.0)  # nobody answers it
        else:
            assert tuple(got["measured"][k]) == (m.position, m.pressure, 1.0, 1.0)
    if name.endswith("_faults"):
        assert 0 < int((got["measured"][:, 2] == 0.0).sum()) < scenario.samples


def test_a_new_law_acts_from_the_next_block_on() -> None:
    """set_controller between blocks: the samples before are the first law's run, those after
    are computed by the new law from the state reached (its gains differ: the commands do)."""
    import dataclasses

    scenario = Scenario.from_file(CONFIG / "fig7.yaml", 0.004)
    loop = BlockLoop(scenario, 100)
    first = loop.step(100).u.copy()
    np.testing.assert_array_equal(first, simulate(scenario).u[:100])
    stiffer = dataclasses.replace(scenario.controller, W3=2 * scenario.controller.W3)
    loop.set_controller(stiffer)
    after = loop.step(100).u.copy()
    assert not np.array_equal(after, simulate(scenario).u[100:200])
    assert loop.scenario.controller is stiffer
