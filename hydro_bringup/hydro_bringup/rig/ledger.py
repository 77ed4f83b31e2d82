"""Which samples k of a topic the recorder got (:class:`SampleLedger`), and :func:`losses`, what
the run should have recorded and did not: docs/interfaces.md, "Every sample accounted".
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping
from dataclasses import dataclass, field


@dataclass
class SampleLedger:
    """The samples seen of one topic: every k < ``next`` but those in ``holes`` ([a, b)).

    Memory grows with the number of holes, not with the run (a clean run holds none). A late
    sample fills its hole; a second copy is counted (``duplicates``), not recorded twice.
    """

    next: int = 0
    holes: list[tuple[int, int]] = field(default_factory=list)
    duplicates: int = 0

    def add(self, k: int) -> None:
        """Sample k was recorded."""
        if k == self.next:  # the usual case: in order
            self.next = k + 1
        elif k > self.next:
            self.holes.append((self.next, k))
            self.next = k + 1
        elif k >= 0:
            self._fill(k)

    def _fill(self, k: int) -> None:
        i = bisect.bisect_right(self.holes, k, key=lambda hole: hole[0]) - 1  # starts <= k
        if i < 0 or not self.holes[i][0] <= k < self.holes[i][1]:
            self.duplicates += 1
            return
        a, b = self.holes[i]
        self.holes[i : i + 1] = [h for h in ((a, k), (k + 1, b)) if h[0] < h[1]]

    def contiguous(self) -> int:
        """Samples 0, 1, ... seen without a hole."""
        return self.holes[0][0] if self.holes else self.next

    def missing(self, end: int) -> int:
        """Samples k < ``end`` not seen."""
        inside = sum(min(b, end) - a for a, b in self.holes if a < end)
        return inside + max(0, end - self.next)

    def first_missing(self, end: int) -> int | None:
        """The first sample k < ``end`` not seen; None if there is none."""
        first = self.contiguous()
        return first if first < end else None


@dataclass(frozen=True)
class Loss:
    """Samples of a topic that should be in the bag and are not."""

    topic: str
    lost: int
    expected: int
    first: int | None  # the first sample missing (it may be one never published, when few)

    def describe(self) -> str:
        where = f" (first missing k = {self.first})" if self.first is not None else ""
        return f"{self.topic} lost {self.lost} of {self.expected} samples{where}"


def losses(
    ledgers: Mapping[str, SampleLedger], end: int, unpublished: Mapping[str, int]
) -> list[Loss]:
    """The topics with samples k < ``end`` missing beyond ``unpublished[topic]`` (samples the
    run never published on it: dropped by a sensor fault, skipped by a realtime overrun)."""
    out = []
    for topic, ledger in ledgers.items():
        excused = unpublished.get(topic, 0)
        lost = ledger.missing(end) - excused
        if lost > 0:
            out.append(Loss(topic, lost, end - excused, ledger.first_missing(end)))
    return out
