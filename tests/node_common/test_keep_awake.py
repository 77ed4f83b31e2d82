"""hydro_node_common.keep_awake: one SCHED_IDLE poller per CPU while a realtime run lasts, gone
with the run, and with the process that started it however that ends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from hydro_node_common.keep_awake import KeepAwake, wants_keep_awake

from support.ros import poll_until


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_the_modes() -> None:
    assert wants_keep_awake("auto", realtime=True) and not wants_keep_awake("auto", False)
    assert wants_keep_awake("on", realtime=False) and not wants_keep_awake("off", True)
    with pytest.raises(ValueError, match="allowed one of"):
        wants_keep_awake("sometimes", True)


def test_one_idle_poller_per_cpu_while_it_lasts() -> None:
    cpus = sorted(os.sched_getaffinity(0))
    with KeepAwake() as awake:
        pollers = awake.pids
        assert len(pollers) == len(cpus)
        # each takes its CPU, then SCHED_IDLE, as its first act
        assert poll_until(lambda: all(_alive(p) and os.sched_getscheduler(p) == os.SCHED_IDLE
                                  for p in pollers))
        assert sorted(min(os.sched_getaffinity(p)) for p in pollers) == cpus
        assert all(len(os.sched_getaffinity(p)) == 1 for p in pollers)
        assert awake.running == len(cpus)
    assert not any(_alive(p) for p in pollers)
    assert awake.running == 0


def test_the_pollers_end_with_a_killed_rig() -> None:
    """A rig killed with SIGKILL runs no exit code: its pollers must not spin on."""
    script = ("import sys, time; from hydro_node_common.keep_awake import KeepAwake\n"
              "awake = KeepAwake().__enter__()\n"
              "print(' '.join(map(str, awake.pids)), flush=True)\n"
              "time.sleep(600)\n")
    rig = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert rig.stdout is not None
        pollers = [int(p) for p in rig.stdout.readline().split()]
        assert pollers and poll_until(lambda: all(_alive(p) for p in pollers))
        assert poll_until(lambda: all(os.sched_getscheduler(p) == os.SCHED_IDLE for p in pollers))
    finally:
        rig.send_signal(signal.SIGKILL)
        rig.wait()
    assert poll_until(lambda: not any(_alive(p) for p in pollers))
