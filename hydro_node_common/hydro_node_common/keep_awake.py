"""CPUs kept awake for a realtime run: one SCHED_IDLE busy process per CPU, so that an idle vCPU
does not halt and wake late (docs/performance.md, "Where the time goes"). Off by default
(``hydro run --keep-awake``). The pollers die with the process that started them. No rclpy.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterable
from typing import Final

KEEP_AWAKE_MODES: Final = ("auto", "on", "off")
"""``hydro run --keep-awake``: auto = realtime runs only; on = every run; off = never."""

_POLLER: Final = """
import ctypes, os, sys
ctypes.CDLL(None).prctl(1, 9)  # PR_SET_PDEATHSIG, SIGKILL: end with the rig
if os.getppid() != int(sys.argv[2]):
    sys.exit(0)  # the rig is already gone
os.sched_setaffinity(0, {int(sys.argv[1])})
os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))  # last: the sign it is set up
while True:
    pass
"""


def wants_keep_awake(mode: str, realtime: bool) -> bool:
    """Whether a run in ``mode`` (KEEP_AWAKE_MODES) keeps its CPUs awake. 'auto': realtime runs
    only (a lockstep run keeps its CPUs busy itself)."""
    if mode not in KEEP_AWAKE_MODES:
        raise ValueError(f"keep_awake = {mode!r}: allowed one of {list(KEEP_AWAKE_MODES)}")
    return mode == "on" or (mode == "auto" and realtime)


class KeepAwake:
    """A context manager: a SCHED_IDLE poller on each of ``cpus`` (default: every CPU this
    process may run on) from enter to exit. Start it before taking SCHED_FIFO: the pollers
    start under the caller's policy and drop to SCHED_IDLE, on their CPU, as their first act."""

    def __init__(self, cpus: Iterable[int] | None = None) -> None:
        self.cpus = sorted(os.sched_getaffinity(0) if cpus is None else cpus)
        self._pollers: list[subprocess.Popen[bytes]] = []

    def __enter__(self) -> KeepAwake:
        if not self._pollers:
            parent = str(os.getpid())
            self._pollers = [
                subprocess.Popen([sys.executable, "-I", "-S", "-c", _POLLER, str(cpu), parent],
                                 stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
                for cpu in self.cpus]
        return self

    @property
    def pids(self) -> list[int]:
        """The pollers' process ids."""
        return [p.pid for p in self._pollers]

    @property
    def running(self) -> int:
        """How many pollers are alive."""
        return sum(p.poll() is None for p in self._pollers)

    def __exit__(self, *_: object) -> None:
        pollers, self._pollers = self._pollers, []
        for poller in pollers:
            poller.kill()
        for poller in pollers:
            poller.wait()
