"""A node's side of the command arbitration (hydro_msgs_py.arbitration): which managed nodes
are controllers and in which lifecycle state, learnt from the ROS graph (docs/safety.md,
"Managed controllers and command arbitration"; the contract: docs/controllers.md)."""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Final

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from lifecycle_msgs.msg import TransitionEvent
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from hydro_msgs_py import topics
from hydro_msgs_py.arbitration import (
    ACTIVE,
    ADMITTED,
    FOREIGN,
    INACTIVE,
    LAST_ANSWERED_KEY,
    Announcement,
    CommandArbiter,
    announcement_values,
)
from hydro_node_common.counters import Counters
from hydro_node_common.diagnostics import status_values
from hydro_node_common.graph_names import endpoint_nodes
from hydro_node_common.lifecycle_check import LifecycleCheck

CONTROLLER_STATE_QOS: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=20,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Transient local: a node that starts after the controllers gets each one's last state (one
per controller writer; the depth covers many controllers announcing at once)."""

ARBITRATION_GRACE_S: Final = 1.0
"""How long a sender may command before its lifecycle state is confirmed without a warning."""

DISCOVERY_PERIOD_S: Final = 0.5
"""How often the command topic's publishers are looked up for controllers not yet known."""

REPROBE_S: Final = 20.0
"""How long after its last check a sender that is no confirmed controller is checked again (a
managed node whose services were discovered late is confirmed then)."""

FOLLOW_CHECKS: Final = 2
"""Checks of a controller once its transition_event subscription has matched (one per
DISCOVERY_PERIOD_S): a transition before the match, or before the controller's writer matched
back, is seen by them; it is checked each period until the match too."""

RECHECK_S: Final = 0.2
"""How long after a check contradicts a claim it is checked again (the contradiction is
logged only if that claim is still the controller's latest then)."""

GUIDE: Final = "docs/controllers.md"
"""Where the controller contract is written (named in the refusal of a non-managed sender)."""


