"""The start-up gate: a node's first messages held until its subscribers are matched."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Final

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.publisher import Publisher

GATE_POLL_S: Final = 0.002


class MatchGate:
    """Holds a node's outgoing messages until each publisher has matched enough subscriptions.

    In lockstep a message published before its subscriber is matched is lost (VOLATILE), and
    the loop would wait for its answer for ever. So a node queues what it publishes until
    every publisher has ``publisher.get_subscription_count() >= n`` (the counts the graph
    runner passes as ``expected_subscribers.*``), then sends the queue in order. Checked on a
    steady-clock timer (never a sleep) and on every publish; the timer goes once open.
    """

    def __init__(
        self,
        node: Node,
        requirements: Sequence[tuple[Publisher, int]],
        on_open: Callable[[], None] | None = None,
    ) -> None:
        self._node = node
        self._requirements = [(p, n) for p, n in requirements if n > 0]
        self._pending: list[tuple[Publisher, Any]] = []
        self._on_open = on_open
        self.open = False
        self._timer = node.create_timer(
            GATE_POLL_S, self.poll, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def missing(self) -> list[str]:
        """'topic (matched/expected)' for each publisher still short of subscriptions."""
        return [
            f"{p.topic_name} ({p.get_subscription_count()}/{n})"
            for p, n in self._requirements
            if p.get_subscription_count() < n
        ]

    def poll(self) -> bool:
        if self.open:
            return True
        if any(p.get_subscription_count() < n for p, n in self._requirements):
            return False
        self.open = True
        self._node.destroy_timer(self._timer)
        pending, self._pending = self._pending, []
        for pub, msg in pending:
            pub.publish(msg)
        if self._on_open is not None:
            self._on_open()
        return True

    def publish(self, pub: Publisher, msg: Any) -> None:
        if self.open or self.poll():
            pub.publish(msg)
        else:
            self._pending.append((pub, msg))
