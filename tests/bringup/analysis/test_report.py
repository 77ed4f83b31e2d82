"""hydro report: the metrics of a bag are those of the engine run that made it; files; errors.

The bags are written from direct-engine runs (engine_runs.write_engine_bag, no ROS), so the
numbers a report computes from a bag can be checked against the numbers computed from the
engine's own arrays: x3 and u travel bit for bit (convert.py), so every metric built from
them must be equal, not close.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hydro_bringup.analysis import bagdata, engine_runs, report
from hydro_bringup.analysis.metrics import observer_metrics, run_metrics, tail_variation
from hydro_bringup.closed_loop.engine import Trajectory, simulate
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_msgs_py import bag, convert, topics

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / "config"
FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DURATION = 0.02  # fig7 first reaches its 10 mA rating at k = 769 (15 ms)


@dataclasses.dataclass(frozen=True)
class Recorded:
    bag: Path
    scenario: Scenario
    traj: Trajectory


@pytest.fixture(scope="module", params=["fig7", "fig2"])
def recorded(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    """fig7: observer feedback with a 10 mA saturation (saturates, z3(0) off by 10 cm);
    fig2: full-state feedback with the ideal state sensor (velocity and pressure published)."""
    name = request.param
    scenario = Scenario.from_file(CONFIG / f"{name}.yaml", DURATION)
    traj = simulate(scenario)
    path = tmp_path_factory.mktemp(name) / name
    engine_runs.write_engine_bag(path, scenario, traj, CONFIG / f"{name}.yaml")
    return Recorded(path, scenario, traj)


def _report(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = report.main(args)
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def test_metrics_equal_those_of_the_engine_trajectory(
    recorded: Recorded, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, _, err = _report([str(recorded.bag), "--out", str(tmp_path), "--no-plots"], capsys)
    assert rc == 0, err
    got = json.loads((tmp_path / "metrics.json").read_text())
    tr, sc = recorded.traj, recorded.scenario
    expected = run_metrics(tr.t, tr.x[:, 2], tr.u, sc.controller.x3_ref, sc.te, int(tr.saturated))
    for key, value in expected.as_dict().items():
        if np.isnan(value):
            assert got["metrics"][key] is None, key
        else:
            assert got["metrics"][key] == value, key
    # time in saturation: the report counts clip(u) != u from u_max in the bag's config; the
    # engine counted the plant's saturation while it ran. Both must agree. fig7's law limits
    # its own command to the valve's rating (anti-windup), so the valve never clips: 0, while
    # the command does reach the rating.
    assert got["saturated_samples"] == int(tr.saturated)
    assert got["metrics"]["time_in_saturation"] == int(tr.saturated) * sc.te
    if sc.plant.u_max > 0:
        assert tr.saturated == 0 and np.abs(tr.u).max() == sc.plant.u_max
    at_rating = np.count_nonzero(np.abs(tr.u) >= sc.plant.u_max) if sc.plant.u_max > 0 else 0
    assert got["metrics"]["time_at_rating"] == at_rating * sc.te
    assert (at_rating > 0) == (sc.plant.u_max > 0)  # fig7 reaches its rating at k = 769
    obs = observer_metrics(tr.x, tr.z_hat).as_dict()
    for key, value in obs.items():
        # x1 comes back as effort / S: within one rounding of the plant's x1 (topics.py)
        tolerance = 1e-12 if key == "pressure_error_mean_bar" else 0.0
        assert got["observer"][key] == pytest.approx(value, rel=tolerance, abs=1e-9 * tolerance), (
            key
        )
    assert got["guards"] == {
        "plant_guards": int(tr.plant_guards),
        "observer_guards": int(tr.observer_guards),
        "controller_guards": int(tr.controller_guards),
    }
    # the tail's stillness, from the same samples (report.tail_signals)
    for key, series in (("u", tr.u), ("z~1", tr.z_hat[:, 0]), ("z~2", tr.z_hat[:, 1])):
        assert got["tail_variation"][key] == pytest.approx(tail_variation(series), abs=1e-300)
    assert got["samples"] == sc.samples
    assert got["Te"] == sc.te
    assert got["variant"] == sc.params["hydro_controller"]["variant"]


def test_bag_arrays_equal_the_engine_arrays_bit_for_bit(recorded: Recorded) -> None:
    run = bagdata.load_bag(recorded.bag)
    engine = engine_runs.from_trajectory(recorded.traj, recorded.scenario)
    for name in ("t", "y", "u", "z_hat"):
        a, b = getattr(run, name), getattr(engine, name)
        np.testing.assert_array_equal(a.view(np.int64), b.view(np.int64), err_msg=name)
    np.testing.assert_array_equal(run.x[:, 1:].view(np.int64), engine.x[:, 1:].view(np.int64))
    np.testing.assert_allclose(run.x[:, 0], engine.x[:, 0], rtol=1e-15, atol=1e-9)
    assert (run.pressure is None) == (engine.pressure is None)
    assert (run.y_velocity is None) == (engine.y_velocity is None)
    assert run.u_max == engine.u_max and run.x3_ref == engine.x3_ref


def test_report_writes_markdown_json_and_plots(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """One run (fig7: estimate, saturated valve): report.md links five PNGs that exist."""
    rc, out, err = _report([str(FIXTURES / "fig7_observer"), "--out", str(tmp_path)], capsys)
    assert rc == 0, err
    assert str(tmp_path / "report.md") in out
    text = (tmp_path / "report.md").read_text()
    for name in ("position", "current", "pressure", "velocity", "errors", "steady"):
        png = tmp_path / f"{name}.png"
        assert png.read_bytes()[:8] == PNG_MAGIC, name
        assert png.stat().st_size > 5000, name
        assert f"]({name}.png)" in text
    assert "steady-state error" in text and "chattering index" in text
    assert "| u commanded | mA |" in text and "step peak to peak" in text
    assert "nested_smc_tanh" in text and "valve saturation 10 mA" in text
    json.loads((tmp_path / "metrics.json").read_text())  # strict JSON: no NaN


def test_engine_option_gives_the_numbers_of_the_bag(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--engine CONFIG reports the direct engine's run: equal to the recording of that run."""
    scenario = Scenario.from_file(CONFIG / "fig7.yaml", DURATION)
    engine_runs.write_engine_bag(tmp_path / "fig7", scenario, simulate(scenario),
                                 CONFIG / "fig7.yaml")
    rc, _, err = _report(
        [
            str(tmp_path / "fig7"),
            "--engine",
            str(CONFIG / "fig7.yaml"),
            "--duration",
            str(DURATION),
            "--out",
            str(tmp_path / "r"),
            "--no-plots",
        ],
        capsys,
    )
    assert rc == 0, err
    runs = json.loads((tmp_path / "r" / "metrics.json").read_text())["runs"]
    assert runs[0]["metrics"] == runs[1]["metrics"]
    assert runs[0]["saturated_samples"] == runs[1]["saturated_samples"] == 0  # anti-windup


