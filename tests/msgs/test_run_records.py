"""Tests of hydro_msgs_py.bag.run_records: the rig's metadata records, typed and read exactly.

The bags written before the schema (bags/reference, recorded by the graph runner, and the
fixtures of tests/bringup, by the graph and by the direct engine) read through it unchanged.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from hydro_msgs_py import bag
from hydro_msgs_py.bag import run_records as rr

ROOT = Path(__file__).resolve().parents[2]
GRAPH_BAGS = [ROOT / "bags/reference" / n for n in ("fig2", "fig4", "fig7")] + [
    ROOT / "tests/bringup/fixtures/graph_fig7"]
ENGINE_BAGS = [ROOT / "tests/bringup/fixtures" / n for n in ("fig7_observer", "fig2_full_state")]


def test_a_record_round_trips_through_its_strings(tmp_path: Path) -> None:
    run = rr.RunRecord(config="config/fig7.yaml", timing="lockstep", processes=False,
                       duration=0.03, Te=2e-5, samples=1500, state_source="observer",
                       controller="NestedSMC", namespace="/rig1", git_revision="abc",
                       python="3.11.7", packages={"numpy": "2.4.6"}, recorded_by="hydro record")
    summary = rr.SummaryRecord(completed=1500, interrupted=True, loops_per_s=2560.86,
                               settling_time_2pct=math.nan, losses={"/clock": 2},
                               violated_conditions=[], status_line="OK")
    encoded = rr.encode(run)
    assert (encoded["processes"], encoded["Te"], encoded["samples"]) == ("false", "2e-05", "1500")
    assert encoded["packages"] == '{"numpy": "2.4.6"}'
    (tmp_path / "fig7.yaml").write_bytes(b"/**: {}\n")
    with bag.BagWriter(tmp_path / "run") as writer:
        rr.write_run(writer, run, tmp_path / "fig7.yaml")
        rr.write_parameters(writer, "hydro_plant", {"Te": 2e-5, "k": [1, 2]})
        rr.write_summary(writer, summary, {"hydro_plant": {"guards": "3"}})
    assert bag.read_metadata(tmp_path / "run")[rr.SUMMARY_RECORD]["report/hydro_plant"] == (
        '{"guards": "3"}')
    back = rr.read_run_records(tmp_path / "run")
    assert back["run"] == run
    got = back["summary"]
    assert math.isnan(got.pop("settling_time_2pct"))
    assert got == {k: v for k, v in summary.items() if k != "settling_time_2pct"}
    assert back["reports"] == {"hydro_plant": {"guards": "3"}}
    assert back["parameters"] == {"hydro_plant": {"Te": 2e-5, "k": [1, 2]}}
    assert back["parameter_file"] == bag.BagAttachment("fig7.yaml", rr.CONFIG_MEDIA_TYPE,
                                                    b"/**: {}\n")


def test_keys_outside_the_schema_are_never_read() -> None:
    records = {rr.SUMMARY_RECORD: {"samples": "10", "time_in_saturation_guess": "3"},
               "graph": {"hydro_controller": "{}"}}
    assert rr.decode_records(records) == {"summary": {"samples": 10}, "reports": {}}


@pytest.mark.parametrize(
    ("records", "words"),
    [
        ({rr.RUN_RECORD: {"config": "x"}}, "'hydro_run' lacks 'timing'"),
        ({rr.SUMMARY_RECORD: {"interrupted": "maybe"}}, "interrupted = 'maybe'"),
        ({rr.SUMMARY_RECORD: {"losses": "[1]"}}, "losses = '[1]'"),
        ({rr.PARAMS_RECORD: {"hydro_plant": "3"}}, "hydro_plant is not a JSON object"),
        ({"parameters/hydro_plant": {"Te": "2e-05 s"}}, "a value is not JSON"),
    ],
)
def test_a_bad_value_is_one_line_naming_the_record(records: dict[str, dict[str, str]],
                                                    words: str) -> None:
    with pytest.raises(bag.BagError, match=words.replace("[", r"\[")):
        rr.decode_records(records)


@pytest.mark.parametrize("directory", GRAPH_BAGS, ids=lambda p: p.name)
def test_bags_the_graph_recorded_before_the_schema_read_exactly(directory: Path) -> None:
    records = rr.read_run_records(directory)
    run = records["run"]
    assert run["timing"] == "lockstep" and run["processes"] is False and run["namespace"] == ""
    assert run["samples"] == round(run["duration"] / run["Te"])
    assert set(records["parameters"]) == {"hydro_plant", "hydro_observer", "hydro_controller"}
    assert records["parameters"]["hydro_plant"]["Te"] == run["Te"]
    summary = records["summary"]
    assert summary["completed"] == summary["samples"] == run["samples"]
    assert summary["interrupted"] is False and summary["diverged_at"] == -1
    assert summary["final_position"] > 0.0
    assert set(records["reports"]) == set(records["parameters"])
    assert records["parameter_file"].name == Path(run["config"]).name
    assert b"ros__parameters" in records["parameter_file"].data


@pytest.mark.parametrize("directory", ENGINE_BAGS, ids=lambda p: p.name)
def test_bags_the_engine_wrote_before_the_schema_read_exactly(directory: Path) -> None:
    records = rr.read_run_records(directory)
    assert "run" not in records
    assert records["config"]["duration"] == 0.02
    assert "ros__parameters" in records["config"]["config_text"]
    assert set(records["params"]) == {"hydro_plant", "hydro_observer", "hydro_controller"}
    assert records["summary"] == {"samples": 1000, "plant_guards": 0, "observer_guards": 0,
                                  "controller_guards": 0, "saturated_samples": 0,
                                  "diverged_at": -1}


@pytest.mark.parametrize("directory", GRAPH_BAGS + ENGINE_BAGS, ids=lambda p: p.name)
def test_the_schema_names_every_key_the_rig_wrote(directory: Path) -> None:
    """Nothing the runners or the engine wrote is left to guessing: each key of a record the
    schema reads is one of its fields (report/<node> apart, JSON of a diagnostics report)."""
    from typing import get_type_hints

    schemas = {rr.RUN_RECORD: rr.RunRecord, rr.SUMMARY_RECORD: rr.SummaryRecord,
               rr.CONFIG_RECORD: rr.ConfigRecord}
    for name, entries in bag.read_metadata(directory).items():
        if name in schemas:
            keys = {k for k in entries if not k.startswith(rr.REPORT_PREFIX)}
            assert keys <= set(get_type_hints(schemas[name])), name
