"""Tests of hydro_msgs_py.qos: the profile of each topic and their mutual compatibility."""

from __future__ import annotations

import gen_docs
import pytest
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSCompatibility,
    QoSProfile,
    ReliabilityPolicy,
    qos_check_compatible,
)

from hydro_msgs_py import qos, topics


@pytest.mark.parametrize("topic", sorted(qos.CONTROL_PATH))
def test_lockstep_control_path_is_reliable_with_a_history_for_the_recorder(topic: str) -> None:
    profile = qos.qos_for(topic, qos.LOCKSTEP)
    assert profile.reliability == ReliabilityPolicy.RELIABLE  # a lost sample deadlocks lockstep
    # bounded, and deep enough to resend what a lagging recorder missed (qos.py)
    assert profile.history == HistoryPolicy.KEEP_LAST and 1000 <= profile.depth <= 10_000
    assert profile.durability == DurabilityPolicy.VOLATILE


@pytest.mark.parametrize("topic", sorted(qos.CONTROL_PATH))
def test_realtime_control_path_keeps_only_the_latest_sample(topic: str) -> None:
    profile = qos.qos_for(topic, qos.REALTIME)
    assert profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert (profile.history, profile.depth) == (HistoryPolicy.KEEP_LAST, 1)


@pytest.mark.parametrize("timing", qos.TIMINGS)
def test_truth_is_reliable_and_clock_serves_the_ros_convention(timing: str) -> None:
    assert qos.qos_for(topics.TRUTH, timing).reliability == ReliabilityPolicy.RELIABLE
    clock = qos.qos_for(topics.CLOCK, timing)
    # rclpy's TimeSource subscribes to /clock with exactly this (time_source.py).
    rclpy_time_source = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    if timing == qos.REALTIME:
        assert (clock.reliability, clock.depth) == (rclpy_time_source.reliability, 1)
    else:  # every sample's time in the bag; a reliable writer serves a best-effort reader
        assert clock.reliability == ReliabilityPolicy.RELIABLE
    compatibility, reason = qos_check_compatible(clock, rclpy_time_source)
    # WARNING only because the TimeSource leaves liveliness at "system default".
    assert compatibility != QoSCompatibility.ERROR, reason


@pytest.mark.parametrize("timing", qos.TIMINGS)
@pytest.mark.parametrize("topic", topics.ALL_TOPICS)
def test_publishers_subscribers_and_recorder_are_compatible(topic: str, timing: str) -> None:
    publisher = qos.qos_for(topic, timing)
    for subscription in (qos.qos_for(topic, timing), qos.recording_qos(topic, timing)):
        compatibility, reason = qos_check_compatible(publisher, subscription)
        assert compatibility == QoSCompatibility.OK, reason
    assert qos.recording_qos(topic, timing).depth == qos.RECORDING_DEPTH


def test_each_call_returns_a_new_profile() -> None:
    first = qos.qos_for(topics.COMMAND, qos.LOCKSTEP)
    first.depth = 99
    assert qos.qos_for(topics.COMMAND, qos.LOCKSTEP).depth == qos.LOCKSTEP_DEPTH


def test_unknown_topic_or_timing_names_the_allowed_values() -> None:
    with pytest.raises(ValueError, match="timing must be one of lockstep, realtime"):
        qos.qos_for(topics.COMMAND, "fast")
    with pytest.raises(ValueError, match="/hydro/plant/position"):
        qos.qos_for("/hydro/other", qos.LOCKSTEP)


def test_the_qos_table_of_the_interfaces_doc_is_qos_py() -> None:
    """docs/interfaces.md's QoS table is what scripts/gen_docs.py writes from qos.py today."""
    current = gen_docs.INTERFACES_MD.read_text(encoding="utf-8")
    assert gen_docs.interfaces_md(current) == current, \
        "docs/interfaces.md's QoS table is stale: run python scripts/gen_docs.py"
    profile = qos.qos_for(topics.COMMAND, qos.LOCKSTEP)
    assert (f"| {topics.COMMAND} | RELIABLE, VOLATILE, KEEP_LAST {profile.depth} | "
            "BEST_EFFORT, VOLATILE, KEEP_LAST 1 |") in current


def test_a_stale_qos_table_is_rewritten_and_a_missing_one_refused() -> None:
    stale = (f"before\n{gen_docs.QOS_BEGIN}\n| /clock | BEST_EFFORT, VOLATILE, KEEP_LAST 1 |\n"
             f"{gen_docs.QOS_END}\nafter\n")
    assert gen_docs.interfaces_md(stale) == (f"before\n{gen_docs.QOS_BEGIN}\n"
                                             f"{gen_docs.qos_table()}\n{gen_docs.QOS_END}\n"
                                             "after\n")
    with pytest.raises(ValueError, match="block"):
        gen_docs.interfaces_md("no markers\n")
