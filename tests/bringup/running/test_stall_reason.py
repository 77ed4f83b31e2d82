"""A stalled lockstep run says what it waits for: the topics behind the plant's samples and the
nodes that refused their inputs (fig2 with linear_smc.W = 3e12, before the plant bounded its
load pressure, said only 'no progress for 30 s at sample 5': its controller had ignored an
out-of-range measurement and never answered)."""

from __future__ import annotations

from hydro_bringup.running.watch import stall_reason
from hydro_msgs_py import topics


def test_a_stall_names_the_topic_behind_and_the_refusing_node() -> None:
    counts = {topics.TRUTH: 5, topics.POSITION: 5, topics.ESTIMATE: 5, topics.COMMAND: 4,
              topics.CLOCK: 5}
    reports = {"hydro_controller": {"out_of_range": "1", "guards": "0"},
               "hydro_observer": {"out_of_range": "0", "guards": "3"}}
    reason = stall_reason(counts, topics.TRUTH, reports)
    assert reason == f" ({topics.COMMAND} has 4; refused: hydro_controller out_of_range 1)"


def test_nothing_to_say_is_nothing() -> None:
    counts = {topics.TRUTH: 5, topics.POSITION: 5, topics.COMMAND: 5}
    assert stall_reason(counts, topics.TRUTH, {"hydro_plant": {"bad_messages": "0"}}) == ""
