"""The stamp window over a bag (hydro_bringup.analysis.bagdata.Window): a command for
a sample the plant never published is never taken as applied; where the plant refused commands
stamped ahead, neither is one that came in the bag's order before its sample."""

from __future__ import annotations

from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticStatus

from hydro_bringup.analysis.bagdata import Window, applied_commands
from hydro_msgs_py import convert, topics

TE_NS = 1_000_000
C = "/hydro_controller"


def _stream(order: str) -> list[tuple[str, Any]]:
    """'P3' the plant's sample 3 (its position), 'C3' the controller's command for 3, 'F9' a
    command for 9 under the controller's name from someone else (u = 9.0)."""
    out: list[tuple[str, Any]] = [(topics.CONTROLLER_STATE,
                                   DiagnosticStatus(name=C, message="active"))]
    for token in order.split():
        kind, k = token[0], int(token[1:])
        if kind == "P":
            out.append((topics.POSITION, convert.position_msg(k, TE_NS, 0.2)))
        else:
            u = 9.0 if kind == "F" else 0.001 * k
            out.append((topics.COMMAND, convert.command_msg(k, TE_NS, u, C)))
    return out


@pytest.mark.parametrize(("order", "last", "ordered", "applied", "refused"), [
    # a clean run: every command after its sample
    ("P0 C0 P1 C1 P2 C2", 2, False, {0: 0.0, 1: 0.001, 2: 0.002}, 0),
    ("P0 C0 P1 C1 P2 C2", 2, True, {0: 0.0, 1: 0.001, 2: 0.002}, 0),
    # stamped beyond the plant's last sample: never applied, whatever the order
    ("P0 F100000 C0 P1 F100001 C1", 1, False, {0: 0.0, 1: 0.001}, 2),
    # stamped ahead within the run: only the bag's order tells (the plant counted them)
    ("P0 F1 C0 P1 C1", 1, True, {0: 0.0, 1: 0.001}, 1),
    ("P0 F1 C0 P1 C1", 1, False, {0: 0.0, 1: 9.0}, 0),  # the plant refused none: kept
])
def test_the_bag_takes_only_commands_in_the_window(
    order: str, last: int, ordered: bool, applied: dict[int, float], refused: int
) -> None:
    notes: list[str] = []
    window = Window(last, ordered)
    commands, spans = applied_commands(_stream(order), TE_NS, notes, window)
    assert dict(commands) == applied
    assert sum(window.refused.values()) == refused
    if refused:
        assert window.refused == {C: refused}
        assert notes == [f"commands not applied (stamped for a sample the plant had not "
                         f"measured): {refused} from {C!r}"]
    assert spans == ((C, 0, last),)
