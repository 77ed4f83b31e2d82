"""A realtime run is OK only if it held its timing: at most ``max_missed`` (default 0.5 %) of
its samples missed their deadline (a missing command, late or never come, or an overrun; a
late command's sample is among the missing, counted once). Beyond that the
run is DEGRADED, with the counts, in the summary, the bag's hydro_summary and the report."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from hydro_bringup import cli
from hydro_bringup.analysis.bagdata import load_bag
from hydro_bringup.closed_loop.scenario import PLANT
from hydro_bringup.rig.verdict import DEFAULT_MAX_MISSED, RunResult
from hydro_bringup.running.graph import run_graph

CONFIG = Path(__file__).resolve().parents[3] / "config"


def _result(timing: str, late: int, missing: int, overruns: int, samples: int = 1000,
            **kw: Any) -> RunResult:
    result = RunResult(CONFIG / "fig5.yaml", None, timing, True, samples, samples, 1.0, 0.1,
                       1e-3, 0.2, **kw)
    result.reports = {PLANT: {"late_commands": str(late), "missing_commands": str(missing),
                              "overruns": str(overruns)}}
    return result


@pytest.mark.parametrize(("late", "missing", "overruns", "status"), [
    (0, 0, 0, "OK"),
    (2, 4, 1, "OK"),  # 5 of 1000 = 0.5 %: the limit itself holds; the 2 late are of the 4
    (4, 4, 1, "OK"),  # every missing command came late: still 5 samples, not 9
    (3, 5, 1, "DEGRADED"),  # 6 of 1000
    (0, 0, 6, "DEGRADED"),  # overruns count as misses too
])
def test_a_realtime_run_beyond_its_missed_share_is_degraded(
    late: int, missing: int, overruns: int, status: str
) -> None:
    assert DEFAULT_MAX_MISSED == 0.005
    result = _result("realtime", late, missing, overruns)
    assert result.missed == missing + overruns
    assert result.status == status and result.ok == (status == "OK")
    line = result.status_line()
    if status == "DEGRADED":
        assert line == (f"DEGRADED: realtime timing not held: {missing} missing commands "
                        f"({late} of them came late), {overruns} overruns in 1000 samples "
                        "(0.6 % > 0.5 %, --max-missed)")
    else:
        assert line == "OK"


def test_the_share_is_the_run_s_own_and_lockstep_has_none() -> None:
    assert _result("realtime", 0, 50, 0, max_missed=0.05).status == "OK"
    assert _result("realtime", 0, 51, 0, max_missed=0.05).status == "DEGRADED"
    assert _result("realtime", 0, 1, 0, max_missed=0.0).status == "DEGRADED"
    # lockstep: every sample waits for its command; the counters are no timing verdict
    assert _result("lockstep", 0, 500, 0).missed == 0
    assert _result("lockstep", 0, 500, 0).status == "OK"


def test_a_realtime_run_that_cannot_keep_up_says_so_everywhere(
    tmp_path: Path, ros_context: Any
) -> None:
    """fig7 at the paper's Te = 20 us in realtime, one process: the topic graph holds a few
    thousand loops/s (docs/performance.md), so most of the 50 kHz samples are overruns; before,
    the run said OK."""
    out = tmp_path / "bag"
    result = run_graph(CONFIG / "fig7.yaml", out, duration=0.01, timing="realtime",
                       context=ros_context)
    assert result.error is None and result.diverged_at < 0
    assert result.missed > DEFAULT_MAX_MISSED * result.samples
    assert result.status == "DEGRADED" and not result.ok
    line = result.status_line()
    assert line.startswith("DEGRADED: realtime timing not held: ") and "--max-missed" in line
    assert f"status        {line}" in cli.format_summary(result)
    assert load_bag(out).status == line  # what metrics.json and report.md show


@pytest.mark.parametrize("value", ["-1", "101", "nan", "x"])
def test_max_missed_outside_0_100_percent_is_one_line(
    value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:  # argparse, through the one-line parser
        cli.main(["run", str(CONFIG / "fig7.yaml"), "--max-missed", value])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--max-missed" in err and "percentage" in err
