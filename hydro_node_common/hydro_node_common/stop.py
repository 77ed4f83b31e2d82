"""How a node stops: SIGINT and SIGTERM as a flag, and the graph runner's death as SIGTERM."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Mapping
from typing import Any, Final

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future

PARENT_PID_ENV: Final = "HYDRO_PARENT_PID"
"""Set by the graph runner for its children: a child ends (SIGINT) when the runner dies."""


class StopRequest:
    """SIGINT and SIGTERM as a flag that a steady timer turns into a completed Future.

    A signal handler that raises KeyboardInterrupt while the EventsExecutor is busy running
    callbacks can surface as a pybind11 RuntimeError from inside the executor; a flag never
    does. ``install`` also replaces a SIGINT inherited as ignored (a shell's background job).
    """

    SIGNALS: Final = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signal: int | None = None
        self.done = Future()

    @property
    def requested(self) -> bool:
        return self.signal is not None

    def request(self, signum: int = signal.SIGINT, frame: Any = None) -> None:
        """Ask to stop (the signal handler; callable from anywhere in the main thread)."""
        if self.signal is None:
            self.signal = signum

    def install(self) -> dict[int, Any]:
        """Handle SIGINT and SIGTERM with :meth:`request`; returns the previous handlers."""
        return {sig: signal.signal(sig, self.request) for sig in self.SIGNALS}

    @staticmethod
    def restore(previous: Mapping[int, Any]) -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

    def watch(self, node: Node, period_s: float = 0.05) -> None:
        """Complete :attr:`done` within ``period_s`` of a request, even while the executor
        is busy (a timer is an event like any other)."""

        def check() -> None:
            if self.requested and not self.done.done():
                self.done.set_result(self.signal)

        node.create_timer(period_s, check, clock=Clock(clock_type=ClockType.STEADY_TIME))


def parent_is_gone() -> bool:
    """Ask Linux to send SIGTERM when the graph runner that started us dies (no orphans);
    True if it is already gone. Only for children of the runner (PARENT_PID_ENV set)."""
    parent = os.environ.get(PARENT_PID_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return False
    return os.getppid() != int(parent)  # the parent died before prctl
