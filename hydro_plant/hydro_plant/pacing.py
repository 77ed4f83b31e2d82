"""Realtime pacing of the plant: the sample clock and the zero-order hold of the commands.

Pure: wall times come in as floats (``time.monotonic()`` in the node, a loop's own clock in a
composed rig), decisions go out as ints and bools; nothing here reads a clock or talks to DDS.
Realtime keeps simulated time on the wall clock (docs/design.md, change 11): a tick that comes
late integrates the samples it missed unpublished (``overruns``), so it never runs slow.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class SampleClock:
    """Sample k of a realtime run is due at wall time ``start + k te``."""

    te: float  # the sample period [s]
    start: float = 0.0  # wall time of sample 0 [s] (set when the run starts)

    def sample_at(self, t: float) -> int:
        """The sample the wall clock is in at time ``t``."""
        return int((t - self.start) / self.te)

    def deadline(self, k: int) -> float:
        """The wall time at which sample ``k`` is due."""
        return self.start + k * self.te

    def behind(self, now: float, k: int) -> int:
        """With sample ``k`` published last, how many samples a tick at ``now`` integrates
        unpublished before it publishes the one that is due (0 when on time)."""
        return max(self.sample_at(now) - (k + 1), 0)

    def anchor(self, now: float, until_first_tick: float) -> None:
        """Put the samples on the grid of a periodic timer whose first call is
        ``until_first_tick`` seconds after ``now``: that call is sample 1's deadline, call n is
        sample n's. rcl advances a timer by whole periods from its own start (absolute
        deadlines: lateness never accumulates), so a tick is behind only when it comes a whole
        period after its own deadline; anchored on the run's start instead, the time from it
        to the timer's creation (publishing sample 0: 0.1-0.4 ms measured here) would be taken
        from every tick's margin."""
        self.start = now + until_first_tick - self.te


@dataclass(frozen=True)
class Receipt:
    """What one realtime command did to the hold."""

    fresh: bool  # a command for a newer sample than the one held: it feeds the watchdog
    late: bool  # it came after its sample (applied from now on all the same)


@dataclass
class CommandHold:
    """The zero-order hold: the command of the newest commanded sample (0 A before any)."""

    u: float = 0.0
    k: int = -1  # the sample whose command is held (-1: none yet)

    def receive(self, k: int, u: float, now_k: int, fresh: bool = True) -> Receipt:
        """A command ``u`` for sample ``k`` while the plant is at sample ``now_k``.

        ``fresh=False`` (a non-finite command replaced by the held one) holds without feeding
        the watchdog. A command for an older sample than the held one is not held.
        """
        receipt = Receipt(fresh=fresh and k > self.k, late=k < now_k)
        if k >= self.k:
            self.u, self.k = u, k
        return receipt

    def missing(self, k: int, published: bool) -> bool:
        """Whether published sample ``k`` went without its command until the next tick."""
        return published and self.k != k
