"""The commands the plant applied, from a bag's commands, controller announcements and the
plant's samples (the stamp window: docs/safety.md)."""

from __future__ import annotations

from typing import Any

from hydro_msgs_py import arbitration as arbitration_
from hydro_msgs_py import convert, topics

Span = tuple[str, int, int]
"""(controller node, first sample, last sample) it drove."""


PLANT_SAMPLES = (topics.TRUTH, topics.POSITION)
"""The topics whose messages say which sample the plant had published (the bag's order)."""


class Window:
    """The stamp window over a bag, in its order: a command for a sample beyond the plant's
    last in the bag is never applied; with ``ordered`` (the plant refused commands stamped
    ahead: its ``future_commands``), neither is one that came before its sample was
    published. Counts the commands it leaves out by sender."""

    def __init__(self, last_sample: int, ordered: bool) -> None:
        self.last_sample, self.ordered = last_sample, ordered
        self.published = -1  # the latest plant sample seen so far in the bag's order
        self.refused: dict[str, int] = {}

    def seen(self, k: int) -> None:
        """The plant published sample ``k`` (its truth or measurement is next in the bag)."""
        self.published = max(self.published, k)

    def admits(self, sender: str, k: int) -> bool:
        """Whether a command of ``sender`` for sample ``k``, next in the bag, is in the window."""
        if k <= self.last_sample and (not self.ordered or k <= self.published):
            return True
        self.refused[sender] = self.refused.get(sender, 0) + 1
        return False

    def note(self, notes: list[str]) -> None:
        """The commands left out, in the report's notes."""
        if self.refused:
            notes.append("commands not applied (stamped for a sample the plant had not "
                         "measured): " + ", ".join(f"{n} from {sender!r}" for sender, n
                                                  in sorted(self.refused.items())))


def applied_commands(arbitration: list[tuple[str, Any]], te_ns: int, notes: list[str],
                     window: Window | None = None
                     ) -> tuple[list[tuple[Any, ...]], tuple[Span, ...]]:
    """The commands the plant applied, from the controllers' recorded announcements
    (/hydro/controller/state), the commands and the plant's samples (PLANT_SAMPLES) in the
    bag's order: per sample the first of an admitted controller in the stamp window
    (``window``), as the plant takes them (hydro_msgs_py.arbitration.replay). A command the
    contract's reader refuses (a non-finite current, which the plant does not apply) is left
    out. A bag without announcements (older, or written from the engine) keeps every command
    in the window. Also returns which controller drove which samples: (node, first k, last k)
    spans."""
    events: list[arbitration_.Announcement | arbitration_.Command] = []
    # the plant's confirmations, when the bag has them, not the claims anyone can publish
    confirmed = any(t == topics.CONTROLLER_STATE and arbitration_.is_confirmation(m)
                    for t, m in arbitration)
    for topic, m in arbitration:
        if topic in PLANT_SAMPLES:
            if window is not None:
                try:
                    window.seen(convert.sample_index(m.header.stamp, te_ns))
                except convert.MessageError:
                    pass  # not a sample: the topic's own reader says so
            continue
        if topic == topics.CONTROLLER_STATE and confirmed \
                and not arbitration_.is_confirmation(m):
            continue
        if topic == topics.CONTROLLER_STATE:
            values = {kv.key: kv.value for kv in m.values}
            events.append(arbitration_.Announcement(m.name, m.message,
                                                    arbitration_.announcement_values(values)))
        else:
            try:
                k, u = convert.read_command(m, te_ns)
            except convert.MessageError:
                notes.append(f"{topics.COMMAND}: a command the plant does not apply left out")
                continue
            if window is None or window.admits(m.header.frame_id, k):
                events.append((m.header.frame_id, k, u))
    if window is not None:
        window.note(notes)
    applied, refused = arbitration_.replay(events)
    if refused:
        notes.append("commands not applied (not from the active controller): " + ", ".join(
            f"{n} from {sender!r}" for sender, n in sorted(refused.items())))
    spans: list[Span] = []
    for k, (_, sender) in sorted(applied.items()):
        if spans and spans[-1][0] == sender:
            spans[-1] = (sender, spans[-1][1], k)
        else:
            spans.append((sender, k, k))
    return [(k, u) for k, (u, _) in sorted(applied.items())], tuple(spans)

