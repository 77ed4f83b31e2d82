"""A bag alone is enough to run it again: `hydro run --from-bag` gives the same decoded content."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hydro_bringup.closed_loop.scenario import Scenario
from hydro_bringup.running.rerun import rerun_config
from hydro_msgs_py import topics
from hydro_msgs_py.bag import BagError, read_messages
from hydro_msgs_py.bag.run_records import read_run_records
from hydro_node_common import DIAGNOSTICS

ROOT = Path(__file__).resolve().parents[3]
RECORDED = ROOT / "tests" / "bringup" / "fixtures" / "graph_fig7"  # hydro run config/fig7.yaml


def test_the_bag_gives_back_the_scenario(tmp_path: Path) -> None:
    run = rerun_config(RECORDED, tmp_path / "again.yaml")
    again = Scenario.from_file(run.config)
    original = Scenario.from_file(ROOT / "config" / "fig7.yaml", duration=run.duration)
    assert (again.plant, again.observer, again.controller) == \
        (original.plant, original.observer, original.controller)
    assert (again.x0 == original.x0).all() and (again.z0 == original.z0).all()
    assert (run.timing, run.processes, again.samples) == ("lockstep", False, 200)


def test_rerun_from_bag_is_deterministic(tmp_path: Path) -> None:
    out, tmp = tmp_path / "again", tmp_path / "tmp"
    tmp.mkdir()
    done = subprocess.run([sys.executable, "-m", "hydro_bringup.cli", "run", "--from-bag",
                           str(RECORDED), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "TMPDIR": str(tmp)})
    assert done.returncode == 0, done.stderr
    assert list(tmp.iterdir()) == []  # the parameter file written from the bag: removed

    def content(bag: Path) -> list[tuple[str, int, str]]:
        return sorted((m.topic, m.log_time_ns, str(m.message))
                      for m in read_messages(bag, topics=topics.ALL_TOPICS))

    assert content(out) == content(RECORDED)
    # The event topics are recorded too, with wall-clock content (recorder.py): the plant's,
    # observer's and controller's final reports at least.
    assert sum(1 for _ in read_messages(out, topics=[DIAGNOSTICS])) >= 3


def _hydro_run(*args: str) -> str:
    done = subprocess.run([sys.executable, "-m", "hydro_bringup.cli", "run", *args, "--quiet"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_a_paired_run_reruns_paired(tmp_path: Path) -> None:
    """`hydro run --processes --paired` says so in hydro_run, and its bag alone runs that
    layout again (observer and controller in one process); an unpaired run records nothing."""
    first, again = tmp_path / "paired", tmp_path / "again"
    _hydro_run(str(ROOT / "config" / "fig7.yaml"), "--processes", "--paired", "--duration",
               "0.002", "--out", str(first))
    assert read_run_records(first)["run"].get("paired") is True
    summary = _hydro_run("--from-bag", str(first), "--out", str(again))
    assert "two processes, observer + controller paired" in summary
    run = read_run_records(again)["run"]
    assert (run["processes"], run.get("paired")) == (True, True)
    assert "paired" not in read_run_records(RECORDED)["run"]
    assert not rerun_config(RECORDED, tmp_path / "x.yaml").paired


def test_a_bag_without_parameters_is_refused(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="no recorded parameters"):
        rerun_config(ROOT / "tests" / "bringup" / "fixtures" / "fig2_full_state",
                     tmp_path / "x.yaml")
