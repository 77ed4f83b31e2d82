"""CPUs kept awake for a realtime run: one SCHED_IDLE busy process per CPU (docs/performance.md,
"Where the time goes"). No rclpy here.

On a virtual machine an idle vCPU halts, and the host wakes it again for the next timer or
packet only when it schedules the vCPU's thread: measured here (Firecracker, guest haltpoll
off), a SCHED_FIFO thread sleeping to absolute 1 ms deadlines woke more than 1 ms late in
0.44 % of its wake-ups, p99 528 us; with a SCHED_IDLE busy process on its CPU, 0.005 %, p99
78 us. A SCHED_IDLE process runs only when nothing else on its CPU wants to (the kernel's
lowest weight; a waking thread preempts it at once, as user code is always preemptible), so
it keeps the CPU out of halt at almost no cost to the rig, which is what ``idle=poll`` or the
guest's haltpoll do machine-wide. The pollers die with the process that started them
(PR_SET_PDEATHSIG), whatever ends it.

Off by default (``hydro run --keep-awake off``): on this VM the host charges the pollers' busy
CPUs to the VM's share, and takes it back as stolen time in stalls of milliseconds. Measured
2026-12-23, fig7 composed realtime, 60 s runs alternating: kept awake 13 385 overruns (0.45 %)
with 60 jiffies of steal; not, 579 and 888 (0.02-0.03 %) with 3 each; fig5 at 1 kHz across
processes, three pairs of 5 s runs: no better kept awake (11-64 missed against 0-19).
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
