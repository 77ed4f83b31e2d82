"""Quality-of-service profile of every topic, per timing mode, with the reason for each.

Publishers and subscriptions of a topic must take their profile from here, with the same
timing mode, so that they are always compatible: a BEST_EFFORT publisher and a RELIABLE
subscription never match (rclpy reports an incompatible-QoS event and no sample flows).

Lockstep (deterministic, the plant waits for the answer to each sample)
    Control path (position, pressure difference, estimate, command): RELIABLE, VOLATILE,
    KEEP_LAST(10). Every sample must arrive: one lost sample leaves its consumer waiting for a
    sample that never comes, and the whole loop deadlocks. The handshake allows at most one
    unanswered sample per topic (the plant publishes y_{k+1} only after u_k arrived), so a small
    history is lossless; 10 leaves room for the recorder's subscription. VOLATILE, not
    TRANSIENT_LOCAL: a late joiner must not be handed an old sample and answer it; nodes wait
    for matched subscriptions before sample 0 instead.

Realtime (the plant steps on the wall clock, zero-order hold on the latest command)
    Control path: BEST_EFFORT, VOLATILE, KEEP_LAST(1), the sensor-data convention. A consumer
    applies the newest sample only; a retransmitted old sample would arrive late and be applied
    out of time, and retransmission adds latency jitter to every later sample (head-of-line
    blocking). A lost or late sample is a real event on a rig, which this mode exists to
    exercise, and the plant's watchdog handles it.

Both modes
    Truth: RELIABLE, VOLATILE, KEEP_LAST(100). It is recorded for analysis, never used in the
    loop, so it may lag but should not lose samples; the deeper history covers a briefly busy
    recorder.
    /clock: BEST_EFFORT, VOLATILE, KEEP_LAST(1), the ROS convention (rclcpp's ClockQoS, and
    the subscription rclpy's TimeSource creates for use_sim_time). Only the latest time
    matters; the control path never reads /clock, it reads header.stamp.
"""

from __future__ import annotations

from typing import Final

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from hydro_msgs_py import topics

LOCKSTEP: Final = "lockstep"
"""Timing mode: the plant owns simulated time and waits for every answer."""

REALTIME: Final = "realtime"
"""Timing mode: the plant steps on the wall clock and holds the latest command."""

TIMINGS: Final[tuple[str, ...]] = (LOCKSTEP, REALTIME)
"""The allowed values of the plant's ``timing`` parameter."""

LOCKSTEP_DEPTH: Final = 10
"""History depth of the control-path topics in lockstep (any depth >= 1 is lossless)."""

TRUTH_DEPTH: Final = 100
"""History depth of the truth topic (recorded; lags a busy recorder without loss)."""

RECORDING_DEPTH: Final = 1000
"""History depth of a recorder's subscriptions: samples wait there while Python writes."""

CONTROL_PATH: Final[frozenset[str]] = frozenset(
    {topics.POSITION, topics.PRESSURE_DIFFERENCE, topics.ESTIMATE, topics.COMMAND}
)
"""Topics that close the loop plant -> observer -> controller -> plant."""


def _profile(reliability: ReliabilityPolicy, depth: int) -> QoSProfile:
    """Every policy explicit (liveliness AUTOMATIC, the DDS default), so that compatibility
    checks are definite and bags record what was offered."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=reliability,
        durability=DurabilityPolicy.VOLATILE,
        liveliness=LivelinessPolicy.AUTOMATIC,
    )


def _check(topic: str, timing: str) -> None:
    if timing not in TIMINGS:
        raise ValueError(f"timing must be one of {', '.join(TIMINGS)}; got {timing!r}")
    if topic not in topics.MESSAGE_TYPES:
        raise ValueError(
            f"no QoS is defined for topic {topic!r}; known: {', '.join(topics.ALL_TOPICS)}"
        )


def qos_for(topic: str, timing: str) -> QoSProfile:
    """Return a new QoS profile for publishing or subscribing ``topic`` in ``timing`` mode.

    Raises ValueError naming the allowed values for an unknown topic or timing mode.
    """
    _check(topic, timing)
    if topic == topics.TRUTH:
        return _profile(ReliabilityPolicy.RELIABLE, TRUTH_DEPTH)
    if topic == topics.CLOCK:
        return _profile(ReliabilityPolicy.BEST_EFFORT, 1)
    if timing == LOCKSTEP:
        return _profile(ReliabilityPolicy.RELIABLE, LOCKSTEP_DEPTH)
    return _profile(ReliabilityPolicy.BEST_EFFORT, 1)


def recording_qos(topic: str, timing: str) -> QoSProfile:
    """Return the profile of a recorder's subscription to ``topic``.

    It is compatible with :func:`qos_for` (same reliability and durability) and keeps
    RECORDING_DEPTH samples, so that a recorder that is briefly slower than the loop buffers
    them instead of overwriting them.
    """
    profile = qos_for(topic, timing)
    profile.depth = RECORDING_DEPTH
    return profile
