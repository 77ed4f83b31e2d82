"""The plant's audit of the controllers' transitions out of 'active' (hydro_plant.audit)."""

from __future__ import annotations

import pytest

from hydro_plant.audit import GRACE_S, REQUEST_WINDOW_S, Transition, TransitionAudit

T = Transition("/c", "inactive", 7)


@pytest.mark.parametrize(("requested_at", "settled_at", "foreign"), [
    (None, GRACE_S, True),  # nobody asked
    (None, GRACE_S / 2, None),  # still within the grace: undecided
    (-1.0, GRACE_S, False),  # a switch asked a second before
    (-REQUEST_WINDOW_S - 0.1, GRACE_S, True),  # an old request is no excuse
    (GRACE_S / 2, GRACE_S, False),  # the request came on its topic a moment after
])
def test_a_transition_is_foreign_unless_requested_around_it(
    requested_at: float | None, settled_at: float, foreign: bool | None,
) -> None:
    audit = TransitionAudit()
    if requested_at is not None and requested_at < 0:
        audit.requested("/c", 100.0 + requested_at)
    audit.left_active(T, 100.0)
    if requested_at is not None and requested_at >= 0:
        audit.requested("/c", 100.0 + requested_at)
    found = audit.settle(100.0 + settled_at)
    if foreign is None:
        assert found == [] and audit.pending
    else:
        assert (found == [T]) is foreign and audit.foreign == found and not audit.pending


def test_a_request_for_another_controller_does_not_cover() -> None:
    audit = TransitionAudit()
    audit.requested("/other", 99.0)
    audit.left_active(T, 100.0)
    assert audit.settle(100.0 + GRACE_S) == [T]
    assert T.describe() == "/c -> inactive at sample 7"
