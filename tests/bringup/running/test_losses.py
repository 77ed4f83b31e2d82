"""No silent loss: the recorder accounts for every sample k of every rig topic, a gap makes the
run DEGRADED (summary, hydro_summary record, metrics.json, report.md), and the runs that lost
samples before (fig5 across processes: 152 of 5000 estimates; a stopped run: holes in the
middle) have all of them."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from hydro_bringup import cli
from hydro_bringup.analysis.bagdata import load_bag
from hydro_bringup.analysis.report import report_run
from hydro_bringup.running import graph
from hydro_bringup.running.graph import run_graph
from hydro_bringup.running.recorder import Recorder
from hydro_msgs_py import bag, cdr, convert, topics

from support.bags import metadata_counts

CONFIG = Path(__file__).resolve().parents[3] / "config"
RIG_TOPICS = (topics.POSITION, topics.PRESSURE_DIFFERENCE, topics.TRUTH, topics.ESTIMATE,
              topics.COMMAND, topics.CLOCK)


def _truth_on_disk(out: Path) -> int:
    try:
        return metadata_counts(out).get(topics.TRUTH, 0)
    except (OSError, TypeError, KeyError, ValueError):
        return 0


def _samples(out: Path, te_ns: int) -> dict[str, list[int]]:
    """Rig topic -> the samples k in the bag, in order."""
    found: dict[str, list[int]] = {}
    for m in bag.read_messages(out, RIG_TOPICS):
        stamp = m.message.clock if m.topic == topics.CLOCK else m.message.header.stamp
        found.setdefault(m.topic, []).append(convert.sample_index(stamp, te_ns))
    return {t: sorted(ks) for t, ks in found.items()}


def test_estimates_the_recorder_lost_make_the_run_degraded_everywhere(
    tmp_path: Path, ros_context: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every 10th estimate (k = 3, 13, ...) never reaches the bag, as if lost on the way."""
    record = Recorder._callback

    def losing(self: Recorder, topic: str, name: str) -> Callable[[bytes], None]:
        on_message = record(self, topic, name)
        if topic != topics.ESTIMATE:
            return on_message

        def on_estimate(data: bytes) -> None:
            if cdr.stamp_ns(data) // 20_000 % 10 != 3:
                on_message(data)

        return on_estimate

    monkeypatch.setattr(Recorder, "_callback", losing)
    monkeypatch.setattr(graph, "DRAIN_S", 1.0)  # the lost ones never come: wait less for them
    out = tmp_path / "bag"
    result = run_graph(CONFIG / "fig7.yaml", out, duration=0.004, context=ros_context)
    assert result.completed == result.samples == 200
    assert result.status == "DEGRADED" and not result.ok
    assert [(x.topic, x.lost, x.expected, x.first) for x in result.losses] == [
        (topics.ESTIMATE, 20, 200, 3)]
    line = "DEGRADED: /hydro/observer/estimate lost 20 of 200 samples (first missing k = 3)"
    assert f"status        {line}" in cli.format_summary(result)
    summary = bag.read_metadata(out)["hydro_summary"]
    assert (summary["status"], summary["status_line"]) == ("DEGRADED", line)
    assert json.loads(summary["losses"]) == {topics.ESTIMATE: 20}
    report = report_run(load_bag(out), tmp_path / "report", with_plots=False)
    assert (report["status"], report["status_line"]) == ("DEGRADED", line)
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert metrics["status"] == "DEGRADED"
    assert f"- status: {line}" in (tmp_path / "report" / "report.md").read_text()


def test_an_untouched_run_is_ok_with_every_topic_accounted(
    tmp_path: Path, ros_context: Any
) -> None:
    result = run_graph(CONFIG / "fig7.yaml", tmp_path / "bag", duration=0.004,
                       context=ros_context)
    assert result.status == "OK" and result.ok and result.losses == []
    assert result.accounted == [topics.POSITION, topics.TRUTH, topics.ESTIMATE, topics.COMMAND,
                                topics.CLOCK]
    assert "recorded      5 topics checked for every sample: none missing" in \
        cli.format_summary(result)


def test_fig5_across_processes_records_every_estimate(
    tmp_path: Path, own_domain_context: Any
) -> None:
    """The observer runs beside the loop in fig5 (full state feedback): 152 of 5000 before."""
    out = tmp_path / "bag"
    result = run_graph(CONFIG / "fig5.yaml", out, duration=0.1, processes=True,
                       context=own_domain_context, log_dir=tmp_path / "log")
    assert result.status == "OK", result.status_line()
    found = _samples(out, 20_000)
    assert set(found) == set(RIG_TOPICS)
    for topic in RIG_TOPICS:
        assert found[topic] == list(range(5000)), topic


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stopped_run_is_complete_up_to_the_sample_it_reports(
    sig: signal.Signals, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    child = subprocess.Popen(
        [sys.executable, "-m", "hydro_bringup.cli", "run", str(CONFIG / "fig5.yaml"), "--out",
         str(out), "--processes"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
        text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while _truth_on_disk(out) == 0 and child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)  # polls the bag on disk: a chunk of it is written, mid-run
        assert _truth_on_disk(out) > 0
        child.send_signal(sig)
        stdout, _ = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert "INTERRUPTED at sample" in stdout, stdout
    assert child.returncode == 0
    reported = int(stdout.split("INTERRUPTED at sample ")[1].split(";")[0])
    assert 0 < reported < 25000
    found = _samples(out, 20_000)
    for topic in RIG_TOPICS:
        ks = found[topic]
        assert ks[:reported] == list(range(reported)), topic  # no hole up to there
