"""A run whose node process is killed mid-run stops with an error and leaves a bag that opens
with everything recorded up to the kill (issue: interrupted runs)."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from hydro_bringup.running.graph import GraphRunner
from hydro_msgs_py import topics
from hydro_msgs_py.bag import read_messages

from ros_domain import free_domain_id

CONFIG = Path(__file__).resolve().parents[3] / "config" / "fig7.yaml"


def test_killed_observer_process_keeps_the_bag(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The runner owns its context here, as `hydro run` does, so that it also removes the shared
    memory the killed child could not (the test's leak check fails otherwise)."""
    monkeypatch.setenv("ROS_DOMAIN_ID", str(free_domain_id(os.getpid() % 100 + 1)))
    out = tmp_path / "bag"
    killed_at: list[int] = []
    with GraphRunner(CONFIG, out, duration=0.5, processes=True,
                     log_dir=tmp_path / "log") as graph:

        def progress(sample: int, samples: int, wall_s: float) -> None:
            if sample >= 100 and not killed_at:
                graph.children["hydro_observer"].send_signal(signal.SIGKILL)
                killed_at.append(sample)

        graph.progress = progress
        result = graph.run()
    assert killed_at, "the run never reached sample 100"
    assert not result.ok and result.error is not None
    assert result.completed < result.samples
    # The bag opens with both readers and holds every sample up to the kill, none twice.
    truth = [m for m in read_messages(out, topics=[topics.TRUTH])]
    assert len(truth) >= killed_at[0]
    stamps = [m.log_time_ns for m in truth]
    assert stamps == sorted(set(stamps))
    with AnyReader([out]) as reader:
        assert sum(1 for _ in reader.messages()) > 0
