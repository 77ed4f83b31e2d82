"""Which lifecycle transitions of the controllers the rig asked for: a controller that leaves
'active' with no request of the rig's tools on topics.CONTROLLER_REQUESTS around it was changed
from outside the rig (docs/safety.md, "Lifecycle calls from outside the rig"). Pure.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

REQUEST_WINDOW_S: Final = 10.0
"""A request counts for a transition confirmed at most this long after it [s of wall time]."""
GRACE_S: Final = 1.0
"""How long after a transition its request may still arrive (another topic) [s]."""


@dataclass(frozen=True)
class Transition:
    """A controller that left 'active': which, for which state, at which sample."""

    node: str
    state: str
    sample: int

    def describe(self) -> str:
        """One line for a log.

        Returns:
            'NODE -> STATE at sample K'.
        """
        return f"{self.node} -> {self.state} at sample {self.sample}"


@dataclass
class TransitionAudit:
    """The requests the rig's tools made, and the transitions out of 'active' not requested."""

    requests: dict[str, float] = field(default_factory=dict)  # node -> wall time, newest
    pending: list[tuple[Transition, float]] = field(default_factory=list)
    foreign: list[Transition] = field(default_factory=list)

    def requested(self, node: str, now: float) -> None:
        """A rig tool asked ``node`` for a transition at wall time ``now``.

        Args:
            node: The fully qualified name of the controller asked.
            now: The wall time of the request [s].
        """
        self.requests[node] = now

    def left_active(self, transition: Transition, now: float) -> None:
        """``transition`` was confirmed at ``now``; judged by :meth:`settle`.

        Args:
            transition: The controller, the state it went to and the sample.
            now: The wall time the transition was confirmed [s].
        """
        self.pending.append((transition, now))

    def settle(self, now: float) -> list[Transition]:
        """The pending transitions found foreign at ``now`` (no request within the window
        before them, none in the grace after); those requested are dropped.

        Args:
            now: The wall time [s].

        Returns:
            The transitions newly found foreign, in the order they were confirmed (also
            added to ``foreign``); those still within the grace stay pending.
        """
        found, left = [], []
        for transition, at in self.pending:
            asked = self.requests.get(transition.node)
            if asked is not None and at - REQUEST_WINDOW_S <= asked <= at + GRACE_S:
                continue
            if now - at < GRACE_S:
                left.append((transition, at))
            else:
                found.append(transition)
        self.pending = left
        self.foreign += found
        return found


__all__ = ["GRACE_S", "REQUEST_WINDOW_S", "Transition", "TransitionAudit"]