def test_comparison_of_two_bags(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bags = [FIXTURES / "fig7_observer", FIXTURES / "fig2_full_state"]
    rc, _, err = _report([*map(str, bags), "--out", str(tmp_path)], capsys)
    assert rc == 0, err
    summary = json.loads((tmp_path / "metrics.json").read_text())
    assert [r["run"] for r in summary["runs"]] == ["fig7_observer", "fig2_full_state"]
    assert [r["state_source"] for r in summary["runs"]] == ["observer", "full_state"]
    text = (tmp_path / "report.md").read_text()
    assert "| metric | unit | fig7_observer | fig2_full_state |" in text
    assert "[fig7_observer](fig7_observer/report.md)" in text
    for name in ("position", "current", "pressure", "velocity", "errors"):
        assert (tmp_path / f"compare_{name}.png").read_bytes()[:8] == PNG_MAGIC
    for run in ("fig7_observer", "fig2_full_state"):
        per_run = json.loads((tmp_path / run / "metrics.json").read_text())
        assert per_run == next(r for r in summary["runs"] if r["run"] == run)
        assert (tmp_path / run / "position.png").is_file()
    # the two controllers differ: a comparison that printed one run twice would not
    sse = [r["metrics"]["steady_state_error"] for r in summary["runs"]]
    assert sse[0] != sse[1]


def _corrupt(tmp_path: Path) -> Path:
    target = tmp_path / "corrupt"
    target.mkdir()
    source = FIXTURES / "fig7_observer"
    (target / "metadata.yaml").write_text(
        (source / "metadata.yaml").read_text().replace("fig7_observer_0.mcap", "corrupt_0.mcap")
    )
    data = (source / "fig7_observer_0.mcap").read_bytes()
    (target / "corrupt_0.mcap").write_bytes(data[: len(data) // 2] + b"\x00" * 64)
    return target


def _garbage(tmp_path: Path) -> Path:
    target = _corrupt(tmp_path)
    (target / "corrupt_0.mcap").write_bytes(b"not an mcap file at all" * 10)
    return target


def _no_metadata(tmp_path: Path) -> Path:
    (tmp_path / "empty").mkdir()
    return tmp_path / "empty"


def _no_topics(tmp_path: Path) -> Path:
    with bag.BagWriter(tmp_path / "other") as writer:
        writer.add_topic("/chatter", "std_msgs/msg/String")
    return tmp_path / "other"


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda p: p / "does_not_exist", "no such bag"),
        (_no_metadata, "not a rosbag2 bag"),
        (_corrupt, "mcap"),
        (_garbage, "mcap"),
        (_no_topics, "no hydro-rig topics"),
    ],
    ids=["missing", "no-metadata", "truncated", "garbage", "no-topics"],
)
def test_missing_or_corrupt_bag_is_one_clean_line(
    make: Any, words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = make(tmp_path)
    rc, out, err = _report([str(path), "--out", str(tmp_path / "r")], capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("hydro report: error: ")
    assert words in lines[0].lower()
    assert "Traceback" not in err
    assert not (tmp_path / "r" / "report.md").exists()


def test_samples_align_by_stamp_not_arrival_and_gaps_are_nan(tmp_path: Path) -> None:
    """A bag without configuration, messages out of order, sample 2 of the command lost:
    Te comes from the stamps, row k holds sample k, the gap is NaN and counted."""
    te_ns = 50_000
    S = 1.5e-3
    path = tmp_path / "bare"
    with bag.BagWriter(path) as writer:
        for topic in (topics.TRUTH, topics.COMMAND):
            writer.add_topic(topic, topics.MESSAGE_TYPES[topic])
        order = [3, 0, 4, 1, 2]
        for log, k in enumerate(order):
            x = np.array([1e5 * k, 0.1 * k, 0.01 * k])
            writer.write(topics.TRUTH, bag.serialize(convert.truth_msg(k, te_ns, x, S)), log)
            if k != 2:
                writer.write(
                    topics.COMMAND, bag.serialize(convert.command_msg(k, te_ns, 1e-3 * k)), log
                )
    run = bagdata.load_bag(path)
    assert run.u is not None
    assert run.te == te_ns * 1e-9
    np.testing.assert_array_equal(run.x[:, 2], 0.01 * np.arange(5))
    np.testing.assert_array_equal(run.u[[0, 1, 3, 4]], 1e-3 * np.array([0, 1, 3, 4]))
    assert np.isnan(run.u[2])
    assert run.missing == {topics.COMMAND: 1}
    assert any("inferred from the stamp spacing" in n for n in run.notes)
    assert any("x3_ref unknown" in n for n in run.notes)
    assert run.saturated_samples is None


def test_config_is_read_from_the_records_the_rig_writes() -> None:
    """Exactly the schema's layouts (hydro_msgs_py.bag.run_records): each node's parameters in
    parameters/<node> (over the attached file), or the parameter file alone as the attachment;
    a record of another name or layout is never read as configuration (no guessing), and a bad
    value of a schema record is one line naming it."""
    text = (CONFIG / "fig7.yaml").read_text()
    per_node = bagdata.config_from_records(
        {
            "parameters/hydro_plant": {"Te": "2e-05", "u_max": "0.01", "model.S": "0.0015"},
            "parameters/hydro_controller": {"x3_ref": "0.25", "variant": '"nested_smc"'},
        }
    )
    assert per_node.value("hydro_plant", "u_max") == 0.01
    assert per_node.value("hydro_controller", "x3_ref") == 0.25
    assert per_node.origin == ("resolved parameters in metadata parameters/hydro_plant, "
                               "parameters/hydro_controller")
    attached = bagdata.config_from_records(
        {}, [("scenario.yaml", "application/yaml", text.encode())]
    )
    assert attached.value("hydro_plant", "u_max") == 0.01
    assert attached.origin == "parameter file in attachment scenario.yaml"
    assert attached.scenario(0.001).state_source == "observer"
    assert not bagdata.config_from_records({"other": {"a": "1"}}).known
    guessed = {  # what the reader before the schema found by substrings of names
        "/hydro_plant": {"Te": "2.0e-05", "u_max": "0.01"},
        "graph": {"hydro_controller": json.dumps({"x3_ref": 0.25})},
        "notes": {"file": text},
    }
    assert not bagdata.config_from_records(guessed).known
    with pytest.raises(bagdata.DataError, match="'hydro_summary': samples = 'many'"):
        bagdata.config_from_records({"hydro_summary": {"samples": "many"}})


def test_the_summary_schema_names_every_metric() -> None:
    """hydro_summary's metric fields are RunMetrics' (the runner writes metrics.as_dict())."""
    from typing import get_type_hints

    from hydro_bringup.analysis.metrics import RunMetrics
    from hydro_msgs_py.bag.run_records import SummaryRecord

    fields = set(get_type_hints(SummaryRecord))
    assert set(RunMetrics.__dataclass_fields__) <= fields


def test_figures_from_bags_and_from_the_engine(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """hydro figures: fig7 from a bag named fig7, Figures 2 and 6 from the direct engine."""
    from hydro_bringup.analysis import figures

    bags = tmp_path / "bags"
    bags.mkdir()
    (bags / "fig7").symlink_to(FIXTURES / "fig7_observer", target_is_directory=True)
    assert figures.main(["--bags", str(bags), "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert "skipped fig2" in err  # the other five bags are missing: said, not fatal
    assert (tmp_path / "a" / "fig7.png").read_bytes()[:8] == PNG_MAGIC  # OUT/figN.png
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["fig7.png"]
    again = ["--bags", str(bags), "--out", str(tmp_path / "a")]
    before = (tmp_path / "a" / "fig7.png").stat().st_mtime_ns
    assert figures.main(again) == 2  # an existing figure is not overwritten ...
    assert "fig7.png exist: pass --force" in capsys.readouterr().err
    assert (tmp_path / "a" / "fig7.png").stat().st_mtime_ns == before
    assert figures.main([*again, "--force"]) == 0  # ... unless asked to
    capsys.readouterr()
    rc = figures.main(
        [
            "--from-engine",
            str(CONFIG),
            "--only",
            "2",
            "6",
            "--duration",
            "0.002",
            "--out",
            str(tmp_path / "b"),
        ]
    )
    assert rc == 0
    written = sorted(p.name for p in (tmp_path / "b").iterdir())
    assert written == ["fig2.png", "fig6.png"]
    assert figures.main(["--bags", str(tmp_path / "nothing"), "--out", str(tmp_path / "c")]) == 2
    assert capsys.readouterr().err.strip().endswith("no such directory")
    parser = argparse.ArgumentParser()
    figures.configure_parser(parser)
    assert parser.parse_args(["--bags", "b"]).out == Path("reports/figures")  # not tracked
    assert "OUT/figN.png (default reports/figures/)" in " ".join(parser.format_help().split())


def test_a_graph_recording_is_read_with_its_configuration_and_counters() -> None:
    """fixtures/graph_fig7, recorded by the ROS 2 graph: resolved parameters per node
    (records parameters/<node>), the config file attached, the nodes' last diagnostics
    counters in hydro_summary (report/<node>)."""
    run = bagdata.load_bag(FIXTURES / "graph_fig7")
    assert run.samples == 200 and run.missing == {}
    assert run.te == 2e-5 and run.u_max == 0.01 and run.x3_ref == 0.2
    assert run.variant == "nested_smc_tanh" and run.state_source == "observer"
    assert "parameters/hydro_plant" in run.config.origin
    assert "attachment fig7.yaml" in run.config.origin
    for node in ("plant", "observer", "controller"):
        assert run.guards[f"{node}_guards"] == 0
    assert run.config.scenario().samples == 200  # the stored duration, 0.004 s
    assert run.has_truth and run.z_hat is not None and run.u is not None


def test_tail_variation_shows_a_band() -> None:
    """A current that switches between 0 and 2 mA every sample has a mean of 1 mA but a step
    peak to peak of 4 mA and a step RMS of 2 mA; a constant one has 0 for all three."""
    band = np.tile([0.0, 2e-3], 500)
    v = tail_variation(band, tail=1.0)
    assert v["mean"] == pytest.approx(1e-3)
    assert v["peak_to_peak"] == pytest.approx(2e-3)
    assert v["step_peak_to_peak"] == pytest.approx(4e-3)
    assert v["step_rms"] == pytest.approx(2e-3)
    still = tail_variation(np.full(1000, -0.5e-3))
    assert (still["peak_to_peak"], still["step_peak_to_peak"], still["step_rms"]) == (0, 0, 0)
    gap = tail_variation(np.array([1.0, np.nan, 1.0, 1.0]), tail=1.0)
    assert gap["mean"] == 1.0 and gap["step_rms"] == 0.0
