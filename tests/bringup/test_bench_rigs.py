"""hydro bench's cost curve: N namespaced rigs at once, one process each."""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from hydro_bringup.benchmarks.bench import _rig_counts, format_table
from hydro_bringup.benchmarks.bench_rigs import RigFigures, _point, cost_point

CONFIG = Path(__file__).resolve().parents[2] / "config" / "fig7.yaml"


def test_two_rigs_run_at_once_each_in_its_own_process_and_namespace(tmp_path: Path) -> None:
    # A big parent: a rig's RSS must not count the pages of the process that started it.
    ballast = np.ones(400 * 2**20 // 8)
    point = cost_point(CONFIG, tmp_path, 0.002, 2)
    del ballast
    assert point.rigs == 2 and [r.namespace for r in point.per_rig] == ["/rig1", "/rig2"]
    for rig in point.per_rig:
        assert rig.samples == 100 and rig.loops_per_s > 0
        assert 30 < rig.max_rss_mb < 300  # a Python process with rclpy (~80 MiB)
        with next((tmp_path / rig.namespace.strip("/")).glob("*.mcap")).open("rb") as stream:
            counts = Counter(c.topic for _, c, _ in make_reader(stream).iter_messages())
        assert all(t.startswith(f"{rig.namespace}/") or t == "/parameter_events"
                   for t in counts), counts
        assert counts[f"{rig.namespace}/hydro/controller/command"] == 100
    assert 0 <= point.overlap <= 1 and point.aggregate_loops_per_s > 0  # 2 ms: maybe apart
    assert point.total_rss_mb == pytest.approx(sum(r.max_rss_mb for r in point.per_rig))


def test_aggregate_rate_and_overlap_of_the_rigs_windows() -> None:
    point = _point([RigFigures("/rig1", 101, 50.0, 80.0, 10.0, 12.0),
                    RigFigures("/rig2", 101, 50.0, 90.0, 11.0, 13.0)])
    assert point.aggregate_loops_per_s == pytest.approx(200 / 3)  # 200 loops in [10, 13]
    assert point.overlap == pytest.approx(1 / 3)  # both ran in [11, 12]
    assert (point.max_rss_mb, point.total_rss_mb, point.min_loops_per_s) == (90.0, 170.0, 50.0)
    apart = _point([RigFigures("/rig1", 11, 1.0, 1.0, 0.0, 1.0),
                    RigFigures("/rig2", 11, 1.0, 1.0, 2.0, 3.0)])
    assert apart.overlap == 0.0


def test_rig_counts_option() -> None:
    assert _rig_counts("1,2,4") == (1, 2, 4) and _rig_counts("") == ()
    for bad in ("0", "1,x", "-1"):
        with pytest.raises(argparse.ArgumentTypeError):
            _rig_counts(bad)


def test_the_table_shows_the_cost_curve_and_the_realtime_latency() -> None:
    graph = {"loops_per_s": 1.0, "recorder_messages_per_s": 1.0, "lossless": True,
             "recorded_messages": 1, "bag_bytes_per_sim_s": 1.0, "latency_us": {}}
    rig = {"namespace": "/rig1", "samples": 1, "loops_per_s": 1.0, "max_rss_mb": 1.0,
           "first_sample_at": 0.0, "last_sample_at": 1.0}
    figures = {
        "config": "c", "lockstep_one_process": graph, "lockstep_three_processes": graph,
        "lockstep_paired": {**graph, "loops_per_s": 1234.0},
        "engine": {"single_samples_per_s": 1.0, "single_sim_s_per_s": 1.0, "batch_runs": 1,
                   "batch_duration_s": 1.0, "batch_wall_s": 1.0, "batch_sim_s_per_s": 1.0,
                   "loop_sim_s_per_s": 1.0, "loop_wall_s_extrapolated": 1.0,
                   "compiled": True, "first_call_s": 21.5, "compiled_us_per_sample": 0.25,
                   "python_us_per_sample": 25.0, "python_samples": 2500,
                   "compiled_speedup": 100.0},
        "ratio_to_engine": {"one_process": 1.0, "three_processes": 1.0, "paired": 0.5},
        "realtime_three_processes": [{"rate_hz": 1000.0, "missing_fraction": 0.5,
                                      "plant_overruns": 3, "held": False, "missed_fraction": 0.75,
                                      "paired": False, "rt_priority": 50,
                                      "latency_us": {"p50": 812.0, "p99": 2345.0,
                                                     "max": 6789.0}}],
        "realtime_paired": [{"rate_hz": 1000.0, "missing_fraction": 0.001, "plant_overruns": 1,
                             "held": True, "missed_fraction": 0.002, "paired": True,
                             "rt_priority": 50, "latency_us": {}}],
        "realtime_no_fifo": [{"rate_hz": 1000.0, "missing_fraction": 0.25, "plant_overruns": 9,
                              "held": False, "missed_fraction": 0.3, "paired": True,
                              "rt_priority": 0, "latency_us": {}}],
        "realtime_highest_rate_held_hz": 0.0,
        "realtime_paired_highest_rate_held_hz": 1000.0,
        "cost_curve": [{"rigs": 4, "aggregate_loops_per_s": 2468.0, "overlap": 0.9,
                        "mean_loops_per_s": 617.0, "min_loops_per_s": 600.0,
                        "max_rss_mb": 85.0, "total_rss_mb": 340.0, "per_rig": [rig]}],
        "rclpy_floor": [{"topology": "rig", "processes": True, "loops_per_s": 5123.0,
                         "publishes_per_sample": 5, "deliveries_per_sample": 10, "samples": 1,
                         "latency_us": {"p50": 450.0, "p99": 1100.0, "max": 2000.0}}],
        "ratio_to_floor": {"one_process": 0.5, "one_process_tap": 0.4, "three_processes": 0.25,
                           "composed": 40.0},
        "composed_lockstep": {"samples": 100000, "loops_per_s": 250000.0, "us_per_sample": 4.0,
                              "no_bag_loops_per_s": 2e6, "recording_us_per_sample": 3.5,
                              "bag_bytes_per_sim_s": 2.2e7, "lossless": True},
        "composed_realtime": {"rate_hz": 50000.0, "samples": 250000, "wall_s": 5.0,
                              "realtime_factor": 1.0, "overruns": 25,
                              "overrun_fraction": 1e-4, "held": True},
        "composed_ratio_to_engine": 0.06,
        "sweep": {"runs": 1000, "duration_s": 0.5, "workers": 2, "plain_loop_wall_s": 10.0,
                  "sweep_wall_s": 6.0, "ratio": 0.6},
    }
    table = format_table(figures)
    assert ("6.00 s wall on 2 cores, plain loop of the same runs 10.00 s (ratio 0.60)"
            in table), table
    assert ("composed, lockstep           250000 loops/s (0.060 x engine, 40.0 x the "
            "one-process floor), recording on: 4.00 us/sample, of which the bag 3.50") in table
    assert ("composed, realtime            50000 Hz for 5.0 s: real-time factor 1.000, 25 "
            "overruns (0.01 %; held)") in table
    assert "compiled cores        0.250 us/sample, first call 21.50 s" in table
    assert "Python cores         25.000 us/sample (2500 samples; compiled 100 x faster)" in table
    assert ("1000 Hz, 3 proc. FIFO 50     50.000 % missing commands, 3 plant overruns (not "
            "held: 75 % missed)") in table
    assert "1000 Hz, paired  FIFO 50      0.100 % missing commands, 1 plant overruns (held" in table
    assert "1000 Hz, paired  no FIFO     25.000 % missing commands" in table
    assert "lockstep, paired               1234 loops/s (0.500 x engine)" in table
    assert "highest rate held 0 Hz (3 processes), 1000 Hz (paired)" in table
    assert "p50     812 us, p99    2345 us, max    6789 us" in table
    assert ("rig              processes     5123 loops/s (5 pub., 10 deliveries), round trip "
            "p50   450 us, p99   1100 us") in table
    assert "rig floor: one process 0.50 (of rig_tap 0.40), processes 0.25" in table
    assert "   4               2468           617   600     0.90   85 MiB  340 MiB" in table


def test_the_composed_realtime_row_is_hydro_run_s_own(tmp_path: Path) -> None:
    """The row is the user's command, `hydro run CONFIG --composed --mode realtime`, in a
    process of its own (in the bench's process, or a child it spawned, the same run overran
    0.3-4 % of its samples against 0.003-0.06 % as hydro run); its figures come from the bag's
    summary, and a run that fails is one line."""
    from hydro_bringup.benchmarks.bench_composed import composed_realtime

    row = composed_realtime(CONFIG, tmp_path / "rt", 0.2)
    assert row.samples == 10_000 and row.rate_hz == pytest.approx(50_000.0)
    assert 0.0 < row.realtime_factor <= 1.0 and row.overruns >= 0
    assert (tmp_path / "rt" / "metadata.yaml").exists()
    with pytest.raises(RuntimeError, match=r"composed realtime run failed \(exit 2\): .*"
                       "cannot read"):
        composed_realtime(tmp_path / "none.yaml", tmp_path / "rt2", 0.2)
