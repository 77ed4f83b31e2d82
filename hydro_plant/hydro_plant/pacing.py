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
        """The sample the wall clock is in at time ``t``.

        Args:
            t: The wall time [s].

        Returns:
            ``int((t - start) / te)`` (negative before the start).
        """
        return int((t - self.start) / self.te)

    def deadline(self, k: int) -> float:
        """The wall time at which sample ``k`` is due.

        Args:
            k: The sample.

        Returns:
            ``start + k te`` [s of wall time].
        """
        return self.start + k * self.te

    def behind(self, now: float, k: int, samples: int | None = None) -> int:
        """With sample ``k`` published last, how many samples a tick at ``now`` integrates
        unpublished before it publishes the one that is due (0 when on time); with
        ``samples`` (the run's), none past its last sample ``samples - 1``.

        Args:
            now: The wall time of the tick [s].
            k: The sample published last.
            samples: The run's number of samples, None for no end.

        Returns:
            The number of samples to integrate unpublished (>= 0).
        """
        due = max(self.sample_at(now) - (k + 1), 0)
        return due if samples is None else min(due, max(samples - 1 - k, 0))

    def anchor(self, now: float, until_first_tick: float) -> None:
        """Put the samples on the grid of a periodic timer whose first call is
        ``until_first_tick`` seconds after ``now``: that call is sample 1's deadline, call n is
        sample n's. rcl advances a timer by whole periods from its own start (absolute
        deadlines: lateness never accumulates), so a tick is behind only when it comes a whole
        period after its own deadline; anchored on the run's start instead, the time from it
        to the timer's creation (publishing sample 0) would be taken from every tick's
        margin.

        Args:
            now: The wall time [s].
            until_first_tick: The time from ``now`` to the timer's first call [s].
        """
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

        Args:
            k: The sample the command answers.
            u: The valve current [A].
            now_k: The sample the plant is at.
            fresh: False for a replacement that must not feed the watchdog.

        Returns:
            Whether the command feeds the watchdog and whether it came late.
        """
        receipt = Receipt(fresh=fresh and k > self.k, late=k < now_k)
        if k >= self.k:
            self.u, self.k = u, k
        return receipt

    def missing(self, k: int, published: bool) -> bool:
        """Whether published sample ``k`` went without its command until the next tick.

        Args:
            k: The sample.
            published: Whether sample ``k`` was published.

        Returns:
            True when it was published and the held command is not for it.
        """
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
        """Measurement ``k`` goes out at ``t`` (monotonic s).

        Args:
            k: The sample.
            t: The monotonic time it was published [s].
        """
        slot = k % LATENCY_RING
        self._sent_k[slot], self._sent_t[slot] = k, t

    def received(self, k: int, t: float) -> None:
        """A command for sample ``k`` came at ``t``; only the first of sample k is timed.

        Args:
            k: The sample the command answers.
            t: The monotonic time the command came [s].
        """
        slot = k % LATENCY_RING
        if self._sent_k[slot] != k:
            return
        self._sent_k[slot] = -1
        latency = max(t - self._sent_t[slot], 0.0)
        self._bins[min(int(latency / LATENCY_BIN_S), len(self._bins) - 1)] += 1
        self.count += 1
        self.max_s = max(self.max_s, latency)

    def percentile(self, q: float) -> float:
        """The q-th percentile [s], as the upper edge of its bin (0 before any command).

        Args:
            q: The percentile, 0 to 100.

        Returns:
            The latency [s], at most the largest measured.
        """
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
        """The plant report's keys (microseconds), none before the first timed command.

        Returns:
            ``latency_samples`` and ``latency_p50_us``, ``latency_p99_us``, ``latency_max_us``
            [us, rounded to 0.1], or an empty dict.
        """
        if not self.count:
            return {}
        return {"latency_samples": self.count,
                "latency_p50_us": round(self.percentile(50) * 1e6, 1),
                "latency_p99_us": round(self.percentile(99) * 1e6, 1),
                "latency_max_us": round(self.max_s * 1e6, 1)}


def reported_latency(report: Mapping[str, str]) -> dict[str, float]:
    """p50, p99, max [s] from a plant report's values (:meth:`CommandLatency.report`, as
    strings in its /diagnostics); empty if it has none.

    Args:
        report: The report's key-value pairs.

    Returns:
        ``{'p50': s, 'p99': s, 'max': s}``, empty when a key is missing or unreadable.
    """
    try:
        return {name: float(report[f"latency_{name}_us"]) * 1e-6 for name in ("p50", "p99", "max")}
    except (KeyError, ValueError):
        return {}
