"""SCHED_FIFO across a realtime rig (hydro_node_common.sched, the runner's ``fifo``): every
process of the run (each child from before its rclpy.init; the runner's thread with its
recorder one priority below, off the command path) runs under SCHED_FIFO at HYDRO_RT_PRIORITY's
priority, and the runner's thread gets its policy back when the run ends. Policies are read
while the run goes (``GraphRunner.at``), never timed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT
from hydro_bringup.rig.verdict import format_summary
from hydro_bringup.running.graph import GraphRunner
from hydro_node_common import sched

CONFIG = Path(__file__).resolve().parents[2] / "config" / "fig5.yaml"
# the bench's realtime setting: the valve saturated at its rating keeps fig5 bounded at 5 ms
PARAMS = {"Te": 0.005, "u_max": 0.01}


def _permitted() -> bool:
    probe = [sys.executable, "-c", "import os; os.sched_setscheduler(0, os.SCHED_FIFO, "
             "os.sched_param(1))"]
    return subprocess.run(probe, capture_output=True).returncode == 0


@pytest.mark.skipif(not _permitted(), reason="SCHED_FIFO not permitted here")
def test_every_process_of_a_realtime_run_is_under_fifo(
    tmp_path: Path, own_domain_context: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(sched.PRIORITY_ENV, "33")
    before = sched.current()
    seen: dict[str, sched.Policy] = {}

    def look(runner: GraphRunner) -> None:
        seen["runner"] = sched.current()
        for name, child in runner.children.items():
            seen[name] = sched.current(child.pid)  # a process's main thread: its pid

    with GraphRunner(CONFIG, tmp_path / "bag", duration=0.5, timing="realtime",
                     processes=True, paired=True, params=PARAMS, context=own_domain_context,
                     log_dir=tmp_path / "log") as graph:
        graph.at(10, look)
        result = graph.run()
    assert result.error is None, result.error
    fifo = sched.Policy(os.SCHED_FIFO, 33)  # the recorder's process one below the rig's
    assert seen == {"runner": sched.Policy(os.SCHED_FIFO, 32), PLANT: fifo, OBSERVER: fifo,
                    CONTROLLER: fifo}
    assert result.rt_priority == 33 and result.paired
    assert result.kept_awake == 0  # --keep-awake off by default (the composed test: on)
    assert sched.current() == before  # the test's thread is back to its own policy


def test_lockstep_runs_stay_under_the_normal_policy_unless_asked(tmp_path: Path) -> None:
    """'auto' takes SCHED_FIFO in realtime only; a lockstep rig is deterministic anyway."""
    lockstep = GraphRunner(CONFIG, None, duration=0.01, timing="lockstep")
    forced = GraphRunner(CONFIG, None, duration=0.01, timing="lockstep", fifo="on")
    off = GraphRunner(CONFIG, None, duration=0.01, timing="realtime", fifo="off",
                      params=PARAMS)
    assert (lockstep.rt_priority, off.rt_priority) == (0, 0)
    assert forced.rt_priority == sched.priority_from_env(os.environ)
    with pytest.raises(ValueError, match="paired needs processes=True"):
        GraphRunner(CONFIG, None, duration=0.01, paired=True)


@pytest.mark.skipif(not _permitted(), reason="SCHED_FIFO not permitted here")
def test_the_composed_loop_runs_above_its_bag_process_and_ros_threads(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Within one SCHED_FIFO priority nothing preempts: the loop's thread one above the bag's
    process and the faces' threads, each CPU with its idle poller where asked (--keep-awake
    on; test_keep_awake: their policy), all back after the run."""
    from hydro_bringup.composed.runner import ComposedRunner

    monkeypatch.setenv(sched.PRIORITY_ENV, "33")
    before = sched.current()
    seen: dict[str, Any] = {}

    with ComposedRunner(CONFIG.with_name("fig7.yaml"), tmp_path / "bag", duration=0.3,
                        timing="realtime", keep_awake="on") as runner:

        def look(k: int, total: int, wall: float) -> None:  # the loop's progress call
            bag = getattr(runner._bag, "_process", None)
            assert bag is not None and runner.ros is not None
            seen.setdefault("loop", sched.current())
            seen.setdefault("bag", sched.current(bag.pid))
            thread = runner.ros._thread
            assert thread is not None and thread.native_id is not None
            seen.setdefault("ros", sched.current(thread.native_id))

        runner.progress = look
        result = runner.run()
    assert result.completed == 15_000
    ncpus = len(os.sched_getaffinity(0))
    assert result.rt_priority == 33 and result.kept_awake == ncpus
    assert f"(realtime, composed, one compiled loop, SCHED_FIFO 33, {ncpus} CPUs kept awake)" \
        in format_summary(result)
    assert seen["loop"] == sched.Policy(os.SCHED_FIFO, 33)
    assert seen["bag"] == seen["ros"] == sched.Policy(os.SCHED_FIFO, 32)
    assert sched.current() == before
