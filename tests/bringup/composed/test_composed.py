"""The composed rig (hydro_bringup.composed) against the topic graph: the same bag content.

Both run the same cores in the same order (the graph's nodes the Python cores over DDS, the
composed rig the compiled loop, bit for bit the Python engine: test_compiled), so every rig
topic's messages, decoded from the two bags, must be equal sample for sample, every double to
the bit. Realtime is checked on a scripted clock: which samples are due, which overran, and
the verdict they give, without a timed assertion.
"""

from __future__ import annotations

import math
import os
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hydro_bringup.analysis import bagdata
from hydro_bringup.analysis.run_config import diagnostic_counters, report_counters
from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT, Scenario
from hydro_bringup.composed import runner as composed_runner
from hydro_bringup.composed.pacing import Pacing
from hydro_bringup.composed.runner import ComposedRunner
from hydro_msgs_py import bag, topics
from hydro_msgs_py.bag.run_records import read_run_records
from hydro_node_common import DIAGNOSTICS, FINAL_KEY, status_values

from support.twins import graph_and_composed

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / "config"
FAULTS = ("    faults: {seed: 3, bias: 1.0e-04, noise_std: 1.0e-05, quantization: 1.0e-06, "
          "delay_samples: 2, drop_probability: 0.2, pressure_noise_std: 1000.0}\n")


def _plain(value: Any) -> Any:
    """A decoded message as nested tuples, each double as its bit pattern."""
    if isinstance(value, float):
        return struct.pack("<d", value).hex()
    slots = getattr(value, "__slots__", None)
    if slots:
        return tuple((name, _plain(getattr(value, name))) for name in slots)
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return tuple(_plain(v) for v in value)
    return value


def _messages(directory: Path) -> dict[str, list[Any]]:
    """Rig topic -> its decoded messages in log-time order (one per sample)."""
    out: dict[str, list[Any]] = {}
    for m in bag.read_messages(directory, topics=topics.ALL_TOPICS):
        out.setdefault(m.topic, []).append(_plain(m.message))
    return out


def _with_faults(tmp_path: Path, name: str) -> Path:
    config = tmp_path / f"{name}_faults.yaml"
    config.write_text((CONFIG / f"{name}.yaml").read_text().replace(
        "hydro_plant:\n  ros__parameters:\n", "hydro_plant:\n  ros__parameters:\n" + FAULTS))
    return config


@pytest.mark.parametrize("name", ["fig7", "fig2_faults"])
def test_the_composed_bag_is_the_topic_graph_s_bag(
    name: str, tmp_path: Path, ros_context: Any
) -> None:
    """fig7 (observer-fed, /clock, truth) and fig2 with every sensor fault (ideal state sensor:
    velocity on the position, the pressure topic, about 20 % of the samples dropped, so no
    measurement, estimate or command for them): the same messages on every rig topic."""
    config = _with_faults(tmp_path, "fig2") if name == "fig2_faults" else CONFIG / "fig7.yaml"
    duration = 0.01
    graph, composed = graph_and_composed(config, tmp_path, duration, ros_context)
    assert composed.completed == graph.completed == Scenario.from_file(config, duration).samples
    a, b = _messages(tmp_path / "graph"), _messages(tmp_path / "composed")
    assert sorted(a) == sorted(b) == sorted(graph.accounted)
    for topic in a:
        assert len(a[topic]) == len(b[topic]), topic
        assert a[topic] == b[topic], topic
    if name == "fig2_faults":
        dropped = int(composed.reports[PLANT]["dropped_samples"])
        assert dropped == graph.counter(PLANT, "dropped_samples") > 0
        assert len(b[topics.POSITION]) == composed.samples - dropped
        assert len(b[topics.TRUTH]) == composed.samples
    np.testing.assert_array_equal(composed.x3, graph.x3)
    np.testing.assert_array_equal(composed.u, graph.u)
    assert composed.metrics is not None and graph.metrics is not None
    np.testing.assert_equal(composed.metrics.as_dict(), graph.metrics.as_dict())  # NaN: unsettled
    # the analysis reads both bags' counters alike (/diagnostics over the summary's reports):
    # the composed rig's are the graph's (it has a few more, for what crosses DDS)
    counters = {layout: bagdata.load_bag(tmp_path / layout).guards
                for layout in ("graph", "composed")}
    assert {"plant_guards", "observer_guards", "controller_guards"} <= set(counters["composed"])
    assert counters["composed"] == {k: counters["graph"][k] for k in counters["composed"]}


