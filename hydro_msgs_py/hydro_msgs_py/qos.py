"""Quality-of-service profile of every topic, per timing mode, with the reason for each.

Publishers and subscriptions of a topic must take their profile from here, with the same
timing mode, so that they are always compatible: a BEST_EFFORT publisher and a RELIABLE
subscription never match (rclpy reports an incompatible-QoS event and no sample flows).

Lockstep (deterministic, the plant waits for the answer to each sample)
    Control path (position, pressure difference, estimate, command): RELIABLE, VOLATILE,
    KEEP_LAST(1000). Every sample must arrive: one lost sample leaves its consumer waiting for
    a sample that never comes, and the whole loop deadlocks. The handshake allows at most one
    unanswered sample per consumer in the loop (the plant publishes y_{k+1} only after u_k
    arrived), but the recorder is not paced: a reliable writer resends a sample a reader missed
    (a shared-memory transport drops what a CPU-starved process does not take in time) only
    while its history holds it, so the history covers LOCKSTEP_DEPTH samples of a lagging
    recorder (depth 10 lost ~60 samples of each topic after a 2 s stall of the recorder's
    process; 1000 none). VOLATILE, not TRANSIENT_LOCAL: a late joiner must not be handed an
    old sample and answer it; nodes wait for matched subscriptions before sample 0 instead.

Realtime (the plant steps on the wall clock, zero-order hold on the latest command)
    Control path: BEST_EFFORT, VOLATILE, KEEP_LAST(1), the sensor-data convention. A consumer
    applies the newest sample only; a retransmitted old sample would arrive late and be applied
    out of time, and retransmission adds latency jitter to every later sample (head-of-line
    blocking). A lost or late sample is a real event on a rig, which this mode exists to
    exercise, and the plant's watchdog handles it.

Both modes
    Truth: RELIABLE, VOLATILE, KEEP_LAST(1000). It is recorded for analysis, never used in the
    loop, so it may lag but must not lose samples (the control path's reasoning).
    /clock in lockstep: RELIABLE, VOLATILE, KEEP_LAST(1000), so that the bag has every sample's
    time (a best-effort /clock lost ~70 samples at the recorder after a 2 s stall); a RELIABLE
    writer serves the BEST_EFFORT KEEP_LAST(1) subscription of the ROS convention (rclcpp's
    ClockQoS, rclpy's TimeSource for use_sim_time) as well. In realtime (not published by the
    plant): that convention. The control path never reads /clock, it reads header.stamp.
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

LOCKSTEP_DEPTH: Final = 1000
"""History depth of the control-path topics and /clock in lockstep: what a writer can resend
to a recorder that missed samples."""

TRUTH_DEPTH: Final = 1000
"""History depth of the truth topic (recorded; lags a busy recorder without loss)."""

RECORDING_DEPTH: Final = 50_000
"""History depth of a recorder's subscriptions: samples wait there while Python writes or its
process waits for a CPU (1000 lost ~600 samples of each topic in a 2 s stall at ~800 loops/s;
50 000 is 10 s at 5 k loops/s)."""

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
    if topic == topics.CLOCK and timing == REALTIME:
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
