"""A node's named event counts (what /diagnostics reports), each logged once."""

from __future__ import annotations

from collections.abc import Iterable

from rclpy.node import Node


class Counters:
    """Named event counts of a node, each logged the first time it happens (never per sample)."""

    def __init__(self, node: Node, names: Iterable[str]) -> None:
        self._node = node
        self.counts: dict[str, int] = dict.fromkeys(names, 0)

    def add(self, name: str, n: int = 1, *, warn: str | None = None, error: bool = False) -> None:
        """Count ``n`` events; on the first one log ``warn`` (as an error if ``error``)."""
        if n <= 0:
            return
        first = self.counts.get(name, 0) == 0
        self.counts[name] = self.counts.get(name, 0) + n
        if first and warn:
            logger = self._node.get_logger()
            text = f"{warn} (counted as '{name}'; logged once)"
            # one call site per severity: rclpy refuses a severity change at one call site
            if error:
                logger.error(text)
            else:
                logger.warning(text)
