"""hydro_node_common.sched: SCHED_FIFO for a rig thread, its inheritance, the warning where it
is refused, and the run modes."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
import threading
from collections.abc import Callable
from typing import TypeVar

import pytest

from hydro_node_common import sched


def _permitted() -> bool:
    """Whether this machine lets us take SCHED_FIFO (it does in the team's container)."""
    probe = [sys.executable, "-c", "import os; os.sched_setscheduler(0, os.SCHED_FIFO, "
             "os.sched_param(1))"]
    return subprocess.run(probe, capture_output=True).returncode == 0


T = TypeVar("T")
needs_fifo = pytest.mark.skipif(not _permitted(), reason="SCHED_FIFO not permitted here")


def _in_thread(job: Callable[[], T]) -> T:
    """Run ``job()`` in a fresh thread (the policy is per thread: the test's own stays
    untouched) and return its result."""
    out: list[T] = []
    thread = threading.Thread(target=lambda: out.append(job()))
    thread.start()
    thread.join()
    return out[0]


@needs_fifo
def test_the_scope_sets_fifo_and_restores_the_policy_before_it() -> None:
    def job() -> tuple[sched.Policy, sched.Policy, sched.Policy, bool]:
        before = sched.current()
        with sched.FifoScope(7) as scope:
            inside = sched.current()
            active = scope.active and scope.warning is None
        return before, inside, sched.current(), active

    before, inside, after, active = _in_thread(job)
    assert inside == sched.Policy(os.SCHED_FIFO, 7) and active
    assert after == before and before.policy == os.SCHED_OTHER


@needs_fifo
def test_threads_and_processes_started_under_the_scope_inherit_fifo() -> None:
    """What rclpy.init's DDS threads and the runner's children get."""
    def job() -> tuple[sched.Policy, list[str]]:
        with sched.FifoScope(9):
            seen: list[sched.Policy] = []
            child = threading.Thread(target=lambda: seen.append(sched.current()))
            child.start()
            child.join()
            proc = subprocess.run(
                [sys.executable, "-c", "import os; print(os.sched_getscheduler(0), "
                 "os.sched_getparam(0).sched_priority)"], capture_output=True, text=True)
        return seen[0], proc.stdout.split()

    thread_policy, proc_policy = _in_thread(job)
    assert thread_policy == sched.Policy(os.SCHED_FIFO, 9)
    assert proc_policy == [str(os.SCHED_FIFO), "9"]


def test_a_refused_policy_gives_one_warning_line_and_changes_nothing() -> None:
    calls: list[int] = []

    def refuse(tid: int, policy: int, param: os.sched_param) -> None:
        calls.append(policy)
        raise PermissionError(errno.EPERM, "Operation not permitted")

    def job() -> tuple[sched.Policy, str | None, bool, sched.Policy]:
        before = sched.current()
        with sched.FifoScope(50, setter=refuse) as scope:
            return before, scope.warning, scope.active, sched.current()

    before, warning, active, inside = _in_thread(job)
    assert warning is not None and "\n" not in warning
    assert "SCHED_FIFO 50 not permitted (Operation not permitted)" in warning
    assert "--fifo off" in warning
    assert not active and inside == before and calls == [os.SCHED_FIFO]  # no restore attempted


def test_priority_zero_leaves_the_thread_alone() -> None:
    def never(tid: int, policy: int, param: os.sched_param) -> None:
        raise AssertionError("priority 0 must not touch the policy")

    with sched.FifoScope(0, setter=never) as scope:
        assert not scope.active and scope.warning is None


@pytest.mark.parametrize(("env", "expected"), [({}, sched.DEFAULT_PRIORITY),
                                               ({sched.PRIORITY_ENV: " 80 "}, 80),
                                               ({sched.PRIORITY_ENV: "0"}, 0)])
def test_the_priority_from_the_environment(env: dict[str, str], expected: int) -> None:
    assert sched.priority_from_env(env) == expected


@pytest.mark.parametrize("bad", ["100", "-1", "fifo", "5.0"])
def test_a_bad_priority_is_one_line_naming_the_variable(bad: str) -> None:
    with pytest.raises(ValueError, match=rf"^{sched.PRIORITY_ENV}='{bad}': allowed an integer "
                       r"in \[0, 99\]"):
        sched.priority_from_env({sched.PRIORITY_ENV: bad})


@pytest.mark.parametrize(("mode", "realtime", "expected"), [
    ("auto", True, True), ("auto", False, False), ("on", False, True), ("on", True, True),
    ("off", True, False), ("off", False, False)])
def test_which_runs_take_fifo(mode: str, realtime: bool, expected: bool) -> None:
    assert sched.wants_fifo(mode, realtime) is expected


def test_an_unknown_mode_is_refused() -> None:
    with pytest.raises(ValueError, match=r"fifo = 'always': allowed one of"):
        sched.wants_fifo("always", True)


def test_a_node_process_takes_the_priority_its_runner_names() -> None:
    """What the node mains do before rclpy.init: nothing unless PRIORITY_ENV asks."""
    calls: list[tuple[int, int, int]] = []

    def record(tid: int, policy: int, param: os.sched_param) -> None:
        calls.append((tid, policy, param.sched_priority))

    assert sched.apply_from_env({}, setter=record) is None
    assert sched.apply_from_env({sched.PRIORITY_ENV: "0"}, setter=record) is None
    assert calls == []
    assert sched.apply_from_env({sched.PRIORITY_ENV: "60"}, setter=record) is None
    assert calls == [(0, os.SCHED_FIFO, 60)]
