"""The composed plant's intake of the command topic: the graph's command arbitration in a rig
that needs no command (:class:`CommandIntake`), so that a foreign publisher does not go
unnoticed; docs/safety.md, "Managed controllers and command arbitration".
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, Final

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.arbitration import FOREIGN, NOT_ACTIVE, Announcement, CommandArbiter
from hydro_msgs_py.qos import REALTIME, qos_for
from hydro_node_common import Counters, endpoint_nodes
from hydro_plant.stamp_window import FUTURE, OutsideWindow, StampWindow

if TYPE_CHECKING:
    from hydro_bringup.composed.node_faces import ControllerFace, Face

CHECK_PERIOD_S: Final = 0.5  # the graph plant's ARBITRATION_PERIOD_S
POLL_S: Final = 0.05
DEPTH: Final = 10_000
"""Messages the subscription keeps between two polls: 200 kHz of them (the echoes: 1 kHz)."""
COUNTERS: Final = ("foreign_commands", "inactive_commands", "repeated_commands", "bad_messages",
                   "future_commands")


class CommandIntake:
    """The plant face's subscription to the command topic, judged by the graph plant's rule.

    An echo (byte for byte one of the last ECHOES a controller face sent, node_faces.Sent) is
    only counted (``echoes``); anything else is refused by CommandArbiter, told the faces'
    lifecycle states (no confirmation needed in-process), and counted under the graph plant's
    names: ``foreign_commands`` (a sender that is no controller of the rig), ``inactive_commands``,
    ``repeated_commands`` under the active one's name (``impersonated``: its law commanded that
    sample itself), ``bad_messages``. A command for a sample the loop has not reached (the
    stamp window) is ``future_commands``, its sender named, not arbitrated; before the loop's
    first sample no window applies. Every publisher whose node is none of the rig's
    controllers is a rogue (``rogue_publishers``, looked for every CHECK_PERIOD_S and at the
    end). Every message but an echo goes to ``record``.

    No executor serves the subscription: :meth:`poll` takes what waited every POLL_S (up to
    DEPTH messages), since the echoes, served one by one in the ROS thread, would hold the
    interpreter while the loop's thread needs it.
    """

    def __init__(self, plant: Face, controllers: Mapping[str, ControllerFace], te_ns: int,
                 timing: str, record: Callable[[bytes], None] | None = None,
                 published: Callable[[], int | None] = lambda: None) -> None:
        """``controllers``: the rig's controller faces by fully qualified name; ``record``:
        gets each message not an echo (its CDR bytes: the bag); ``published``: the latest
        sample the loop has run (None before its first: no stamp window yet)."""
        self.plant, self.controllers, self.te_ns = plant, controllers, te_ns
        self._record = record
        self.window = StampWindow(te_ns * 1e-9, timing == REALTIME)
        self.published = published
        self.outside = OutsideWindow()
        self.counters = Counters(plant, COUNTERS)
        self.arbiter = CommandArbiter()
        self.foreign: dict[str, int] = {}  # sender -> its commands refused as foreign
        self.echoes = 0
        self.impersonated: tuple[str, ...] = ()
        self.command_publishers = 0
        self.rogue_publishers: tuple[str, ...] = ()
        self._logged: set[str] = set()  # rogues logged
        qos = qos_for(topics.COMMAND, timing)  # matches the publishers the graph's plant would
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH,
                         reliability=qos.reliability, durability=qos.durability,
                         liveliness=qos.liveliness)
        with plant.handle:
            self._subscription: Any = _rclpy.Subscription(
                plant.handle, JointState, topics.relative(topics.COMMAND),
                qos.get_c_qos_profile())
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        plant.create_timer(POLL_S, self.poll, clock=steady)
        plant.create_timer(CHECK_PERIOD_S, self.check, clock=steady)

    def poll(self) -> None:
        """The messages that waited, in order."""
        subscription = self._subscription
        if subscription is None:
            return
        with subscription:
            while (taken := subscription.take_message(JointState, True)) is not None:
                self.on_cdr(taken[0])

    def close(self) -> None:
        """The subscription down (before its node)."""
        if self._subscription is not None:
            self._subscription.destroy_when_not_in_use()
            self._subscription = None

    def on_cdr(self, data: bytes) -> None:
        """One message of the command topic: an echo, or refused and counted."""
        if any(data in face.sent for face in self.controllers.values()):
            self.echoes += 1
            return
        if self._record is not None:
            self._record(data)
        got = cdr.read_command(data, self.te_ns)
        if got is None:
            got = self._read(deserialize_message(data, JointState))
        if got is not None and self._in_window(got[0], got[1]):
            self._refuse(got[0], got[1])

    def _in_window(self, sender: str, k: int) -> bool:
        """Whether a command for sample ``k`` may be arbitrated: not one for a sample the loop
        has not reached (counted, its sender named)."""
        published = self.published()
        if published is None or self.window.classify(k, published) != FUTURE:
            return True
        self.counters.add("future_commands", warn=f"refused a command of {sender!r} for sample "
                          f"{k}, which the loop has not reached (sample {published}): a forged "
                          "stamp?")
        if self.outside.refuse(sender, FUTURE):
            self.update_level()
        return False

    def _read(self, msg: JointState) -> tuple[str, int, float] | None:
        """(sender, k, u) through the contract's reader; a non-finite command has its sample,
        as the graph's plant arbitrates it; None: no command (counted as a bad message)."""
        try:
            k, u = convert.read_command_or_nonfinite(msg, self.te_ns)
        except convert.MessageError as exc:
            self.counters.add("bad_messages", warn=f"ignoring a bad command: {exc}")
            return None
        return msg.header.frame_id, k, u

    def _refuse(self, sender: str, k: int) -> None:
        face = self.controllers.get(sender)
        if face is not None:  # its state now, as the graph's plant has it confirmed
            self.arbiter.announce(Announcement(sender, face.lifecycle_state, face.answered))
        verdict = self.arbiter.admit(sender, k)
        if verdict == FOREIGN:
            self.counters.add("foreign_commands")
            self.foreign[sender] = self.foreign.get(sender, 0) + 1
            if self.foreign[sender] == 1:
                self.plant.get_logger().warning(
                    f"refusing the commands of {sender!r}: not a controller of the composed rig "
                    "(a rogue publisher?); counted as 'foreign_commands'")
                self.update_level()
        elif verdict == NOT_ACTIVE:
            self.counters.add("inactive_commands", warn=f"refused a command for sample {k} "
                              f"from {sender}, which is not the active controller")
        else:
            self.counters.add("repeated_commands", warn=f"a second command for sample {k} from "
                              f"{sender}, whose law the loop runs: another node publishes under "
                              "its name? The loop keeps its own command")
            if sender not in self.impersonated:
                self.impersonated = tuple(sorted({*self.impersonated, sender}))
                self.update_level()

    def check(self) -> None:
        """Count the publishers of the command topic; those of no rig controller are rogues
        (logged once each)."""
        infos = self.plant.get_publishers_info_by_topic(topics.COMMAND)
        names = set(endpoint_nodes(infos))
        rogues = tuple(sorted(names - set(self.controllers)))
        for name in sorted(set(rogues) - self._logged):
            self.plant.get_logger().warning(
                f"{name} publishes on {topics.COMMAND}: not a controller of the composed rig; "
                "its commands are refused")
        self._logged |= set(rogues)
        changed = rogues != self.rogue_publishers
        self.command_publishers, self.rogue_publishers = len(infos), rogues
        if changed:
            self.update_level()

    def reasons(self) -> list[str]:
        """What makes the plant's status WARN, in the graph's words."""
        reasons = []
        if self.rogue_publishers:
            reasons.append(f"publishers on {topics.COMMAND} that are no confirmed controllers: "
                           + ", ".join(self.rogue_publishers))
        if self.foreign:
            reasons.append("refused commands from " + ", ".join(map(repr, sorted(self.foreign))))
        future = self.outside.senders(FUTURE)
        if future:
            reasons.append("refused commands stamped for samples not yet measured from "
                           + ", ".join(map(repr, future)))
        if self.impersonated:
            reasons.append("commands repeated under the name of " + ", ".join(self.impersonated)
                           + " (another node publishes under it?); the loop keeps its own")
        return reasons

    def update_level(self) -> None:
        """The plant's status: WARN with the reasons, else OK."""
        reasons = self.reasons()
        diagnostics = self.plant.diagnostics
        diagnostics.level = DiagnosticStatus.WARN if reasons else DiagnosticStatus.OK
        diagnostics.message = "; ".join(reasons) or "running"

    def report(self) -> dict[str, Any]:
        """The intake's keys of the plant's report (the graph plant's names)."""
        return {**self.counters.counts, "echoed_commands": self.echoes,
                "command_publishers": self.command_publishers,
                "rogue_publishers": " ".join(self.rogue_publishers) or "none",
                "impersonated": " ".join(self.impersonated) or "none",
                "future_senders": self.outside.report()["future_senders"]}