class Arbitration:
    """A node's side of hydro_msgs_py.arbitration: which nodes are controllers, in which
    confirmed lifecycle state, and the commands refused meanwhile.

    A controller is found three ways, each only a reason to ask its ``get_state`` service
    (LifecycleCheck): it publishes on the command topic (looked up every DISCOVERY_PERIOD_S),
    a command names it in frame_id, or it announces itself on topics.CONTROLLER_STATE
    (optional). Once confirmed, its ``<node>/transition_event`` triggers a new check at each
    transition. A controller confirmed inactive after being active may still have commands
    in flight: those for samples up to its announced ``last_answered``, or where it announces
    nothing, up to ``horizon()`` (the newest sample the receiving node has seen) are admitted.

    Commands and confirmations travel apart, so a controller's first commands may arrive
    before it is confirmed: the newest ``keep`` refused commands of each sender are kept, and
    when a confirmation admits them ``on_admitted(k, u, received)`` gets each, in order, with
    the monotonic time it arrived ('readmitted_commands'). What stays refused is counted as
    'foreign_commands' (no confirmed controller) or 'inactive_commands' (one not active for
    that sample); a sender still refused ARBITRATION_GRACE_S after its first refused command
    is logged once, with what it lacks (one readmitted meanwhile, as a new controller's first
    commands at a switch, logs nothing). The plant and the observer keep one refused command
    per sender; the recorder a whole run's worth.
    """

    COUNTERS: Final = ("foreign_commands", "inactive_commands", "readmitted_commands",
                       "unconfirmed_announcements")

    def __init__(self, node: Node, counters: Counters,
                 on_admitted: Callable[[int, float, float], None],
                 on_change: Callable[[], None] | None = None, keep: int = 1,
                 topic: str | None = topics.CONTROLLER_STATE,
                 horizon: Callable[[], int] | None = None, own_discovery: bool = True) -> None:
        """``topic``: the announcements' topic to subscribe to; None: the node already takes
        them (the recorder records them) and hands each to :meth:`on_state`. ``horizon``: the
        newest sample this node has seen (the in-flight bound of a controller that announces
        nothing); None: -1. ``own_discovery``: call :meth:`discover` every DISCOVERY_PERIOD_S;
        False: the node does (the plant, which lists the command topic's publishers anyway)."""
        self._node = node
        self._horizon = horizon or (lambda: -1)
        self._events: dict[str, Any] = {}  # controller -> its transition_event subscription
        self._probed: dict[str, float] = {}  # node -> when last asked (it publishes/commands)
        self._unfollowed: dict[str, int] = {}  # controller -> FOLLOW_CHECKS still due
        self._doubted: dict[str, Announcement] = {}  # claims a check contradicted once
        self._recheck: dict[str, float] = {}  # node -> when to check its doubted claim again
        self._named_doubts: set[str] = set()  # controllers whose forged claim was logged
        self._keep = keep
        self._counters = counters
        self._on_admitted = on_admitted
        self._on_change = on_change
        self.arbiter = CommandArbiter()  # the confirmed states only (lifecycle_check)
        self.claims: dict[str, Announcement] = {}  # each controller's last announcement
        self.check = LifecycleCheck(node, self._checked)
        self.conflict: tuple[str, ...] = ()  # two or more confirmed active at once: a fault
        # sender -> its newest refused (k, u, counter, monotonic arrival time)
        self.refused: dict[str, deque[tuple[int, float, str, float]]] = {}
        self._warned: set[str] = set()
        self._first_refused: dict[str, float] = {}  # sender -> monotonic time, while refused
        if topic is not None:
            node.create_subscription(DiagnosticStatus, topic, self.on_state,
                                     CONTROLLER_STATE_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        node.create_timer(ARBITRATION_GRACE_S, self._warn_foreign, clock=steady)
        if own_discovery:
            node.create_timer(DISCOVERY_PERIOD_S, self.discover, clock=steady)

    def discover(self, publishers: Sequence[str] | None = None) -> None:
        """Ask the lifecycle state of each publisher of the command topic not known yet, and
        again of each controller whose claim a check contradicted (RECHECK_S ago).

        Args:
            publishers: the command topic's publishers (fully qualified node names) where the
                caller has just listed them; None: listed here.
        """
        now = time.monotonic()
        for name, due in list(self._recheck.items()):
            if now >= due:
                del self._recheck[name]
                self.check.request(name)
        for name, left in list(self._unfollowed.items()):
            self.check.request(name)
            if self._events[name].get_publisher_count() > 0:
                if left > 1:
                    self._unfollowed[name] = left - 1
                else:
                    del self._unfollowed[name]
        if publishers is None:
            publishers = endpoint_nodes(self._node.get_publishers_info_by_topic(topics.COMMAND))
        for name in publishers:
            self.probe(name)

    def probe(self, name: str) -> None:
        """Check ``name``'s lifecycle state, unless it is a known controller, being checked
        or checked less than REPROBE_S ago."""
        if not name or name in self.arbiter.controllers:
            return
        now = time.monotonic()
        asked = self._probed.get(name)
        if asked is not None and (now - asked < REPROBE_S or self.check.checking(name)):
            return
        self._probed[name] = now
        self.check.request(name)

    def forget(self, name: str) -> None:
        """``name`` left the ROS graph: no longer a controller, checked or watched."""
        self.check.forget(name)
        self._probed.pop(name, None)
        self._unfollowed.pop(name, None)
        sub = self._events.pop(name, None)
        if sub is not None:
            self._node.destroy_subscription(sub)

    def refusal(self, sender: str) -> str:
        """Why the commands of ``sender`` are refused, in one line that points to the guide."""
        known = self.arbiter.controllers.get(sender)
        if known is not None:
            return f"{sender} is {known.state}, not active"
        present = {f"{ns.rstrip('/')}/{n}" for n, ns in
                   self._node.get_node_names_and_namespaces()}
        if sender not in present:
            return (f"no node named {sender} is in the ROS graph (a forged frame_id?); a "
                    f"command names its controller in frame_id: see {GUIDE}")
        if sender in self.check.not_lifecycle:
            return (f"{sender} is not a managed node (it offers no {sender}/get_state, "
                    f"lifecycle_msgs/srv/GetState); a controller must be a ROS 2 lifecycle "
                    f"node: see {GUIDE}")
        return f"the lifecycle state of {sender} is not confirmed yet"

    def foreign_senders(self) -> tuple[str, ...]:
        """Senders of refused commands that are still no confirmed controllers."""
        return tuple(sorted(s for s in self.refused if s not in self.arbiter.controllers))

    def no_controller(self) -> str:
        """One line on why no controller is active: each known one's state, each refused
        sender and what it lacks."""
        parts = [f"{n} is {a.state}" for n, a in sorted(self.arbiter.controllers.items())]
        parts += [f"{s} is refused: {self.refusal(s)}" for s in self.foreign_senders()]
        return "; ".join(parts) or f"no node publishes on {topics.COMMAND}"

    def _warn_foreign(self) -> None:
        """Warn once of each sender still refused ARBITRATION_GRACE_S after its first refused
        command: a controller's first commands, ahead of the confirmation of its start or of
        its activation at a switch (readmitted meanwhile), log nothing."""
        now = time.monotonic()
        for sender in sorted(self.refused):
            if sender not in self._warned \
                    and now - self._first_refused[sender] >= ARBITRATION_GRACE_S:
                self._warned.add(sender)
                k, _, counter, _ = self.refused[sender][-1]
                self._node.get_logger().warning(
                    f"refusing the commands of {sender!r}: {self.refusal(sender)}; counted "
                    f"as '{counter}' (the last for sample {k})")

    def unconfirmed(self) -> tuple[str, ...]:
        """Announced controllers whose announcement the ROS graph does not confirm (yet): no
        lifecycle node of that name, or one in another state than it claims."""
        return tuple(sorted(n for n, c in self.claims.items()
                            if n not in self.arbiter.controllers
                            or self.arbiter.controllers[n].state != c.state))

    def on_state(self, msg: DiagnosticStatus) -> None:
        """One controller's announcement: a claim, checked against its lifecycle state."""
        values = status_values(msg)
        claim = Announcement(str(msg.name), str(msg.message), announcement_values(values))
        self.claims[claim.node] = claim
        known = self.arbiter.controllers.get(claim.node)
        if known is None or known.state != claim.state:
            self.check.request(claim.node)

    def _checked(self, node: str, state: str) -> None:
        """The lifecycle state of ``node``, from its get_state service."""
        claim = self.claims.get(node)
        known = self.arbiter.controllers.get(node)
        if claim is not None and claim.state != state:
            # a controller's own claim may be a moment behind its state (its 'inactive' of
            # configure, checked once it is active): counted at once, but named only when the
            # same claim is still contradicted at a second check, RECHECK_S later
            if self._doubted.get(node) is claim:
                del self._doubted[node]
                if node not in self._named_doubts:
                    self._named_doubts.add(node)
                    self._node.get_logger().warning(
                        f"{node} was announced '{claim.state}' on {topics.CONTROLLER_STATE}, "
                        f"but its lifecycle state is '{state}': a forged announcement? The "
                        "lifecycle state counts (counted as 'unconfirmed_announcements')")
            else:
                self._counters.add("unconfirmed_announcements")
                self._doubted[node] = claim
                self._recheck[node] = time.monotonic() + RECHECK_S
        else:
            self._doubted.pop(node, None)
        if known is not None and known.state == state:
            self._update_conflict()
            return
        if claim is not None and claim.state == state:
            last = claim.last_answered
        elif known is not None and known.state == ACTIVE and state == INACTIVE:
            last = self._horizon()  # announces nothing: what it may have answered while active
        else:
            last = -1
        self._watch(node)
        self._confirmed(Announcement(node, state, last))

    def _watch(self, controller: str) -> None:
        """Check ``controller`` again at each of its lifecycle transitions (and FOLLOW_CHECKS
        times once their subscription has matched: :meth:`discover`)."""
        if controller not in self._events:
            self._unfollowed[controller] = FOLLOW_CHECKS
            def changed(_event: TransitionEvent) -> None:
                self.check.request(controller)

            self._events[controller] = self._node.create_subscription(
                TransitionEvent, f"{controller}/transition_event", changed, 10)

    def _update_conflict(self) -> None:
        active = self.arbiter.active()
        settled = not any(self.check.checking(n) for n in active)
        conflict = active if len(active) > 1 and settled else ()
        if conflict == self.conflict or (len(active) > 1 and not settled):
            return
        self.conflict = conflict
        if conflict:
            self._node.get_logger().error(
                f"two controllers are active at once: {', '.join(conflict)}; neither is "
                "followed (the plant applies its fail-safe current)")
        if self._on_change is not None:
            self._on_change()

    def _confirmed(self, announcement: Announcement) -> None:
        """A confirmed lifecycle state: admission from now on, and the refused re-examined."""
        if self.arbiter.announce(announcement):
            active = self.arbiter.active()
            self._node.get_logger().info(
                f"{announcement.node} is {announcement.state} (its lifecycle state); active "
                f"controllers: {', '.join(active) or 'none'}")
            if announcement.state == ACTIVE:  # the others' states may be old: ask again (a
                for other in active:  # killed one never answers, and is no conflict)
                    if other != announcement.node:
                        self.check.request(other)
        self._update_conflict()
        for sender, kept in list(self.refused.items()):
            admitted = [c for c in kept if self.arbiter.admit(sender, c[0]) == ADMITTED]
            if not admitted:
                continue
            del self.refused[sender]
            self._first_refused.pop(sender, None)
            counts = self._counters.counts
            for k, u, counter, received in admitted:
                counts[counter] -= 1  # not refused after all
                self._counters.add("readmitted_commands")
                self._on_admitted(k, u, received)
        if self._on_change is not None:
            self._on_change()

    def admit(self, sender: str, k: int, u: float) -> bool:
        """Whether the command of ``sender`` for sample ``k`` may be used now."""
        verdict = self.arbiter.admit(sender, k)
        if verdict == ADMITTED:
            return True
        if verdict == FOREIGN:
            self.probe(sender)
        new_sender = sender not in self.refused
        if new_sender:
            self._first_refused[sender] = time.monotonic()
        counter = "foreign_commands" if verdict == FOREIGN else "inactive_commands"
        self.refused.setdefault(sender, deque(maxlen=self._keep)).append(
            (k, u, counter, time.monotonic()))
        self._counters.add(counter)  # warned about after the grace (_warn_foreign)
        if new_sender and self._on_change is not None:
            self._on_change()
        return False


def state_announcement(node: Node, state: str, last_answered: int) -> DiagnosticStatus:
    """A managed controller's announcement of its lifecycle state (hydro_msgs_py.arbitration)."""
    return DiagnosticStatus(
        level=DiagnosticStatus.OK, name=node.get_fully_qualified_name(), message=state,
        hardware_id=topics.VALVE_FRAME,
        values=[KeyValue(key=LAST_ANSWERED_KEY, value=str(last_answered))])
