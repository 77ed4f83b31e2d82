"""Realtime pacing of the composed loop: which samples are due, and which missed their deadline
(:class:`Pacing`). Pure arithmetic on times given by the caller, so that it is tested without a
clock; docs/design.md, "The composed rig".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

TICK_S = 1e-3
"""The realtime loop's tick: samples due are computed at least this often."""


@dataclass(frozen=True)
class Pacing:
    """The schedule of a realtime run of ``samples`` samples at period ``te`` from ``t0``.

    Sample k is due at t0 + k Te on the monotonic clock. A sample is computed at the first tick
    at or after it is due, and its deadline is the tick after that one: the samples of one tick
    must be computed before the next (a HIL rig's I/O at the tick rate sees each of them by
    then). A sample computed after its deadline is an overrun, computed late and counted,
    never skipped.
    """

    t0: float
    te: float
    samples: int
    tick: float = TICK_S

    def due(self, now: float) -> int:
        """How many samples are due at ``now`` (sample k is due once now >= t0 + k Te)."""
        if now < self.t0:
            return 0
        return min(self.samples, int(math.floor((now - self.t0) / self.te)) + 1)

    def overruns(self, k0: int, k1: int, finished: float) -> int:
        """Of samples k0 .. k1-1, computed by ``finished``, those past their deadline: the
        tick after the first tick at or after t0 + k Te."""
        # late: ceil(k Te / tick) + 1 < (finished - t0) / tick, i.e. k Te / tick <= ceil(f) - 1
        f = (finished - self.t0) / self.tick - 1.0
        last_tick = math.ceil(f) - 1  # samples computable at or before this tick are late
        late_below = math.floor(last_tick * self.tick / self.te) + 1 if last_tick >= 0 else 0
        return max(0, min(k1, late_below) - k0)

    def wake(self, k: int) -> float:
        """When to compute sample ``k``: the first tick at or after it is due (in the past
        when a tick ran past the next boundary: the loop then does not sleep through it)."""
        n = max(math.floor(k * self.te / self.tick) - 1, 0)
        while self.due(self.t0 + n * self.tick) <= k:  # as due() rounds: at most 3 steps
            n += 1
        return self.t0 + n * self.tick
