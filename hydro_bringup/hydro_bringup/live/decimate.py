"""Which samples the live view forwards: every topic keeps the same samples k (k % stride == 0),
the stride a power of two sized to a screen's rate of wall time; docs/foxglove/README.md.
"""

from __future__ import annotations

import time
from collections.abc import Callable

DEFAULT_RATE = 50.0
"""Samples per second of wall time the live view forwards per topic (``--live-rate``)."""
RETUNE_S = 1.0  # how often the stride follows the rate the samples come at
CHECK_EVERY = 256  # calls between two looks at the clock (a clock read per message costs)


def stride_for(samples_per_s: float, rate: float) -> int:
    """The smallest power of two ``s`` with ``samples_per_s / s <= rate`` (1 at least).

    Args: ``samples_per_s``: the samples the rig makes per second of wall time; ``rate``: the
    samples per second to keep. Returns the stride. Raises ValueError for a rate <= 0.
    """
    if not rate > 0.0:
        raise ValueError(f"live rate {rate!r}: expected a rate > 0 Hz")
    stride = 1
    while samples_per_s / stride > rate:
        stride *= 2
    return stride


class Decimator:
    """Keeps sample k of every topic where k % :attr:`stride` == 0, so that each kept sample
    has its message on every topic (truth and estimate pair by stamp); the stride starts
    at what a realtime rig needs (one sample per Te of wall time) and follows the rate the
    samples really come at (a lockstep rig's, slower or faster) every RETUNE_S."""

    def __init__(self, te_ns: int, rate: float = DEFAULT_RATE,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if te_ns <= 0:
            raise ValueError(f"Te {te_ns} ns: expected a period > 0")
        self.te_ns, self.rate, self._clock = te_ns, rate, clock
        self.stride = stride_for(1e9 / te_ns, rate)
        self._calls = 0
        self._since: float | None = None  # wall time of the window's start
        self._k_since = 0  # the newest sample at the window's start
        self.newest = -1  # the newest sample seen

    def keep(self, stamp_ns: int) -> bool:
        """Whether the message stamped ``stamp_ns`` goes to the screen (a stamp off the
        sample grid, or negative, never does)."""
        k, rest = divmod(stamp_ns, self.te_ns)
        if rest or k < 0:
            return False
        if k > self.newest:
            self.newest = k
        self._calls += 1
        if self._calls >= CHECK_EVERY:
            self._calls = 0
            self._retune()
        return k % self.stride == 0

    def _retune(self) -> None:
        now = self._clock()
        if self._since is None:
            self._since, self._k_since = now, self.newest
            return
        elapsed = now - self._since
        if elapsed >= RETUNE_S:
            self.stride = stride_for((self.newest - self._k_since) / elapsed, self.rate)
            self._since, self._k_since = now, self.newest


__all__ = ["DEFAULT_RATE", "Decimator", "stride_for"]
