"""The commands the plant applied, from a bag's commands and controller announcements."""

from __future__ import annotations

from typing import Any

from hydro_msgs_py import arbitration as arbitration_
from hydro_msgs_py import convert, topics

Span = tuple[str, int, int]
"""(controller node, first sample, last sample) it drove."""


def applied_commands(arbitration: list[tuple[str, Any]], te_ns: int, notes: list[str]
                     ) -> tuple[list[tuple[Any, ...]], tuple[Span, ...]]:
    """The commands the plant applied, from the controllers' recorded announcements
    (/hydro/controller/state) and the commands in the bag's order: per sample the first of an
    admitted controller, as the plant takes them (hydro_msgs_py.arbitration.replay). A command
    the contract's reader refuses (a non-finite current, which the plant does not apply) is left
    out. A bag without announcements (older, or written from the engine) keeps every command.
    Also returns which controller drove which samples: (node, first k, last k) spans."""
    events: list[arbitration_.Announcement | arbitration_.Command] = []
    # the plant's confirmations, when the bag has them, not the claims anyone can publish
    confirmed = any(t == topics.CONTROLLER_STATE and arbitration_.is_confirmation(m)
                    for t, m in arbitration)
    for topic, m in arbitration:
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
            events.append((m.header.frame_id, k, u))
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

