"""hydro sweep: the same table locally, on every core and on a Dask LocalCluster of two worker
processes; the classification of a known feasible and a known infeasible point."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hydro_bringup.cli import main
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_bringup.evaluation import distribute, grid, points
from hydro_bringup.evaluation.runner import conditions_quiet

REPO = Path(__file__).resolve().parents[3]
with conditions_quiet():
    BASE = Scenario.from_file(REPO / "config" / "fig7.yaml", duration=0.02)
POINTS = grid.grid({"dk_l": [0.0, 50000.0], "x3_ref": [0.05, 0.28], "noise_std": [0.0, 1e-6]})


def test_local_every_core_and_dask_give_the_same_rows() -> None:
    distributed = pytest.importorskip("distributed")
    serial = distribute.run_local(BASE, POINTS, workers=1)
    parallel = distribute.run_local(BASE, POINTS, workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = distribute.run_dask(cluster.scheduler_address, BASE, POINTS)
    assert len(serial) == len(POINTS)
    assert parallel == serial
    assert remote == serial  # floats compared exactly: bit for bit


def test_a_feasible_and_an_infeasible_point() -> None:
    base = Scenario.from_file(REPO / "config" / "fig7.yaml", duration=0.5)
    good = points.run_point(base, {"d": 0.1, "dk_l": 25000.0, "x3_ref": 0.2})
    assert good["feasible"] and good["condition_52"] and good["condition_50p"]
    assert good["outcome"] == "holds_smooth"
    # (k_l + dk_l) x3ref / S = 175000 * 0.28 / 1.5e-3 = 32.7 MPa > P_d = 29.9 MPa
    bad = points.run_point(base, {"d": 0.0, "dk_l": 50000.0, "x3_ref": 0.28})
    assert bad["rest_pressure"] == pytest.approx(175000.0 * 0.28 / 1.5e-3)
    assert not bad["feasible"] and bad["outcome"] == "fails"


def test_a_point_below_the_condition_50p() -> None:
    row = points.run_point(BASE, {"W": 1.0e6})
    assert row["condition_50p"] is False and row["condition_52"] is True


def test_the_command_writes_table_and_maps(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    assert main(["sweep", "fig7", "--axis", "d=0,0.1", "--axis", "dk_l=0:50000:2",
                 "--duration", "0.02", "--out", str(out)]) == 0
    rows = json.loads((out / "sweep.json").read_text())
    assert [(r["d"], r["dk_l"]) for r in rows] == [(0, 0), (0, 50000), (0.1, 0), (0.1, 50000)]
    assert (out / "sweep.csv").read_text().startswith("d,dk_l,")
    assert (out / "sweep_d_dk_l.png").stat().st_size > 0


def test_an_unknown_axis_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", "fig7", "--axis", "nonsense=1,2", "--out", "unused"]) == 2
    err = capsys.readouterr().err
    assert "nonsense" in err and len(err.strip().splitlines()) == 1
