"""Command arbitration: which commands on the command topic may reach the valve.

The admission rule, for one receiving node, from the controllers' confirmed lifecycle states
(docs/safety.md, "Managed controllers and command arbitration"). No rclpy here: the nodes wire
it to the topic (hydro_node_common.arbitration).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Final

ACTIVE: Final = "active"
INACTIVE: Final = "inactive"
LAST_ANSWERED_KEY: Final = "last_answered"

CONFIRMED_PREFIX: Final = "confirmed:"
"""hardware_id of a confirmation: the plant republishes each state it confirmed (by the
controller's lifecycle service) on the announcements' topic, hardware_id 'confirmed:<plant>',
so that a bag's analysis replays what the plant admitted, not what anyone claimed."""

ADMITTED: Final = "admitted"
FOREIGN: Final = "foreign"  # not an announced controller
NOT_ACTIVE: Final = "not_active"  # an announced controller that was not active for this sample


@dataclass(frozen=True)
class Announcement:
    """One controller's last announced (or confirmed) lifecycle state.

    Attributes:
        node: the fully qualified node name, e.g. '/hydro_controller'.
        state: the lifecycle state label: 'unconfigured', 'inactive', 'active', 'finalized'.
        last_answered: the last sample it commanded before this transition (-1: none, unknown).
    """

    node: str  # fully qualified node name, e.g. '/hydro_controller'
    state: str  # lifecycle state label: 'unconfigured', 'inactive', 'active', 'finalized'
    last_answered: int = -1  # the last sample it commanded before this transition


def announcement_values(values: Mapping[str, str]) -> int:
    """``last_answered`` of an announcement.

    Args:
        values: the announcement's key/values.

    Returns:
        The sample, or -1 when absent or not an integer.
    """
    try:
        return int(values.get(LAST_ANSWERED_KEY, -1))
    except ValueError:
        return -1


def is_confirmation(status: object) -> bool:
    """Whether an announcement is a plant's confirmation (hardware_id ``confirmed:<plant>``).

    Args:
        status: a DiagnosticStatus (or anything with ``hardware_id``).

    Returns:
        True for a confirmation.
    """
    return str(getattr(status, "hardware_id", "")).startswith(CONFIRMED_PREFIX)


class CommandArbiter:
    """The admission rule for one receiving node (docs/safety.md, "Arbitration").

    A command is admitted from a controller whose state is 'active', or, once it is 'inactive',
    for a sample up to its ``last_answered`` (a command still in flight at the transition); any
    other sender's is refused. Feed it confirmed states only (hydro_node_common.lifecycle_check),
    never a bare announcement.
    """

    def __init__(self) -> None:
        self.controllers: dict[str, Announcement] = {}
        self._seen: set[str] = set()  # announced controllers seen in the ROS graph

    def announce(self, announcement: Announcement) -> bool:
        """Record a controller's state.

        Args:
            announcement: its confirmed state.

        Returns:
            True when the set of active controllers changed.
        """
        before = self.active()
        self.controllers[announcement.node] = announcement
        return self.active() != before

    def active(self) -> tuple[str, ...]:
        """The controllers whose last state is 'active'.

        Returns:
            Their fully qualified names, sorted.
        """
        return tuple(sorted(n for n, a in self.controllers.items() if a.state == ACTIVE))

    def admit(self, sender: str, k: int) -> str:
        """Whether a command may reach the valve.

        Args:
            sender: the command's header.frame_id.
            k: the sample it answers.

        Returns:
            ADMITTED, FOREIGN (not a known controller) or NOT_ACTIVE.
        """
        known = self.controllers.get(sender)
        if known is None:
            return FOREIGN
        if known.state == ACTIVE or k <= known.last_answered:
            return ADMITTED
        return NOT_ACTIVE

    def forget_absent(self, present: Iterable[str]) -> tuple[str, ...]:
        """Drop the controllers that were in the ROS graph and have left it.

        A controller killed without a word stays known until then (until its participant's lease
        expires). One not seen in the graph yet is kept: node discovery may lag its announcement.

        Args:
            present: the fully qualified names of the nodes in the graph now.

        Returns:
            The names dropped, sorted.
        """
        alive = set(present)
        self._seen |= alive & set(self.controllers)
        gone = tuple(sorted(n for n in self.controllers if n in self._seen and n not in alive))
        for name in gone:
            del self.controllers[name]
            self._seen.discard(name)
        return gone

    def rogues(self, publishers: Iterable[str]) -> tuple[str, ...]:
        """The publishers of the command topic that are no known controller.

        Rclpy's message info carries no publisher id, so a sender that forges a controller's name in
        frame_id cannot be told apart by its commands; the graph still shows it.

        Args:
            publishers: the fully qualified node names publishing on the command topic.

        Returns:
            Those that are not known controllers, sorted.
        """
        return tuple(sorted({p for p in publishers if p not in self.controllers}))


Command = tuple[str, int, float]
"""(sender, k, u) of one recorded command."""


def replay(events: Iterable[Announcement | Command]
           ) -> tuple[dict[int, tuple[float, str]], dict[str, int]]:
    """The currents the plant applied, from a recording's announcements and commands in order.

    Per sample the first admitted command; a refused one is kept and admitted if its sender's
    announcement comes later, as the nodes do. A bag's analysis thus replays what the plant
    admitted, not what anyone claimed.

    Args:
        events: :class:`Announcement` and :data:`Command` (sender, k, u) items in recorded order.

    Returns:
        (k -> (u, sender), sender -> number of commands refused for good).
    """
    arbiter = CommandArbiter()
    applied: dict[int, tuple[float, str]] = {}
    kept: dict[str, list[tuple[int, float]]] = {}

    def offer(sender: str, k: int, u: float) -> bool:
        if arbiter.admit(sender, k) != ADMITTED:
            return False
        applied.setdefault(k, (u, sender))
        return True

    for event in events:
        if isinstance(event, Announcement):
            arbiter.announce(event)
            for sender, commands in list(kept.items()):
                left = [(k, u) for k, u in commands if not offer(sender, k, u)]
                kept[sender] = left
        elif not offer(*event):
            kept.setdefault(event[0], []).append((event[1], event[2]))
    return applied, {sender: len(c) for sender, c in kept.items() if c}


__all__ = ["ACTIVE", "ADMITTED", "CONFIRMED_PREFIX", "FOREIGN", "INACTIVE", "LAST_ANSWERED_KEY",
           "NOT_ACTIVE", "Announcement", "Command", "CommandArbiter", "announcement_values",
           "is_confirmation", "replay"]
