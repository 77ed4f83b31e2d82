"""The runner's checks while a run goes on, every TICK_S (on a steady timer: a busy executor
does not return from its spin, and a timer is an event like any other): progress, the
children's parameters, the release of a held plant, the actions due, a stop request, and what
ends the run: a bag that can no longer be written (a full disk), a node's ERROR report, a dead
child, no start or no progress in time, the end of the plant.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from hydro_bringup.rig.progress import Progress
from hydro_bringup.running.plant_view import PlantView
from hydro_bringup.running.processes import Children
from hydro_bringup.running.recorder import Recorder
from hydro_node_common import StopRequest


@dataclass(frozen=True)
class Limits:
    """How long a run may take to publish sample 0, and then go without progress [s]."""

    start_timeout_s: float
    stall_timeout_s: float


class Watch:
    """One run's checks. ``each_tick`` runs first on every tick (parameters, the plant's
    release, the actions due); ``waiting()`` says what sample 0 still waits for."""

    def __init__(self, recorder: Recorder, plant: PlantView, children: Children | None,
                 stop: StopRequest, limits: Limits, *, samples: int, started_at: float,
                 each_tick: Callable[[], None], waiting: Callable[[], str],
                 progress: Progress | None) -> None:
        self.recorder = recorder
        self.plant = plant
        self.children = children
        self.stop = stop
        self.limits = limits
        self.samples = samples
        self.started_at = started_at
        self.each_tick = each_tick
        self.waiting = waiting
        self.progress = progress
        self.error: str | None = None
        self.usage_error = False  # a child rejected its parameters (exit code 2)
        self._last_count, self._last_change = -1, time.monotonic()

    def tick(self) -> str | None:
        """One round of checks: what ends the run ('stop', 'error' with :attr:`error`, or
        'plant'), or None while it goes on."""
        rec = self.recorder
        now = time.monotonic()
        count = rec.counts[rec.x3_topic]
        if count != self._last_count:
            self._last_count, self._last_change = count, now
        if self.progress is not None and rec.first_at is not None:
            self.progress(count, self.samples, now - rec.first_at)
        self.each_tick()
        if self.stop.requested:
            return "stop"
        self.error = self._check(rec.first_at is not None, now - self._last_change)
        if self.error is not None:
            return "error"
        return "plant" if self.plant.done() else None

    def _check(self, started: bool, since_progress: float) -> str | None:
        """An error that ends the run: the bag's failed write, a node's ERROR report, a dead
        child, no progress."""
        rec = self.recorder
        if rec.bag_error is not None:
            return f"the bag could not be written: {rec.bag_error}"
        if rec.errors and not self.plant.done():
            return rec.errors[0]
        if self.children is not None:
            ended = self.children.unexpected_end(rec.newest_sample, rec.get_logger().warning)
            if ended is not None:
                self.usage_error = self.usage_error or ended[1] == 2
                return ended[0]
        if not started and time.monotonic() - self.started_at > self.limits.start_timeout_s:
            return (f"the graph did not start within {self.limits.start_timeout_s:g} s"
                    f"{self.waiting()}")
        if started and since_progress > self.limits.stall_timeout_s:
            return (f"no progress for {self.limits.stall_timeout_s:g} s at sample "
                    f"{rec.counts[rec.x3_topic]}"
                    f"{stall_reason(rec.counts, rec.x3_topic, rec.last_reports())}")
        return None


REFUSALS = ("out_of_range", "bad_messages", "rejected_commands", "nonfinite_commands")
"""The counters of a node that refused what it was sent (a stalled lockstep run's likely why)."""


def stall_reason(counts: Mapping[str, int], x3_topic: str,
                 reports: Mapping[str, Mapping[str, str]]) -> str:
    """What a stalled run waits for, for its one line: the topics behind the plant's samples
    and the nodes that refused inputs ('' if nothing says)."""
    behind = [f"{topic} has {n}" for topic, n in counts.items()
              if topic != x3_topic and n < counts[x3_topic] and topic.rsplit("/", 1)[-1]
              in ("position", "estimate", "command")]
    refused = [f"{node.lstrip('/')} {name} {value}" for node, report in sorted(reports.items())
               for name, value in report.items()
               if name in REFUSALS and value not in ("0", "")]
    parts = (["; ".join(behind)] if behind else []) + (
        ["refused: " + ", ".join(refused)] if refused else [])
    return f" ({'; '.join(parts)})" if parts else ""


__all__ = ["Limits", "Watch", "stall_reason"]
