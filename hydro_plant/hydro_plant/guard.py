"""Who may drive the plant's valve, and the plant's status that follows: rogue publishers, two
actives, an impersonation, and the intake of the command topic through the arbitration
(docs/safety.md, "Managed controllers and command arbitration").
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Hashable, Sequence
from typing import Any, TypeVar

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from sensor_msgs.msg import JointState

from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.arbitration import CONFIRMED_PREFIX, LAST_ANSWERED_KEY
from hydro_node_common import (
    ARBITRATION_GRACE_S,
    CONTROLLER_STATE_QOS,
    Arbitration,
    Counters,
    Diagnostics,
    endpoint_nodes,
)
from hydro_plant.audit import TransitionAudit
from hydro_plant.stamp_window import FUTURE, IN_WINDOW, OutsideWindow, StampWindow

REPEAT_WINDOW = 64  # the samples per sender a repeated command is looked for in
ARBITRATION_PERIOD_S = 0.5  # how often the publishers of the command topic are counted
T = TypeVar("T", bound=Hashable)


def _overdue(found: Sequence[T], since: dict[T, float], logged: set[T], now: float) -> list[T]:
    """Of ``found``, those seen (``since``, updated in place) for ARBITRATION_GRACE_S and not
    yet ``logged``; they count as logged from now on."""
    first = {f: since.get(f, now) for f in found}
    since.clear()
    since.update(first)
    overdue = [f for f in found if f not in logged and now - since[f] >= ARBITRATION_GRACE_S]
    logged.update(overdue)
    return overdue


class CommandGuard:
    """The plant's guard over who commands it.

    It watches the ROS graph for publishers that are no confirmed controller (rogues on the
    command topic, intruders on the plant's own topics and the announcements), two controllers
    active at once and an impersonated controller (a second command for one sample under its
    name); it republishes the confirmations for the record and sets the WARN/ERROR level with
    its reasons.
    """

    def __init__(self, node: Node, counters: Counters, arbitration: Arbitration,
                 diagnostics: Diagnostics, finished: Future, owned: Sequence[Any],
                 watchdog_tripped: Callable[[], bool],
                 audit: TransitionAudit | None = None) -> None:
        self.node, self.counters, self.arbitration = node, counters, arbitration
        self.diagnostics, self.finished, self.owned = diagnostics, finished, owned
        self.watchdog_tripped = watchdog_tripped
        self.audit = audit or TransitionAudit()
        self.command_publishers = 0
        self._command_names: tuple[str, ...] = ()  # the command topic's publishers last counted
        self.rogue_publishers: tuple[str, ...] = ()  # those of no confirmed controller
        self._rogue_since: dict[str, float] = {}  # rogue -> when first seen (monotonic)
        self._rogues_logged: set[str] = set()
        self.intruders: tuple[tuple[str, str], ...] = ()  # (topic, node) not the rig's own
        self._intruder_since: dict[tuple[str, str], float] = {}
        self._intruders_logged: set[tuple[str, str]] = set()
        self.conflict_seen: tuple[str, ...] = ()  # controllers that were active together
        self.conflict_at = -1  # the first sample integrated under the fail-safe for it
        # sender -> the samples it commanded last (in order, and as a set)
        self._commanded: dict[str, tuple[deque[int], set[int]]] = {}
        self.impersonated: tuple[str, ...] = ()  # senders with a repeated command
        # what it confirmed, republished for the record (hydro_msgs_py.arbitration)
        self.pub_confirmed = node.create_publisher(DiagnosticStatus, topics.CONTROLLER_STATE,
                                                   CONTROLLER_STATE_QOS)
        self._confirmed_sent: dict[str, tuple[str, int]] = {}
        self._timer = node.create_timer(ARBITRATION_PERIOD_S, self.check,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def follows_none(self) -> bool:
        """Two controllers are active at once, or one was impersonated: the plant applies the
        fail-safe current, not held as the last command."""
        return bool(self.arbitration.conflict or self.impersonated)

    @property
    def fault(self) -> bool:
        """Two controllers were active at once, or one was impersonated: ERROR for the run."""
        return bool(self.conflict_seen or self.impersonated)

    def report(self) -> dict[str, Any]:
        """The guard's keys of the plant's /diagnostics status."""
        return {"active_controllers": " ".join(self.arbitration.arbiter.active()) or "none",
                "unconfirmed_controllers": " ".join(self.arbitration.unconfirmed()) or "none",
                "intruders": " ".join(f"{t}:{n}" for t, n in self.intruders) or "none",
                "conflict": " ".join(self.conflict_seen) or "none",
                "conflict_at": self.conflict_at,
                "impersonated": " ".join(self.impersonated) or "none",
                "foreign_transition_samples": " ".join(
                    f"{t.node}:{t.state}:{t.sample}" for t in self.audit.foreign) or "none"}

    def conflict_sample(self, k: int) -> None:
        """Sample k goes under the fail-safe current (follows_none)."""
        self.counters.add("conflict_samples")
        if self.conflict_at < 0:
            self.conflict_at = k

    def commanded(self, sender: str, k: int) -> None:
        """An admitted command of ``sender`` for sample ``k``. A controller commands each
        sample once: one for a sample its sender already commanded (among its last
        REPEAT_WINDOW) is someone publishing under its name (rclpy 7.1 cannot tell who):
        counted, the name reported as 'impersonated', and from then on the plant follows no
        command (the fail-safe current, ERROR), as for two actives."""
        order, seen = self._commanded.setdefault(sender, (deque(maxlen=REPEAT_WINDOW), set()))
        if k not in seen:
            if len(order) == REPEAT_WINDOW:
                seen.discard(order[0])
            order.append(k)
            seen.add(k)
            return
        self.counters.add("repeated_commands", warn=f"a second command for sample {k} from "
                          f"{sender}: another node publishes under its name?", error=True)
        if sender not in self.impersonated:  # from now on the plant follows no command
            self.impersonated = tuple(sorted({*self.impersonated, sender}))
            self.update_level()
            self.diagnostics.publish()

    def reasons(self) -> list[str]:
        """What makes the plant's status WARN (or ERROR): the watchdog tripped, a publisher of
        the command topic that is no announced controller, commands refused from unannounced
        senders, two actives, an impersonation."""
        reasons = []
        if self.conflict_seen:
            reasons.append("two controllers were active at once: "
                           + ", ".join(self.conflict_seen) + "; neither was followed "
                           "(fail-safe current" + (", now" if self.arbitration.conflict else "")
                           + ")")
        if self.audit.foreign:
            reasons.append("lifecycle changes from outside the rig: "
                           + ", ".join(t.describe() for t in self.audit.foreign))
        if self.watchdog_tripped():
            reasons.append("command watchdog tripped: applying the fail-safe current")
        if self.rogue_publishers:
            reasons.append(f"publishers on {topics.COMMAND} that are no confirmed controllers: "
                           + ", ".join(self.rogue_publishers))
        foreign = self.arbitration.foreign_senders()
        if foreign:
            reasons.append("refused commands from " + ", ".join(map(repr, foreign)))
        unconfirmed = self.arbitration.unconfirmed()
        if unconfirmed:
            reasons.append("announcements the lifecycle states do not confirm: "
                           + ", ".join(unconfirmed))
        for topic, name in self.intruders:
            reasons.append(f"{name} publishes on {topic}")
        if self.impersonated:
            reasons.append("commands repeated under the name of " + ", ".join(self.impersonated)
                           + " (another node publishes under it?); no command is followed "
                           "(fail-safe current)")
        return reasons

    def _publish_confirmations(self) -> None:
        """Each controller state newly confirmed, on the announcements' topic as a
        confirmation (arbitration.CONFIRMED_PREFIX): what a bag's analysis replays."""
        for name, a in sorted(self.arbitration.arbiter.controllers.items()):
            if self._confirmed_sent.get(name) != (a.state, a.last_answered):
                self._confirmed_sent[name] = (a.state, a.last_answered)
                self.pub_confirmed.publish(DiagnosticStatus(
                    name=name, message=a.state, hardware_id=CONFIRMED_PREFIX
                    + self.node.get_fully_qualified_name(),
                    values=[KeyValue(key=LAST_ANSWERED_KEY, value=str(a.last_answered))]))

    def _set_level(self, reasons: list[str], message: str) -> None:
        self.diagnostics.level = DiagnosticStatus.ERROR if self.fault else (
            DiagnosticStatus.WARN if reasons else DiagnosticStatus.OK)
        self.diagnostics.message = message

    def update_level(self) -> None:
        """WARN with the reasons as the message, else OK; ERROR once two controllers were
        active at once; an ERROR (divergence) or a finished run stays. The rogues are those
        of the publishers last counted that no confirmation admits now (the arbitration calls
        this on each confirmation: a controller confirmed after the last count is no rogue,
        in a report published before the next count, such as a divergence's final one)."""
        self.rogue_publishers = self.arbitration.arbiter.rogues(self._command_names)
        self._publish_confirmations()
        conflict = self.arbitration.conflict
        if conflict and not set(conflict) <= set(self.conflict_seen):
            self.conflict_seen = tuple(sorted({*self.conflict_seen, *conflict}))
            self.counters.add("conflicts", warn="two controllers active at once: "
                              f"{', '.join(conflict)}; the plant applies the fail-safe current "
                              "and follows neither", error=True)
        if self.finished.done() or (self.diagnostics.level == DiagnosticStatus.ERROR
                                    and not self.fault):
            return
        reasons = self.reasons()
        self._set_level(reasons, "; ".join(reasons) or "running")
        if conflict:
            self.diagnostics.publish()

    def finish(self, summary: str) -> None:
        """The final level and message (``summary`` and the reasons); every rogue named."""
        self.check()
        reasons = self.reasons()
        self._set_level(reasons, "; ".join([summary, *reasons]))

    def check(self) -> int:
        """Count the publishers of the command topic (the arbitration timer); one whose node is
        not an announced controller is reported on /diagnostics (WARN), and logged once it has
        been one for ARBITRATION_GRACE_S (a controller's publisher is seen a moment before its
        announcement at start). Its commands never reach the valve (hydro_msgs_py.arbitration)."""
        node = self.node
        present = [f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()]
        for name in self.arbitration.arbiter.forget_absent(present):
            self.arbitration.forget(name)
            node.get_logger().warning(f"controller {name} left the ROS graph without a word "
                                      "(killed?); it is no longer admitted")
        infos = node.get_publishers_info_by_topic(topics.COMMAND)
        names = endpoint_nodes(infos)
        self.arbitration.discover(names)
        rogues = self.arbitration.arbiter.rogues(names)
        self._rogues_logged &= set(rogues)
        overdue = _overdue(rogues, self._rogue_since, self._rogues_logged, time.monotonic())
        for rogue in overdue:
            node.get_logger().warning(
                f"{rogue} publishes on {topics.COMMAND} and is no confirmed controller: "
                f"{self.arbitration.refusal(rogue)}; its commands are refused")
        self._command_names = tuple(names)
        if len(infos) != self.command_publishers or rogues != self.rogue_publishers:
            self.command_publishers = len(infos)
            self.update_level()
        self._check_intruders()
        return len(infos)

    def _check_intruders(self) -> None:
        """Other publishers of the plant's own topics, and publishers of the controllers'
        announcements that are no confirmed controller: named on /diagnostics (WARN)."""
        me = self.node.get_fully_qualified_name()
        confirmed = set(self.arbitration.arbiter.controllers)
        found: list[tuple[str, str]] = []
        owned = [p.topic_name for p in self.owned if p is not None]
        for topic in [*owned, topics.CONTROLLER_STATE]:
            allowed = {me} if topic in owned else {me, *confirmed}
            found += [(topic, name) for name in
                      endpoint_nodes(self.node.get_publishers_info_by_topic(topic))
                      if name not in allowed]
        intruders = tuple(sorted(set(found)))
        # logged once seen for ARBITRATION_GRACE_S: a controller's announcement is confirmed a
        # moment after its first one (no false alarm at start)
        for topic, name in _overdue(intruders, self._intruder_since, self._intruders_logged,
                                    time.monotonic()):
            self.node.get_logger().warning(f"{name} publishes on {topic}: not the rig's own "
                                           "publisher (a rogue?)")
        if intruders != self.intruders:
            self.intruders = intruders
            self.update_level()


class CommandIntake:
    """The command topic's messages to the plant: read (the CDR fast path, anything unusual
    through the contract's reader), kept to the stamp window (hydro_plant.stamp_window),
    admitted by the arbitration, each admitted one told to the guard; ``deliver(k, u, fresh)``
    gets the admitted commands in the window. A command for a sample not yet published goes
    no further, whoever sent it; one far behind is told to the guard (a repeat is still an
    impersonation) but not delivered; both are counted under their sender. A non-finite
    command is counted and delivered as the held command ``held()``, not fresh (it does not
    feed the watchdog). ``published()``: the sample the plant published last (-1: none)."""

    def __init__(self, te_ns: int, counters: Counters, arbitration: Arbitration,
                 guard: CommandGuard, held: Callable[[], float],
                 deliver: Callable[[int, float, bool], None],
                 window: StampWindow | None = None,
                 published: Callable[[], int] = lambda: -1) -> None:
        self.te_ns, self.counters, self.arbitration = te_ns, counters, arbitration
        self.guard, self.held, self.deliver = guard, held, deliver
        self.window, self.published = window, published
        self.outside = OutsideWindow()
        self.last_sender = ""  # the sender of the last command delivered fresh

    def _verdict(self, k: int) -> str:
        return IN_WINDOW if self.window is None else self.window.classify(k, self.published())

    def _refuse(self, sender: str, k: int, verdict: str) -> None:
        """Count a command outside the window ('future_commands', 'stale_commands')."""
        published = self.published()
        if verdict == FUTURE:
            self.counters.add("future_commands", warn=f"refused a command of {sender!r} for "
                              f"sample {k}, which the plant has not measured (it published "
                              f"{published} last): a forged stamp?", error=True)
        else:
            behind = 0 if self.window is None else self.window.behind
            self.counters.add("stale_commands", warn=f"ignoring a command of {sender!r} for "
                              f"sample {k}, more than {behind} samples behind sample "
                              f"{published}")
        self.outside.refuse(sender, verdict)

    def _take(self, sender: str, k: int, u: float, fresh: bool) -> None:
        """An admissible command: through the window, the arbitration and the guard."""
        verdict = self._verdict(k)
        if verdict == FUTURE:
            self._refuse(sender, k, verdict)
            return
        if not self.arbitration.admit(sender, k, u if fresh else self.held()):
            return
        self.guard.commanded(sender, k)
        if verdict != IN_WINDOW:
            self._refuse(sender, k, verdict)
            return
        if not fresh:
            self.counters.add("rejected_commands",
                              warn=f"rejected a non-finite command for sample {k}; "
                              "holding the last good command", error=True)
        else:
            self.last_sender = sender
        self.deliver(k, u if fresh else self.held(), fresh)

    def on_cdr(self, data: bytes) -> None:
        if self.guard.finished.done():
            return
        got = cdr.read_command(data, self.te_ns)
        if got is None:
            self.on_message(deserialize_message(data, JointState))
        else:
            self._take(*got, True)

    def on_message(self, msg: JointState) -> None:
        if self.guard.finished.done():
            return
        try:
            k, u = convert.read_command_or_nonfinite(msg, self.te_ns)
        except convert.MessageError as exc:
            self.counters.add("bad_messages", warn=f"ignoring a bad command: {exc}")
            return
        self._take(msg.header.frame_id, k, u, math.isfinite(u))

    def report(self) -> dict[str, Any]:
        """The intake's keys of the plant's /diagnostics status: who sent commands outside
        the stamp window (stamp_window.OutsideWindow.report)."""
        return self.outside.report()
