"""Real-time scheduling of a rig process: SCHED_FIFO for the calling thread, set before
``rclpy.init`` so that the DDS threads and child processes inherit it (docs/design.md,
"SCHED_FIFO"). Where it is not permitted the run goes on under the normal policy with one
warning line. No rclpy here.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Final

PRIORITY_ENV: Final = "HYDRO_RT_PRIORITY"
"""Environment variable: the SCHED_FIFO priority of a rig's processes (1-99; 0: off)."""
DEFAULT_PRIORITY: Final = 50
"""Mid-range, as ``chrt -f 50`` and ros2_control's real-time examples take it: above every
normal process, below the kernel's per-CPU watchdog and migration threads (99)."""
FIFO_MODES: Final = ("auto", "on", "off")
"""``hydro run --fifo``: auto = realtime runs only; on = every run; off = never."""

Setter = Callable[[int, int, os.sched_param], None]


def priority_from_env(env: Mapping[str, str], default: int = DEFAULT_PRIORITY) -> int:
    """The priority ``PRIORITY_ENV`` asks for (``default`` when unset); ValueError (one line)
    when it is not an integer in [0, 99]."""
    text = env.get(PRIORITY_ENV, "").strip()
    if not text:
        return default
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 99:
        raise ValueError(f"{PRIORITY_ENV}={text!r}: allowed an integer in [0, 99] (0: no "
                         "SCHED_FIFO)")
    return value


def helper_priority(priority: int) -> int:
    """The priority of the threads and processes that serve a loop at ``priority`` (a bag's
    writer, a ROS executor, DDS): one below, so that the loop preempts them (SCHED_FIFO does
    not preempt within a priority), 1 at least."""
    return max(1, priority - 1)


def wants_fifo(mode: str, realtime: bool) -> bool:
    """Whether a run in ``mode`` (FIFO_MODES) takes SCHED_FIFO. 'auto': realtime runs only, since
    a lockstep run is deterministic under any scheduling and, running flat out, would hold a core
    at up to the kernel's real-time share (sched_rt_runtime_us, 95 %) for no gain."""
    if mode not in FIFO_MODES:
        raise ValueError(f"fifo = {mode!r}: allowed one of {list(FIFO_MODES)}")
    return mode == "on" or (mode == "auto" and realtime)


@dataclass(frozen=True)
class Policy:
    """A thread's scheduling policy and priority, as os.sched_getscheduler/getparam give them."""

    policy: int
    priority: int


def current(tid: int = 0) -> Policy:
    """The scheduling policy of thread ``tid`` (0: the calling thread)."""
    return Policy(os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)


def set_fifo(priority: int, tid: int = 0, setter: Setter = os.sched_setscheduler
             ) -> str | None:
    """Put thread ``tid`` (0: the calling one) under SCHED_FIFO at ``priority``. None when done;
    otherwise the one-line warning to print (the thread keeps its policy)."""
    try:
        setter(tid, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:  # PermissionError (EPERM) where the policy is not allowed
        return (f"SCHED_FIFO {priority} not permitted ({exc.strerror or exc}); the rig runs "
                "under the normal policy, expect more late commands (grant CAP_SYS_NICE or an "
                f"RLIMIT_RTPRIO; {PRIORITY_ENV}=0 or hydro run --fifo off silences this)")
    return None


def apply_from_env(env: Mapping[str, str], setter: Setter = os.sched_setscheduler
                   ) -> str | None:
    """A node process's start (before ``rclpy.init``): SCHED_FIFO for the calling thread at the
    priority ``PRIORITY_ENV`` names (the graph runner sets it for its children; unset or 0:
    nothing). Returns the warning line where refused; ValueError for a bad value."""
    priority = priority_from_env(env, default=0)
    return set_fifo(priority, 0, setter) if priority > 0 else None


class FifoScope:
    """SCHED_FIFO for the thread that enters it, its previous policy back on exit (even from
    another thread). ``priority`` 0 does nothing. ``warning`` holds the line when refused."""

    def __init__(self, priority: int, setter: Setter = os.sched_setscheduler) -> None:
        self.priority = priority
        self.warning: str | None = None
        self._setter = setter
        self._saved: tuple[int, Policy] | None = None

    def __enter__(self) -> FifoScope:
        if self.priority <= 0 or self._saved is not None:
            return self
        tid = threading.get_native_id()
        before = current(tid)
        self.warning = set_fifo(self.priority, tid, self._setter)
        if self.warning is None:
            self._saved = (tid, before)
        return self

    @property
    def active(self) -> bool:
        """Whether this scope put its thread under SCHED_FIFO (and has not restored it)."""
        return self._saved is not None

    def __exit__(self, *_: object) -> None:
        if self._saved is None:
            return
        tid, before = self._saved
        self._saved = None
        try:
            self._setter(tid, before.policy, os.sched_param(before.priority))
        except ProcessLookupError:  # the thread has ended: nothing to restore
            pass
