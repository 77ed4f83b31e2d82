"""hydro_bringup.rig.ledger: which samples of a topic the recorder got, in memory that grows
with the
holes only, and the losses it gives against what a run should have recorded."""

from __future__ import annotations

import random

from hydro_bringup.rig.ledger import Loss, SampleLedger, losses


def _ledger(ks: list[int]) -> SampleLedger:
    ledger = SampleLedger()
    for k in ks:
        ledger.add(k)
    return ledger


def test_in_order_samples_leave_no_hole() -> None:
    ledger = _ledger(list(range(1000)))
    assert (ledger.next, ledger.holes, ledger.contiguous()) == (1000, [], 1000)
    assert ledger.missing(1000) == 0
    assert ledger.missing(1200) == 200  # the samples after the last one are missing too


def test_holes_are_counted_and_filled_by_late_samples() -> None:
    ledger = _ledger([0, 1, 5, 6, 9])
    assert ledger.holes == [(2, 5), (7, 9)]
    assert (ledger.missing(10), ledger.contiguous(), ledger.first_missing(10)) == (5, 2, 2)
    for k in (3, 7, 8):  # late
        ledger.add(k)
    assert ledger.holes == [(2, 3), (4, 5)]
    assert ledger.missing(10) == 2 and ledger.missing(4) == 1
    ledger.add(6)  # a second copy: counted, not a sample more
    assert ledger.duplicates == 1 and ledger.missing(10) == 2


def test_any_order_gives_the_set_of_samples_seen() -> None:
    rng = random.Random(7)
    seen = rng.sample(range(5000), 4000) + rng.sample(range(5000), 300)  # with repeats
    rng.shuffle(seen)
    ledger = _ledger(seen)
    unique = set(seen)
    for end in (1, 17, 2500, 5000, 6000):
        assert ledger.missing(end) == end - len({k for k in unique if k < end})
    assert ledger.duplicates == len(seen) - len(unique)
    assert ledger.contiguous() == min(set(range(5001)) - unique)


def test_losses_excuse_what_was_never_published() -> None:
    position = _ledger([k for k in range(100) if k not in (10, 11, 50)])
    estimate = _ledger(list(range(60)))
    truth = _ledger(list(range(100)))
    found = losses({"/p": position, "/e": estimate, "/t": truth}, 100, {"/p": 2, "/e": 2})
    assert found == [Loss("/p", 1, 98, 10), Loss("/e", 38, 98, 60)]
    assert found[1].describe() == "/e lost 38 of 98 samples (first missing k = 60)"
    assert losses({"/t": truth}, 100, {}) == []
