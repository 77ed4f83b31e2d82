"""Realtime pacing of the plant: the sample clock and the zero-order hold of the commands.

Pure: wall times come in as floats, decisions go out as ints and bools. A tick that comes late
integrates the samples it missed unpublished (``overruns``), so simulated time keeps to the wall
clock (docs/interfaces.md, "Time").
"""

from __future__ import annotations

from collections.abc import Mapping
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

    def behind(self, now: float, k: int, samples: int | None = None) -> int:
        """With sample ``k`` published last, how many samples a tick at ``now`` integrates
        unpublished before it publishes the one that is due (0 when on time); with
        ``samples`` (the run's), none past its last sample ``samples - 1``."""
        due = max(self.sample_at(now) - (k + 1), 0)
        return due if samples is None else min(due, max(samples - 1 - k, 0))

    def anchor(self, now: float, until_first_tick: float) -> None:
        """Put the samples on the grid of a periodic timer whose first call is
        ``until_first_tick`` seconds after ``now``: that call is sample 1's deadline, call n is
        sample n's. rcl advances a timer by whole periods from its own start (absolute
        deadlines: lateness never accumulates), so a tick is behind only when it comes a whole
        period after its own deadline; anchored on the run's start instead, the time from it
        to the timer's creation (publishing sample 0) would be taken from every tick's
        margin."""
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


LATENCY_BIN_S = 1e-5  # the command latency's resolution: 10 us
LATENCY_SPAN_S = 0.1  # binned up to here (a later command counts in the last bin; max is exact)
LATENCY_RING = 4096  # samples whose publish time is kept (a command older than this: not timed)


class CommandLatency:
    """Realtime: from the plant sending measurement k to the plant receiving command k, the
    command path's whole round trip, where a realtime deadline is kept. Binned at
    LATENCY_BIN_S; each sample timed once, by its first command."""

    def __init__(self) -> None:
        self._sent_k = [-1] * LATENCY_RING  # the sample whose publish time is at k % ring
        self._sent_t = [0.0] * LATENCY_RING
        self._bins = [0] * (int(round(LATENCY_SPAN_S / LATENCY_BIN_S)) + 1)
        self.count = 0
        self.max_s = 0.0

    def sent(self, k: int, t: float) -> None:
        """Measurement ``k`` goes out at ``t`` (monotonic s)."""
        slot = k % LATENCY_RING
        self._sent_k[slot], self._sent_t[slot] = k, t

    def received(self, k: int, t: float) -> None:
        """A command for sample ``k`` came at ``t``; only the first of sample k is timed."""
        slot = k % LATENCY_RING
        if self._sent_k[slot] != k:
            return
        self._sent_k[slot] = -1
        latency = max(t - self._sent_t[slot], 0.0)
        self._bins[min(int(latency / LATENCY_BIN_S), len(self._bins) - 1)] += 1
        self.count += 1
        self.max_s = max(self.max_s, latency)

    def percentile(self, q: float) -> float:
        """The q-th percentile [s], as the upper edge of its bin (0 before any command)."""
        if not self.count:
            return 0.0
        rank = q / 100.0 * self.count
        seen = 0
        last = len(self._bins) - 1  # beyond the span: its edge is the max
        for i, n in enumerate(self._bins):
            seen += n
            if seen >= rank and n:
                return self.max_s if i == last else min((i + 1) * LATENCY_BIN_S, self.max_s)
        return self.max_s

    def report(self) -> dict[str, float | int]:
        """The plant report's keys (microseconds), none before the first timed command."""
        if not self.count:
            return {}
        return {"latency_samples": self.count,
                "latency_p50_us": round(self.percentile(50) * 1e6, 1),
                "latency_p99_us": round(self.percentile(99) * 1e6, 1),
                "latency_max_us": round(self.max_s * 1e6, 1)}


def reported_latency(report: Mapping[str, str]) -> dict[str, float]:
    """p50, p99, max [s] from a plant report's values (:meth:`CommandLatency.report`, as
    strings in its /diagnostics); empty if it has none."""
    try:
        return {name: float(report[f"latency_{name}_us"]) * 1e-6 for name in ("p50", "p99", "max")}
    except (KeyError, ValueError):
        return {}