def test_a_composed_bag_opens_in_the_standard_readers(tmp_path: Path) -> None:
    """rosbags reads every message of the chunks built with numpy, with metadata.yaml's
    counts; the bag's summary counts them too."""
    from rosbags.highlevel import AnyReader

    with ComposedRunner(CONFIG / "fig5.yaml", tmp_path / "bag", duration=0.05, block=777) as r:
        result = r.run()
    assert result.ok
    with AnyReader([tmp_path / "bag"]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        seen = dict.fromkeys(counts, 0)
        finals = set()
        for connection, _, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            seen[connection.topic] += 1
            if connection.topic == DIAGNOSTICS:
                finals |= {s.hardware_id for s in message.status if status_values(s)[FINAL_KEY]
                           == "true"}
    assert seen == counts
    assert counts.pop(DIAGNOSTICS) >= 3 and finals == {PLANT, OBSERVER, CONTROLLER}
    assert counts.pop(topics.CONTROLLER_STATE) >= 3  # announced, confirmed
    assert counts == {t: result.samples for t in result.accounted}


@pytest.mark.parametrize("timing", ["lockstep", "realtime"])
def test_the_faces_reports_are_in_the_bag(
    timing: str, tmp_path: Path, ros_context: Any
) -> None:
    """The faces' /diagnostics reports go into the bag (lockstep: this process's BagWriter,
    realtime: the bag process), as the graph's recorder logs them: at the latest sample's time
    in lockstep, on the system clock in realtime; each node's final report holds the counters
    of the run's summary."""
    out = tmp_path / "bag"
    with ComposedRunner(CONFIG / "fig7.yaml", out, duration=0.1, timing=timing,
                        context=ros_context) as runner:
        result = runner.run()
    assert result.error is None and result.completed == 5000
    reports = list(bag.read_messages(out, topics=[DIAGNOSTICS]))
    finals = {s.hardware_id: s for m in reports for s in m.message.status
              if status_values(s)[FINAL_KEY] == "true"}
    assert set(finals) == {PLANT, OBSERVER, CONTROLLER}
    assert int(status_values(finals[PLANT])["sample"]) == 5000
    log_ns = [m.log_time_ns for m in reports]
    if timing == "lockstep":
        assert max(log_ns) == 4999 * 20_000
    else:
        assert min(log_ns) > 1_600_000_000 * 10**9  # wall-clock nanoseconds (after 2020)
    summary: dict[str, int] = {}
    for node, report in read_run_records(out)["reports"].items():
        summary.update(report_counters(node, report))
    assert "plant_guards" in summary
    assert diagnostic_counters(m.message for m in reports) == summary


class _Clock:
    """A monotonic clock that advances ``step`` seconds at each reading (and at each sleep)."""

    def __init__(self, step: float) -> None:
        self.now, self.step = 1000.0, step

    def monotonic(self) -> float:
        self.now += self.step
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += max(0.0, seconds)


@pytest.mark.parametrize(("step", "status"), [(1e-5, "OK"), (4e-3, "DEGRADED")])
def test_realtime_overruns_make_the_run_degraded(
    step: float, status: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """On a scripted clock: each clock reading 10 us apart, every block is computed well within
    its tick (no overrun, OK); 4 ms apart, samples are computed more than a tick after they
    were due (overruns beyond --max-missed: DEGRADED, with the count in the status line).
    Every sample is computed and recorded either way. No ROS faces: their thread would read
    the scripted clock too."""
    clock = _Clock(step)
    monkeypatch.setattr(composed_runner.time, "monotonic", clock.monotonic)
    monkeypatch.setattr(composed_runner.time, "sleep", clock.sleep)
    with ComposedRunner(CONFIG / "fig7.yaml", tmp_path / "bag", duration=0.02,
                        timing="realtime", max_missed=0.001, faces=False) as runner:
        result = runner.run()
    assert result.completed == result.samples == 1000
    assert result.status == status, result.status_line()
    overruns = result.counter(PLANT, "overruns")
    assert (overruns == 0) == (status == "OK")
    if status == "DEGRADED":
        assert f"{overruns} overruns in 1000 samples" in result.status_line()
    assert topics.CLOCK not in result.accounted  # realtime: no /clock, as the graph
    counts = {m.topic for m in bag.read_messages(tmp_path / "bag", topics=topics.ALL_TOPICS)}
    assert counts == set(result.accounted)


def test_pacing_dues_and_deadlines() -> None:
    """Sample k is due at t0 + k Te, computed at the next tick, late after the tick after."""
    p = Pacing(t0=10.0, te=1e-3, samples=100, tick=2e-3)
    assert p.due(9.0) == 0 and p.due(10.0) == 1 and p.due(10.0105) == 11
    assert p.due(20.0) == 100  # never beyond the run
    # finished at 10.5 ms: k = 8 (due at the 8 ms tick, deadline 10 ms) is late, k = 9 (the
    # 10 ms tick, deadline 12 ms) is not
    assert p.overruns(0, 11, 10.0105) == 9
    assert p.overruns(9, 11, 10.0105) == 0
    assert p.overruns(0, 5, 10.001) == 0
    assert p.overruns(0, 1, 10.0020001) == 1  # k = 0: computable at once, deadline 2 ms
    # sample k is computed at the first tick at or after it is due, as due() rounds: k = 5
    # (due at 10.005) at the 10.006 tick; for fig7's Te = 20 us on the 1 ms tick too
    assert math.isclose(p.wake(5), 10.006) and p.wake(0) == 10.0
    fig7 = Pacing(t0=1234.5, te=2e-5, samples=10**6)
    for pacing in (p, fig7):
        for k in range(0, pacing.samples, max(pacing.samples // 5000, 1)):
            wake = pacing.wake(k)
            n = round((wake - pacing.t0) / pacing.tick)  # a tick boundary, the first with k due
            assert wake == pacing.t0 + n * pacing.tick
            assert pacing.due(wake) > k >= pacing.due(pacing.t0 + (n - 1) * pacing.tick), k


def test_hydro_run_composed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`hydro run CONFIG --composed` runs and summarises the composed rig, and its bag alone
    runs it again; an option of the topic graph is refused in one line (exit code 2) before
    anything runs."""
    from hydro_bringup.cli import main

    out = tmp_path / "bag"
    assert main(["run", str(CONFIG / "fig7.yaml"), "--composed", "--duration", "0.002",
                 "--out", str(out), "--quiet"]) == 0
    summary = capsys.readouterr().out
    assert "composed, one compiled loop" in summary and "status        OK" in summary
    assert (out / "metadata.yaml").is_file()
    assert main(["run", "--from-bag", str(out), "--out", str(tmp_path / "again"),
                 "--quiet"]) == 0  # a composed bag reruns composed
    assert "composed, one compiled loop" in capsys.readouterr().out
    assert main(["run", str(CONFIG / "fig7.yaml"), "--composed", "--processes",
                 "--out", str(tmp_path / "other")]) == 2
    assert "--processes is for the topic graph" in capsys.readouterr().err
    assert not (tmp_path / "other").exists()


def test_the_start_up_runs_from_the_runner_to_its_first_sample(tmp_path: Path) -> None:
    """As `hydro run` drives it (start(), then run()), the summary's start-up holds start()'s
    faces and bag, as the topic graph's does (it said 'start-up 0.00 s': it was timed from
    run(), after start() had run)."""
    with ComposedRunner(CONFIG / "fig7.yaml", tmp_path / "bag", duration=0.002) as runner:
        before = time.monotonic()
        runner.start()
        started_s = time.monotonic() - before
        result = runner.run()
    assert result.setup_s >= started_s > 0


def test_the_compile_is_counted_in_the_summary(tmp_path: Path) -> None:
    """A first composed run compiles the loop (seconds) before its start-up: the summary says
    so on a line of its own; the next run loads it from numba's disk cache and says that.
    A topic graph run has no such line."""
    from hydro_bringup.cli import format_summary
    from hydro_bringup.rig.verdict import RunResult

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}  # a cold cache
    lines = []
    for n in (1, 2):
        done = subprocess.run(
            [sys.executable, "-m", "hydro_bringup.cli", "run", str(CONFIG / "fig7.yaml"),
             "--composed", "--duration", "0.002", "--out", str(tmp_path / f"bag{n}")],
            capture_output=True, text=True, timeout=300, env=env)
        assert done.returncode == 0, done.stderr
        (line,) = [x for x in done.stdout.splitlines() if x.startswith("  compile ")]
        lines.append(line)
        assert float(line.split()[1]) > 0, line
    assert lines[0].endswith("the loop compiled (numba; cached on disk for the next runs)")
    assert lines[1].endswith("the compiled loop loaded from numba's disk cache"), lines
    graph = RunResult(CONFIG / "fig7.yaml", None, "lockstep", False, 10, 10, 1.0, 0.1, 2e-5,
                      0.2)
    assert "compile" not in format_summary(graph)


def test_a_run_longer_than_the_window_is_summarised_on_the_way() -> None:
    """150 000 samples, beyond the recorder's 131 072-sample window: the result keeps the last
    WINDOW samples and summarises all of them (metrics.RunningMetrics), equal to the metrics of
    the engine's whole trajectory to rounding (sums in another order)."""
    from hydro_bringup.analysis.metrics import run_metrics
    from hydro_bringup.closed_loop.engine import simulate
    from hydro_bringup.rig.verdict import WINDOW

    with ComposedRunner(CONFIG / "fig7.yaml", None, duration=3.0, faces=False) as runner:
        result = runner.run()
    scenario = Scenario.from_file(CONFIG / "fig7.yaml", 3.0)
    traj = simulate(scenario)
    assert result.completed == scenario.samples == 150_000
    np.testing.assert_array_equal(result.k, np.arange(150_000 - WINDOW, 150_000))
    np.testing.assert_array_equal(result.x3, traj.x[-WINDOW:, 2])
    expected = run_metrics(traj.t, traj.x[:, 2], traj.u, scenario.controller.x3_ref,
                           scenario.te, int(traj.saturated)).as_dict()
    assert result.metrics is not None
    for name, value in result.metrics.as_dict().items():
        assert value == pytest.approx(expected[name], rel=1e-9, abs=1e-15, nan_ok=True), name


def test_the_bag_process_may_lag_seconds_before_the_loop_waits() -> None:
    """The loop's socket to the bag's process buffers SEND_BUFFER_BYTES (the default 208 KB
    held ~40 ms of fig7's samples: any longer pause of the child stalled the loop's tick)."""
    import socket

    from hydro_bringup.composed.bag_process import SEND_BUFFER_BYTES, enlarge_send_buffer

    ours, theirs = socket.socketpair()
    with ours, theirs:
        size = enlarge_send_buffer(ours.fileno(), SEND_BUFFER_BYTES)
        limit = int(Path("/proc/sys/net/core/wmem_max").read_text()) * 2  # unprivileged
        assert size >= min(SEND_BUFFER_BYTES, limit)
        ours.setblocking(False)
        sent = 0
        try:  # what fits before a write would block: the lag the child may have
            while sent < SEND_BUFFER_BYTES:
                sent += ours.send(b"\0" * 65536)
        except BlockingIOError:
            pass
        assert sent >= min(SEND_BUFFER_BYTES, limit) // 4  # kernel bookkeeping per buffer
