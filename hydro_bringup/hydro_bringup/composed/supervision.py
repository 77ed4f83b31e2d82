"""A composed run without an active controller: the plant's rules (docs/safety.md), from the
plant's pure watchdog module."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

from hydro_bringup.closed_loop.blocks import BlockLoop
from hydro_msgs_py.qos import REALTIME
from hydro_plant.pacing import SampleClock
from hydro_plant.watchdog import ON_TIMEOUT_FAILSAFE, CommandWatchdog, safety_from_params

LOG = logging.getLogger("hydro.composed")


class NoController:
    """What the loop does while no controller is active (deactivated, none activated after
    it). It holds the last command from the next sample on; in realtime the command watchdog
    trips once watchdog.timeout of wall time has passed without one, and the valve gets
    watchdog.failsafe_current from the sample where it ran out; in lockstep
    lockstep.on_timeout decides: 'wait' (the default: the caller pauses the loop until a
    controller is active), 'hold' holds, 'failsafe' applies the fail-safe current. A
    controller active again commands from the next sample on."""

    def __init__(self, plant_params: Mapping[str, Any], timing: str, te: float) -> None:
        self.safety = safety_from_params(plant_params)
        self.timing = timing
        self.watchdog = CommandWatchdog(SampleClock(te))
        self.trips = 0

    def start(self, t0: float) -> None:
        """The run's sample 0 is due at wall time ``t0`` (realtime)."""
        self.watchdog.clock.start = t0

    def watch(self, loop: BlockLoop, commanded: bool, now: float) -> bool:
        """Before a block, at wall time ``now``: ``commanded`` whether a controller is active.
        True: lockstep 'wait', the caller waits for a controller."""
        if commanded:
            if loop.holding:
                loop.release()
            self.watchdog.feed(now)
            return False
        loop.hold()
        safety = self.safety
        if self.timing == REALTIME:
            verdict = self.watchdog.check(now, loop.k - 1, safety.watchdog_timeout)
            if verdict.tripped and verdict.failsafe_from is not None:
                self.trips += 1
                LOG.warning("no active controller for %g s: the valve gets the fail-safe "
                            "current %g A from sample %d", safety.watchdog_timeout,
                            safety.failsafe_current, verdict.failsafe_from)
                loop.failsafe(verdict.failsafe_from, safety.failsafe_current)
            return False
        if safety.on_timeout == ON_TIMEOUT_FAILSAFE:
            if not loop.in_failsafe:
                loop.failsafe(loop.k, safety.failsafe_current)
            return False
        return safety.lockstep_waits
