"""Law plugins (closed_loop.plugins, docs/controllers.md): the test laws of
tests/bringup/law_plugins, found through their entry points, run by the direct engine and the
composed rig; the plugin gets each sample's (k, y, z~1, z~2, z3) as the rig's topics carry them."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hydro_bringup.closed_loop import plugins
from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.strict import load_scenario
from hydro_bringup.composed.runner import ComposedRunner
from hydro_msgs_py import bag, convert, topics

from support.law_plugins import installed_laws

ROOT = Path(__file__).resolve().parents[3]
FIG7 = (ROOT / "config" / "fig7.yaml").read_text()
PLANT_SECTION = "hydro_plant:\n  ros__parameters:\n"
DROPS = "    faults: {seed: 3, noise_std: 1.0e-05, drop_probability: 0.2}\n"


@pytest.fixture(scope="module")
def laws(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    with installed_laws(tmp_path_factory.mktemp("laws")) as folder:
        yield folder


def _config(folder: Path, law: str, section: str = "pd_test_controller",
            gains: str = "kp: 0.05\n    kd: 0.002\n", plant: str = "") -> Path:
    assert PLANT_SECTION in FIG7
    text = FIG7.replace(PLANT_SECTION, PLANT_SECTION + f"    composed: {{law: {law}}}\n"
                        + plant, 1)
    path = folder / f"{law}_{section}_{abs(hash((gains, plant)))}.yaml"
    path.write_text(f"{text}{section}:\n  ros__parameters:\n    {gains}")
    return path


def _k(message: Any, te_ns: int) -> int:
    stamp = message.header.stamp
    return round((stamp.sec * 1_000_000_000 + stamp.nanosec) / te_ns)


def test_the_installed_laws_are_found(laws: Path) -> None:
    found = plugins.installed()
    assert {"pd_test", "pd_test_compiled"} <= set(found)
    assert plugins.law_class("pd_test").NODE_NAME == "pd_test_controller"


def test_compiled_and_python_forms_and_engines_give_one_trajectory(laws: Path) -> None:
    """The Python and the compiled form, each in the compiled loop and in the Python
    reference loop: four runs, one trajectory to the bit; the built-in law's is another."""
    runs = {}
    for law in ("pd_test", "pd_test_compiled"):
        scenario = load_scenario(_config(laws, law, plant=DROPS), duration=0.02)
        assert scenario.law is not None and scenario.law.values["kp"] == 0.05
        for compiled in (True, False):
            runs[law, compiled] = simulate(scenario, compiled=compiled)
    first = runs["pd_test", False]
    assert first.diverged_at == -1
    for trajectory in runs.values():
        for name in ("x", "z_hat", "u", "u_applied"):
            np.testing.assert_array_equal(getattr(trajectory, name), getattr(first, name))
    builtin = simulate(load_scenario(ROOT / "config" / "fig7.yaml", duration=0.02))
    assert not np.array_equal(builtin.u, first.u)  # the plugin commanded, not the file's law


@pytest.mark.parametrize("law", ["pd_test", "pd_test_compiled"])
def test_the_composed_rig_runs_the_plugin_as_the_engine_does(laws: Path, tmp_path: Path,
                                                             law: str) -> None:
    """Composed lockstep (blocks smaller than the run) == the direct engine, bit for bit,
    and the plugin was called with exactly the (k, y, z~1, z~2, z3) the position and
    estimate topics carry for each published sample (a dropped one: no call)."""
    config = _config(laws, law, plant=DROPS)
    scenario = load_scenario(config, duration=0.02)
    expected = simulate(scenario)
    with ComposedRunner(config, tmp_path / "bag", duration=0.02, timing="lockstep",
                        faces=False, block=300) as runner:
        result = runner.run()
        calls = runner.loop.plugin_law.calls
    assert result.ok, result.status_line()
    te_ns = convert.period_ns(scenario.te)
    got: dict[str, dict[int, Any]] = {}
    for m in bag.read_messages(tmp_path / "bag", topics=[topics.TRUTH, topics.COMMAND,
                                                        topics.POSITION, topics.ESTIMATE]):
        got.setdefault(m.topic, {})[_k(m.message, te_ns)] = m.message
    truth = got[topics.TRUTH]
    assert len(truth) == scenario.samples
    np.testing.assert_array_equal([truth[k].position[0] for k in range(scenario.samples)],
                                  expected.x[:, 2])
    np.testing.assert_array_equal([truth[k].velocity[0] for k in range(scenario.samples)],
                                  expected.x[:, 1])
    commands = got[topics.COMMAND]
    np.testing.assert_array_equal([commands[k].effort[0] for k in sorted(commands)],
                                  expected.u[sorted(commands)])
    fed = [(k, got[topics.POSITION][k].position[0], got[topics.ESTIMATE][k].position[1],
            got[topics.ESTIMATE][k].velocity[0], got[topics.ESTIMATE][k].position[0])
           for k in sorted(got[topics.POSITION])]
    assert 0 < len(fed) < scenario.samples  # some samples dropped
    if law == "pd_test":  # the Python form keeps the calls it got
        assert calls == fed


def test_a_law_that_is_not_installed_is_one_line(laws: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from hydro_bringup.cli import main

    for law, words in (("no_such_law", "no law of that name is installed"),
                       ("not_a_law", "is not a law"), ("missing_module", "does not load")):
        out = tmp_path / law
        assert main(["run", str(_config(laws, law)), "--composed", "--duration", "0.001",
                     "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
        assert not out.exists()


def test_wrong_parameters_of_a_law_are_one_line(laws: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """An unknown key of the law's section, a value of the wrong type, a value its law
    refuses: each one line before the start."""
    from hydro_bringup.cli import main

    for gains, words in (("kpp: 0.05\n", "kpp: unknown parameter"),
                         ("kp: 1\n", "kp"), ("kp: -1.0\n", "refused")):
        out = tmp_path / "bag"
        assert main(["run", str(_config(laws, "pd_test", gains=gains)), "--composed",
                     "--duration", "0.001", "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
        assert not out.exists()


def test_a_python_law_too_slow_for_realtime_is_refused_before_the_start(
        laws: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from hydro_bringup.cli import main

    out = tmp_path / "bag"
    assert main(["run", str(_config(laws, "slow_test")), "--composed", "--mode", "realtime",
                 "--duration", "0.01", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "realtime refused before the start" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    plugin = plugins.with_values(plugins.scenario_law({"/hydro_plant": {
        "composed.law": "slow_test"}}), {})
    with pytest.raises(plugins.PluginError):  # the same law at a period it fits in
        plugins.check_realtime(plugin, 2e-5, 0.0, (0.0, 0.0, 0.0))
    plugins.check_realtime(plugin, 1.0, 0.0, (0.0, 0.0, 0.0))


def test_a_python_law_that_raises_ends_the_run_with_one_line(laws: Path) -> None:
    scenario = load_scenario(_config(laws, "broken_test"), duration=0.01)
    with pytest.raises(plugins.PluginError, match="command raised at sample 100"):
        simulate(scenario)
