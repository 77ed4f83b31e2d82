"""Waiting on ROS conditions without sleeping, and finding leaked Fast DDS shared memory."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from hydro_bringup.running.shm import SHM_DIR, mapped_shm_by_pid, shm_base, shm_entries

__all__ = ["SHM_DIR", "shm_base", "shm_entries"]


class Spinnable(Protocol):
    def spin_once(self, timeout_sec: float | None = None) -> None: ...


def wait_for(predicate: Callable[[], bool], executor: Spinnable, timeout: float) -> bool:
    """Spin ``executor`` until ``predicate()`` is true; False if ``timeout`` seconds pass first.

    The predicate is checked before each spin, so a condition that already holds costs nothing.
    """
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        executor.spin_once(timeout_sec=min(0.05, remaining))


def poll_until(condition: Callable[[], bool], timeout: float = 30.0) -> bool:
    """Poll ``condition()`` every 10 ms until it holds; False if ``timeout`` seconds pass first.
    For state a spinning thread or another process changes (no executor to spin here)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def matched_count(entity: Any) -> int:
    """Peers matched with a publisher (its subscriptions) or a subscription (its publishers)."""
    if hasattr(entity, "get_subscription_count"):
        return int(entity.get_subscription_count())
    return int(entity.get_publisher_count())


def wait_for_matched(entity: Any, n: int, executor: Spinnable, timeout: float) -> bool:
    """Spin until publisher/subscription ``entity`` has at least ``n`` matched peers."""
    return wait_for(lambda: matched_count(entity) >= n, executor, timeout)


def _is_self_or_descendant(pid: int, ancestor: int) -> bool:
    while pid > 1:
        if pid == ancestor:
            return True
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            return False
        pid = int(stat.rsplit(")", 1)[1].split()[1])
    return pid == ancestor


@dataclass(frozen=True)
class ShmLeak:
    name: str
    holders: tuple[int, ...]  # our pid or our children's that still map it; () = nobody

    def __str__(self) -> str:
        if self.holders:
            return f"/dev/shm/{self.name} (still mapped by pid {', '.join(map(str, self.holders))})"
        return f"/dev/shm/{self.name} (mapped by no process: left by a process that died)"


class MappedBy:
    """Who was seen mapping each Fast DDS segment: this process tree, or only others.

    A segment nobody maps any more was left by a process that died; whether that process was
    ours can only be seen while it lived. Participants on another domain (another test run on
    this machine) never map ours, and ours never map theirs.
    """

    def __init__(self, me: int | None = None) -> None:
        self.me = os.getpid() if me is None else me
        self.ours: set[str] = set()
        self.others: set[str] = set()
        self._is_ours: dict[int, bool] = {}

    def add(self, by_pid: dict[int, set[str]]) -> None:
        """Record one look at /proc (``mapped_shm_by_pid()``)."""
        for pid, names in by_pid.items():
            if pid not in self._is_ours:
                self._is_ours[pid] = _is_self_or_descendant(pid, self.me)
            (self.ours if self._is_ours[pid] else self.others).update(map(shm_base, names))

    def only_others(self, base: str) -> bool:
        return base in self.others and base not in self.ours


class ShmWatch:
    """Look at who maps the Fast DDS segments every ``period_s`` until stopped (a daemon
    thread), so that a dead process's files can be told ours or another run's. It reads /proc
    only while there are files that were not there at ``before`` (a test without DDS costs a
    directory listing per period)."""

    def __init__(self, before: set[str], period_s: float = 0.25) -> None:
        self.mapped = MappedBy()
        self._before = before
        self._period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="shm-watch", daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        while not self._stop.is_set():
            if shm_entries() - self._before:
                self.mapped.add(mapped_shm_by_pid())
            self._stop.wait(self._period_s)

    def stop(self) -> MappedBy:
        self._stop.set()
        self._thread.join()
        self.mapped.add(mapped_shm_by_pid())
        return self.mapped


def shm_leaks(before: Iterable[str], me: int | None = None,
              seen: MappedBy | None = None) -> list[ShmLeak]:
    """Fast DDS shm files created since ``before`` that this process tree is responsible for.

    A new file counts as leaked if no live process maps its segment (its creator exited without
    cleaning up) or if this process or one of its descendants still maps it (a participant or a
    child process was not shut down).  Files held only by unrelated processes are theirs, and
    so are the files of a dead process that ``seen`` (a :class:`ShmWatch`'s record) only saw
    unrelated processes map.
    """
    me = os.getpid() if me is None else me
    before = set(before)
    leaks = _attribute(shm_entries() - before, me, seen)
    if leaks:
        # Another process may be between creating a file and mapping it, or between
        # unmapping and removing it: look once more before calling it a leak.
        time.sleep(0.5)
        leaks = _attribute({leak.name for leak in leaks} & shm_entries(), me, seen)
    return leaks


def _attribute(new: set[str], me: int, seen: MappedBy | None) -> list[ShmLeak]:
    if not new:
        return []
    by_pid = mapped_shm_by_pid()
    leaks: list[ShmLeak] = []
    for name in sorted(new):
        base = shm_base(name)
        holders = [pid for pid, names in by_pid.items() if base in names]
        ours = tuple(sorted(pid for pid in holders if _is_self_or_descendant(pid, me)))
        if ours or (not holders and not (seen and seen.only_others(base))):
            leaks.append(ShmLeak(name, ours))
    return leaks


class SpinAll:
    """Spin several executors (one per context) as one, for ``wait_for`` across contexts."""

    def __init__(self, *executors: Spinnable) -> None:
        self.executors = executors

    def spin_once(self, timeout_sec: float | None = None) -> None:
        share = None if timeout_sec is None else timeout_sec / len(self.executors)
        for executor in self.executors:
            executor.spin_once(timeout_sec=share)


def lifecycle_controller(node: Any, name: str = "/hydro_controller") -> Any:
    """A real lifecycle node called ``name`` (fully qualified), active, in ``node``'s context
    and spun by ``node``'s executor: what the plant's lifecycle check confirms an announcement
    by (hydro_node_common.lifecycle_check). Destroyed with ``node``."""
    from rclpy.lifecycle import LifecycleNode

    from hydro_node_common.lifecycle_check import split_name

    namespace, base = split_name(name)
    controller = LifecycleNode(base, namespace=namespace, context=node.context)
    controller.trigger_configure()
    controller.trigger_activate()
    executor = node.executor
    executor.add_node(controller)
    destroy = node.destroy_node

    def destroy_both() -> None:
        executor.remove_node(controller)
        # the state machine holds the node's handle (rclpy 7.1; hydro_controller.node)
        controller._state_machine.destroy_when_not_in_use()  # noqa: SLF001
        controller.destroy_node()
        destroy()

    node.destroy_node = destroy_both
    return controller


def announce_controller(node: Any, name: str = "/hydro_controller") -> Any:
    """Announce ``name`` as an active managed controller (hydro_msgs_py.arbitration), with a
    real active lifecycle node of that name (lifecycle_controller), so that the plant and the
    observer admit the commands a test publishes under that sender. Returns the publisher:
    keep it alive (transient local: late joiners get the announcement)."""
    from diagnostic_msgs.msg import DiagnosticStatus

    from hydro_msgs_py import topics
    from hydro_node_common import CONTROLLER_STATE_QOS

    controller = lifecycle_controller(node, name)
    pub = controller.create_publisher(DiagnosticStatus, topics.CONTROLLER_STATE,
                                      CONTROLLER_STATE_QOS)
    pub.publish(DiagnosticStatus(name=name, message="active"))
    return pub
