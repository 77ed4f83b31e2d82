"""Rigs on one ROS domain: a second rig with the same node names is refused before it creates a
node (hydro_bringup.rig.lock), and the first runs exactly as alone; a node that dies is
named
in the run's failure at once; nothing of a killed process is left in /dev/shm.

(Rigs under different namespaces on one domain: tests/bringup/running/test_namespace.py.)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT, Scenario
from hydro_bringup.rig.lock import RigCollision, held
from hydro_bringup.running.graph import GraphRunner, RunResult
from hydro_bringup.running.shm import (
    SHM_DIR,
    YOUNG_S,
    mapped_shm_by_pid,
    owner_state,
    shm_base,
    shm_entries,
)

from support.ros import shm_leaks

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / "config" / "fig7.yaml"


def _bits(values: Any) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).view(np.int64)


def _assert_is_the_engine(result: RunResult, duration: float) -> None:
    scenario = Scenario.from_file(CONFIG, duration)
    traj, n = simulate(scenario), scenario.samples
    assert result.ok, result.error
    np.testing.assert_array_equal(result.k, np.arange(n))
    np.testing.assert_array_equal(_bits(result.x3), _bits(traj.x[:n, 2]))
    np.testing.assert_array_equal(_bits(result.u), _bits(traj.u[:n]))


@pytest.mark.parametrize(("first", "second"), [(False, True), (True, False)],
                         ids=["one-process-then-processes", "processes-then-one-process"])
def test_a_second_rig_with_the_same_names_is_refused_and_the_first_runs_as_alone(
    first: bool, second: bool, tmp_path: Path, own_domain_context: Any
) -> None:
    """Rig B tries to start once rig A's nodes are up: B raises RigCollision with the line
    naming the way out, before any node or bag of its own; A's samples are the engine's bit
    for bit, as when it runs alone. (A holds its claim from start to close, and the start
    order does not matter: whichever claims first runs.)"""
    duration, refusals = 0.005, []

    def start_b() -> None:
        with GraphRunner(CONFIG, tmp_path / "b", duration=duration, processes=second,
                         context=own_domain_context, log_dir=tmp_path / "b_log") as b:
            with pytest.raises(RigCollision) as refused:
                b.start()
            refusals.append(str(refused.value))
            assert not b.nodes and not b.children and b.recorder is None

    with GraphRunner(CONFIG, tmp_path / "a", duration=duration, processes=first,
                     context=own_domain_context, log_dir=tmp_path / "a_log") as a:
        a.start()
        start_b()
        result = a.run()
    assert len(refusals) == 1
    line = refusals[0]
    assert len(line.splitlines()) == 1
    assert "another rig runs with these node names (/hydro_plant, /hydro_observer" in line
    assert f"on ROS domain {own_domain_context.get_domain_id()} (pid {os.getpid()}" in line
    assert "--namespace /rig1" in line and "ROS_DOMAIN_ID" in line
    assert not (tmp_path / "b").exists()
    _assert_is_the_engine(result, duration)
    assert not held(own_domain_context.get_domain_id(), "")  # released by close


def test_hydro_run_beside_a_running_rig_exits_2_with_the_line(
    tmp_path: Path, ros_context: Any
) -> None:
    with GraphRunner(CONFIG, None, duration=0.001, context=ros_context) as running:
        running.start()
        env = {**os.environ, "ROS_DOMAIN_ID": str(ros_context.get_domain_id())}
        done = subprocess.run([sys.executable, "-m", "hydro_bringup.cli", "run", str(CONFIG),
                               "--out", str(tmp_path / "b"), "--duration", "0.001", "--quiet"],
                              capture_output=True, text=True, timeout=60, env=env)
        # the way out it names works: the same rig under that namespace runs
        beside = subprocess.run([sys.executable, "-m", "hydro_bringup.cli", "run", str(CONFIG),
                                 "--out", str(tmp_path / "c"), "--duration", "0.001", "--quiet",
                                 "--namespace", "/rig1"],
                                capture_output=True, text=True, timeout=60, env=env)
    assert done.returncode == 2, done.stderr
    err = done.stderr.strip()
    assert len(err.splitlines()) == 1 and err.startswith("hydro: another rig runs"), err
    assert "--namespace /rig1" in err
    assert not (tmp_path / "b").exists()
    assert beside.returncode == 0, beside.stderr
    assert "status        OK" in beside.stdout


@pytest.mark.parametrize(("node", "sig", "words"), [
    (CONTROLLER, signal.SIGKILL, "died of SIGKILL"),
    (OBSERVER, signal.SIGTERM, "exited with code 0"),  # stopped cleanly, but not by us
    (PLANT, signal.SIGKILL, "died of SIGKILL"),
])
def test_a_node_that_dies_is_named_at_once_and_leaves_nothing_in_dev_shm(
    node: str, sig: signal.Signals, words: str, tmp_path: Path, own_domain_context: Any
) -> None:
    """Lockstep, three processes: a node process ends at sample 100 (not by GraphRunner.kill).
    The run fails at once with which node, how and at which sample (not 'no progress' 30 s
    later); after close, with this process's context still up (it maps the dead node's
    segments until it notices the death), nothing of the dead node is left in /dev/shm."""
    before = shm_entries()
    ended: list[float] = []

    def end(runner: GraphRunner) -> None:
        runner.children[node].send_signal(sig)
        ended.append(time.monotonic())

    with GraphRunner(CONFIG, tmp_path / "bag", duration=0.2, processes=True,
                     context=own_domain_context, log_dir=tmp_path / "log") as runner:
        runner.at(100, end)
        result = runner.run()
        named_after = time.monotonic() - ended[0]
    assert result.error is not None and not result.ok
    assert f"{node} {words} at sample " in result.error, result.error
    sample = int(result.error.split(" at sample ")[1].split()[0].rstrip(":"))
    assert 100 <= sample < result.samples
    assert named_after < 5.0, named_after  # measured ~0.1-0.3 s; the stall timeout is 30 s
    assert shm_leaks(before) == []


def _files(names: set[str]) -> set[tuple[str, int]]:
    """(name, inode) of each Fast DDS file of these segments (with its lock file and semaphore)
    that exists now: a name can be taken again by a new file (a port number is reused)."""
    out = set()
    for base in names:
        for name in (base, f"{base}_el", f"sem.{base}_mutex"):
            try:
                out.add((name, (SHM_DIR / name).stat().st_ino))
            except FileNotFoundError:
                pass
    return out


def _tree(pid: int) -> list[int]:
    """``pid`` and its children (a runner's node processes)."""
    try:
        return [pid, *(int(c) for t in Path(f"/proc/{pid}/task").iterdir()
                       for c in (t / "children").read_text().split())]
    except OSError:
        return [pid]


def _mapped(pids: list[int]) -> set[str]:
    names: set[str] = set()
    for pid in pids:
        try:
            maps = Path(f"/proc/{pid}/maps").read_text()
        except OSError:
            continue
        names |= {line.rsplit("/dev/shm/", 1)[1] for line in maps.splitlines()
                  if "/dev/shm/fastrtps_" in line and not line.endswith("(deleted)")}
    return names


@pytest.mark.parametrize("processes", [False, True], ids=["one_process", "processes"])
def test_a_killed_runner_s_files_are_removed_by_the_next_run(
    processes: bool, tmp_path: Path, ros_domain_id: int, own_domain_context: Any
) -> None:
    """SIGKILL of `hydro run` itself leaves its Fast DDS files (nothing of it is left to remove
    them), and with --processes its nodes, stopped by its death, leave their ports (their
    peers still mapped them); the next runner's start removes them (nobody maps them, and
    their owners' locks are free or gone)."""
    before = shm_entries()
    child = subprocess.Popen([sys.executable, "-m", "hydro_bringup.cli", "run", str(CONFIG),
                              "--out", str(tmp_path / "killed"), "--duration", "5", "--quiet",
                              *(["--processes"] if processes else [])],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             env={**os.environ, "ROS_DOMAIN_ID": str(ros_domain_id)})
    pids = [child.pid]
    try:
        deadline = time.monotonic() + 60
        theirs: set[str] = set()
        while time.monotonic() < deadline:  # its participants' files, old enough to judge
            pids = _tree(child.pid)
            theirs = _mapped(pids) - before
            ages = [time.time() - (SHM_DIR / f"{n}_el").stat().st_mtime for n in theirs
                    if (SHM_DIR / f"{n}_el").exists()]
            if (ages and min(ages) > 2 * YOUNG_S and (tmp_path / "killed").exists()
                    and len(pids) >= 1 + 3 * processes):
                break
            time.sleep(0.05)
        assert theirs, "the run never mapped its shared memory"
        files = _files(theirs)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    deadline = time.monotonic() + 30
    while any(Path(f"/proc/{pid}").exists() for pid in pids[1:]) and time.monotonic() < deadline:
        time.sleep(0.05)  # the nodes stop on their parent's death (PR_SET_PDEATHSIG)
    # (on a machine shared with other runs, another runner's start may remove them first)
    with GraphRunner(CONFIG, None, duration=0.001, context=own_domain_context) as runner:
        runner.start()
        # what is still there has a new owner (a port number is taken again by a live
        # participant, which reclaims the file), or a live process maps it
        mapped = {shm_base(n) for names in mapped_shm_by_pid().values() for n in names}
        still = {shm_base(name) for name, _ in files & _files(theirs)}
        assert all(owner_state(b) == "alive" or b in mapped for b in still), still
        assert runner.run().ok


def test_the_refusal_suggests_a_namespace_no_rig_claims(ros_context: Any) -> None:
    domain = ros_context.get_domain_id()
    with GraphRunner(CONFIG, None, duration=0.001, context=ros_context) as plain, \
            GraphRunner(CONFIG, None, duration=0.001, context=ros_context,
                        namespace="/rig1") as rig1:
        plain.start()
        rig1.start()
        assert held(domain, "") and held(domain, "/rig1") and not held(domain, "/rig2")
        for namespace in ("", "/rig1"):
            with GraphRunner(CONFIG, None, duration=0.001, context=ros_context,
                             namespace=namespace) as again:
                with pytest.raises(RigCollision, match=r"--namespace /rig2\)"):
                    again.start()
