"""A stopped run reports the samples every accounted topic holds without a hole: an observer
beside the loop (fig5, full-state feedback) may not have published the plant's last sample
when the stop came, and the run then said DEGRADED ('estimate lost 1 of 2 samples') for a
sample nobody had computed (1 run in ~5 of test_a_stopped_run_is_complete... under load)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from hydro_bringup.closed_loop.scenario import PLANT
from hydro_bringup.rig.ledger import SampleLedger
from hydro_bringup.running.drain import Outcome
from hydro_msgs_py import topics
from hydro_msgs_py.qos import LOCKSTEP


def _ledger(ks: list[int]) -> SampleLedger:
    ledger = SampleLedger()
    for k in ks:
        ledger.add(k)
    return ledger


def _outcome(ledgers: dict[str, SampleLedger], report: dict[str, str]) -> Outcome:
    recorder: Any = SimpleNamespace(ledgers=ledgers, x3_topic=topics.TRUTH,
                                    evicted_contiguous=0, summary=None,
                                    last_reports=lambda: {PLANT: report})
    plant: Any = SimpleNamespace()
    scenario: Any = SimpleNamespace(samples=100)
    return Outcome(recorder, scenario, LOCKSTEP, plant)


def _completed(outcome: Outcome, truth: list[int], stopped_at: int) -> int:
    result: Any = SimpleNamespace(k=np.array(truth), counter=lambda *_: len(truth))
    return outcome.completed(result, stopped_at)


@pytest.mark.parametrize(("estimates", "expected"), [([0, 1], 2), ([0], 1), ([], 0)])
def test_a_stopped_run_is_complete_only_as_far_as_every_topic(
        estimates: list[int], expected: int) -> None:
    ledgers = {topics.TRUTH: _ledger([0, 1]), topics.POSITION: _ledger([0, 1]),
               topics.ESTIMATE: _ledger(estimates), topics.COMMAND: _ledger([0, 1])}
    assert _completed(_outcome(ledgers, {}), [0, 1], stopped_at=2) == expected


def test_a_topic_with_samples_never_published_does_not_shorten_it() -> None:
    """A sensor fault's dropped sample is a hole the run never had to fill (it is counted)."""
    ledgers = {topics.TRUTH: _ledger([0, 1, 2, 3]), topics.POSITION: _ledger([0, 2, 3])}
    outcome = _outcome(ledgers, {"dropped_samples": "1"})
    assert _completed(outcome, [0, 1, 2, 3], stopped_at=4) == 4
