"""rcl's node-scoped ``-p node:name:=value`` (hydro run and the nodes' own --ros-args), and the
warning for a plain ``-p`` that a parameter file's section beats (docs/interfaces.md)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER
from hydro_bringup.rig.plan import plan_run
from hydro_msgs_py.scenario import ScenarioError
from hydro_node_common.overrides import check_overrides, overridden_plain

FIG7 = Path(__file__).resolve().parents[2] / "config" / "fig7.yaml"
FILE = ["--ros-args", "--params-file", str(FIG7)]


def test_hydro_run_takes_a_node_scoped_p_for_that_node_only() -> None:
    plan = plan_run(FIG7, params={"hydro_controller:variant": "nested_smc", "x3_ref": 0.1})
    assert plan.topology.overrides[CONTROLLER]["variant"] == "nested_smc"
    assert "variant" not in plan.topology.overrides[OBSERVER]
    assert plan.per_node["/hydro_controller"]["variant"] == "nested_smc"
    assert plan.topology.overrides[CONTROLLER]["x3_ref"] == 0.1  # a plain -p too


@pytest.mark.parametrize(("given", "says"), [
    ({"hydro_controler:variant": "nested_smc"}, "no node of the rig is named hydro_controler"),
    ({"hydro_controller:varaint": "nested_smc"}, "did you mean variant?"),
    ({"hydro_observer:variant": "nested_smc"}, "-p hydro_observer:variant: unknown parameter"),
    ({"hydro_controller:variant": "pid"}, "one of"),
])
def test_hydro_run_refuses_a_bad_node_scoped_p_in_one_line(given: dict[str, str],
                                                           says: str) -> None:
    with pytest.raises(ScenarioError) as err:
        plan_run(FIG7, params=given)
    assert says in str(err.value) and "\n" not in str(err.value)


ROWS = [  # (command line after the file, the error or None, warnings)
    (["-p", "hydro_controller:variant:=nested_smc"], None, 0),
    (["-p", "variant:=nested_smc"], None, 1),  # fig7's /hydro_controller section wins
    (["-p", "x3_ref:=0.1"], None, 0),  # given after the file's '/**': it wins
    (["-p", "hydro_controller:varaint:=nested_smc"], "did you mean variant?", 0),
    (["-p", "hydro_plant:dk_l:=1.0"], None, 0),  # another node's: rcl ignores it here
]


@pytest.mark.parametrize(("extra", "error", "warnings"), ROWS,
                         ids=[" ".join(r[0]) for r in ROWS])
def test_the_controllers_own_command_line(extra: list[str], error: str | None,
                                          warnings: int) -> None:
    args = [*FILE, *extra]
    found = check_overrides("hydro_controller", args)
    assert (found is None) if error is None else (error in (found or "")), found
    assert len(overridden_plain("hydro_controller", args)) == warnings


def test_a_plain_p_before_a_files_wildcard_is_named() -> None:
    [line] = overridden_plain("hydro_controller", ["--ros-args", "-p", "x3_ref:=0.1",
                                                   "--params-file", str(FIG7)])
    assert "-p x3_ref:=0.1 is overridden by" in line and "/**" in line


def test_the_node_process_names_the_overridden_p_once() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "hydro_controller.node", *FILE, "-p", "variant:=nested_smc",
         "-p", "Te:=-1.0"], capture_output=True, text=True, timeout=60)
    lines = done.stderr.splitlines()
    assert done.returncode == 2, done.stderr
    assert sum("-p variant:=nested_smc is overridden" in line for line in lines) == 1, lines
    assert "give -p hydro_controller:variant:=nested_smc after the file" in lines[0]


ONLY_NODES = "hydro_plant:\n  ros__parameters:\n    dk_l: 25000.0\n"


@pytest.mark.parametrize(("remap", "reaches"), [
    ([], True), (["-r", "__ns:=/rig1"], False), (["-r", "__node:=plant_b"], False),
])
def test_a_file_that_reaches_no_section_of_the_node_is_refused(
        remap: list[str], reaches: bool, tmp_path: Path) -> None:
    own = tmp_path / "plant.yaml"
    own.write_text(ONLY_NODES)
    found = check_overrides("hydro_plant", ["--ros-args", *remap, "--params-file", str(own)])
    if reaches:
        assert found is None
    else:
        assert found is not None and "\n" not in found
        assert "its sections: /hydro_plant" in found and "reaches /" in found


WITH_WILDCARD = "/**:\n  ros__parameters:\n    Te: 2.0e-05\n" + ONLY_NODES


@pytest.mark.parametrize(("remap", "extra", "refused"), [
    ([], "", False),
    (["-r", "__node:=plant_b"], "", True),  # only '/**' reaches it: its own values lost
    (["-r", "__ns:=/rig1"], "", True),
    (["-r", "__node:=plant_b"], "plant_b:\n  ros__parameters:\n    dk_l: 0.0\n", False),
    (["-r", "__ns:=/rig1"], "/rig1/hydro_plant:\n  ros__parameters:\n    dk_l: 0.0\n", False),
])
def test_a_node_its_own_section_misses_is_refused_though_a_wildcard_reaches_it(
        remap: list[str], extra: str, refused: bool, tmp_path: Path) -> None:
    own = tmp_path / "plant.yaml"
    own.write_text(WITH_WILDCARD + extra)
    found = check_overrides("hydro_plant", ["--ros-args", *remap, "--params-file", str(own)])
    if not refused:
        assert found is None, found
    else:
        assert found is not None and "\n" not in found
        assert found.startswith("the section /hydro_plant of ") and "does not reach" in found


def test_a_moved_node_refuses_to_start_in_one_line(tmp_path: Path) -> None:
    own = tmp_path / "plant.yaml"
    own.write_text(ONLY_NODES)
    done = subprocess.run([sys.executable, "-m", "hydro_plant.node", "--ros-args", "-r",
                           "__ns:=/rig1", "--params-file", str(own)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    [line] = done.stderr.splitlines()
    assert line.startswith("hydro_plant: no section of") and "/rig1/hydro_plant" in line, line
