"""The stamp window: which samples a command may be for and still reach the valve, and the
count of those outside it by sender (docs/safety.md, "The stamp window").

Pure: the caller says which sample the plant published last, so the plant node and the composed
rig's intake share it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Final

IN_WINDOW: Final = "in window"
FUTURE: Final = "future"  # for a sample the plant has not measured yet
STALE: Final = "stale"  # for a sample far behind the one measured last

BEHIND_S: Final = 0.02
"""Realtime: how far behind the sample published last a command may be [s of sample time]
and still be applied (from then on, as a late command); at least BEHIND_MIN samples."""
BEHIND_MIN: Final = 4


@dataclass(frozen=True)
class StampWindow:
    """The samples a command may be for: in lockstep only the pending one (the sample the
    plant published last and waits on); in realtime the one published last and up to
    :attr:`behind` before it. Nothing is in the window before the first sample is out."""

    te: float  # the sample period [s]
    realtime: bool

    @property
    def behind(self) -> int:
        """Realtime: the samples a command may lag the one published last (0 in lockstep)."""
        if not self.realtime:
            return 0
        return max(BEHIND_MIN, math.ceil(BEHIND_S / self.te - 1e-9))

    def classify(self, k: int, published: int) -> str:
        """The verdict on a command for sample ``k`` with sample ``published`` out last
        (-1: none yet).

        Returns:
            FUTURE when ``k > published``, STALE when ``k < published - behind``, else
            IN_WINDOW.
        """
        if k > published:
            return FUTURE
        if k < published - self.behind:
            return STALE
        return IN_WINDOW


@dataclass
class OutsideWindow:
    """The commands refused by the window, by sender and verdict, for the report."""

    counts: dict[str, dict[str, int]] = field(default_factory=dict)

    def refuse(self, sender: str, verdict: str) -> bool:
        """Count one refused command; True when it is the first of its sender and verdict
        (the caller logs it once).

        Args:
            sender: The command's frame_id (empty counts as '(unnamed)').
            verdict: Why it was refused, ``FUTURE`` or ``STALE``.

        Returns:
            True for the first refusal of this sender with this verdict.
        """
        by_verdict = self.counts.setdefault(sender or "(unnamed)", {})
        by_verdict[verdict] = by_verdict.get(verdict, 0) + 1
        return by_verdict[verdict] == 1

    def senders(self, verdict: str) -> dict[str, int]:
        """Sender -> its commands refused with ``verdict``.

        Args:
            verdict: ``FUTURE`` or ``STALE``.

        Returns:
            The senders with at least one such refusal and their counts, sorted by sender.
        """
        return {s: v[verdict] for s, v in sorted(self.counts.items()) if v.get(verdict)}

    def report(self) -> dict[str, Any]:
        """The report's keys: ``future_senders`` and ``stale_senders``, each
        'SENDER:COUNT ...' or 'none'.

        Returns:
            ``future_senders`` and ``stale_senders``, each as :func:`describe_senders`
            writes it.
        """
        return {f"{verdict}_senders": describe_senders(self.senders(verdict))
                for verdict in (FUTURE, STALE)}


def describe_senders(senders: dict[str, int]) -> str:
    """'SENDER:COUNT SENDER:COUNT' (a report value), 'none' for none.

    Args:
        senders: Sender -> count.

    Returns:
        The entries joined by spaces, or 'none' when empty.
    """
    return " ".join(f"{s}:{n}" for s, n in senders.items()) or "none"


def parse_senders(value: str) -> dict[str, int]:
    """The inverse of :func:`describe_senders` (an unreadable entry is left out).

    Args:
        value: A report value such as 'a:3 /ns/b:1' or 'none'.

    Returns:
        Sender -> count ('none' gives an empty dict).
    """
    out: dict[str, int] = {}
    for entry in value.split():
        sender, _, count = entry.rpartition(":")
        if sender and count.isdigit():
            out[sender] = int(count)
    return out
