"""hydro evaluate: a small battery on a test law plugin beside a paper law, its scorecard's
JSON with every case and metric, and the battery's events."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from hydro_bringup.cli import main
from hydro_bringup.evaluation import battery, contestants, runner, scorecard
from hydro_bringup.evaluation.scoring import METRICS
from hydro_msgs_py.scenario import load_params_file

from support.law_plugins import installed_laws

REPO = Path(__file__).resolve().parents[3]
BASE = load_params_file(REPO / "config" / "fig7.yaml")
SHORT = 0.02  # s: the battery's events in a fraction of its runs (seconds in all)


@pytest.fixture(scope="module")
def laws(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    with installed_laws(tmp_path_factory.mktemp("laws")) as folder:
        yield folder


def test_the_scorecard_json_has_every_case_and_metric(laws: Path, tmp_path: Path) -> None:
    out = tmp_path / "card"
    assert main(["evaluate", "pd_test_compiled", "--no-paper", "--no-plots", "--out", str(out),
                 "--duration", str(SHORT)]) == 0
    card = json.loads((out / "scorecard.json").read_text())
    names = [c.name for c in battery.cases(BASE)]
    assert [c["name"] for c in card["cases"]] == names
    rows = card["results"]["pd_test_compiled"]["cases"]
    assert list(rows) == names
    for name in names:
        assert set(rows[name]["metrics"]) == set(METRICS)
        assert rows[name]["passed"] == all(rows[name]["checks"].values())
    assert "pd_test_compiled" in (out / "scorecard.md").read_text()


def test_a_plugin_beside_a_paper_law(laws: Path) -> None:
    field = [contestants.paper_laws()[3], contestants.plugin_contestant("pd_test")]
    cases = battery.case_named(BASE, ["fig7", "unrated"])
    card = scorecard.evaluate(field, cases, BASE, duration=SHORT)
    assert list(card["results"]) == ["nested_smc_tanh", "pd_test"]
    tanh = card["results"]["nested_smc_tanh"]["cases"]
    assert tanh["fig7"]["metrics"]["peak_current"] <= battery.RATING  # rated: the law limits
    assert tanh["unrated"]["metrics"]["peak_current"] > battery.RATING


def test_an_unknown_case_is_one_line(laws: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "pd_test", "--case", "no_such_case"]) == 2
    err = capsys.readouterr().err
    assert "no case no_such_case" in err and len(err.strip().splitlines()) == 1


def test_the_dk_step_changes_the_load_mid_run() -> None:
    law = contestants.paper_laws()[3]
    step, = battery.case_named(BASE, ["dk_step"])
    steady = battery.Case("steady", "no step", plant={"dk_l": 0.0})
    with_step = runner.run_case(law, step, BASE, duration=0.3)
    without = runner.run_case(law, steady, BASE, duration=0.3)
    k = int(round(battery.MID_RUN / with_step.te))
    np.testing.assert_array_equal(with_step.x3[:k + 1], without.x3[:k + 1])
    assert not np.array_equal(with_step.x3[k + 2:], without.x3[k + 2:])


def test_the_sine_reference_reaches_plugin_and_built_in_law(laws: Path) -> None:
    sine, = battery.case_named(BASE, ["sine_ref"])
    for who in (contestants.paper_laws()[3], contestants.plugin_contestant("pd_test")):
        record = runner.run_case(who, sine, BASE, duration=0.1)
        assert record.reference[0] == pytest.approx(0.15)
        assert np.ptp(record.reference) > 0.015  # a quarter period of 2 cm
        fixed = runner.run_case(who, battery.Case("fixed", "x3ref 15 cm",
                                                  shared={"x3_ref": 0.15}), BASE, duration=0.1)
        assert not np.array_equal(record.u, fixed.u)


def test_the_valve_case_runs_the_spool_lag(laws: Path) -> None:
    """valve_100hz sets the plant's valve.bandwidth; the lag changes what the law achieves."""
    (case,) = battery.case_named(BASE, ["valve_100hz"])
    assert case.apply(BASE)["/hydro_plant"]["valve.bandwidth"] == 100.0
    field = [contestants.paper_laws()[3]]
    card = scorecard.evaluate(field, battery.case_named(BASE, ["fig7", "valve_100hz"]), BASE,
                              duration=SHORT)
    rows = card["results"]["nested_smc_tanh"]["cases"]
    assert rows["valve_100hz"]["metrics"] != rows["fig7"]["metrics"]
