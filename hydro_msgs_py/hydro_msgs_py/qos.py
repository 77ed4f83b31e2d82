"""Quality-of-service profile of every topic, per timing mode.

Publishers and subscriptions of a topic take their profile from here with the same timing mode,
so that they always match (docs/controllers.md, "QoS"; docs/interfaces.md, "QoS").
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
process waits for a CPU (50 000 is 10 s at 5 k loops/s)."""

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
    """A new QoS profile for publishing or subscribing ``topic`` in ``timing`` mode.

    Every policy is explicit: KEEP_LAST, VOLATILE, liveliness AUTOMATIC, and

    - lockstep, control path and /clock: RELIABLE, depth LOCKSTEP_DEPTH. Every sample must
      arrive, or its consumer waits for ever; the depth lets a writer resend what a lagging
      recorder missed. A RELIABLE /clock also serves the BEST_EFFORT subscription of the ROS
      convention (rclcpp's ClockQoS, rclpy's TimeSource).
    - realtime, control path and /clock: BEST_EFFORT, depth 1 (the sensor-data convention). Only
      the newest sample matters; a resent old one would be applied out of time and delay the
      next ones; a loss is a real event the plant's watchdog handles.
    - truth, both modes: RELIABLE, depth TRUTH_DEPTH: recorded, never fed back, so it may lag
      but must not lose samples.

    VOLATILE, not TRANSIENT_LOCAL: a late joiner must not be handed an old sample and answer it.

    Args:
        topic: a topic of :data:`hydro_msgs_py.topics.MESSAGE_TYPES`.
        timing: LOCKSTEP or REALTIME.

    Returns:
        The profile.

    Raises:
        ValueError: an unknown topic or timing mode (the message names the allowed ones).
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
    """The profile of a recorder's subscription to ``topic``.

    Compatible with :func:`qos_for` (same reliability and durability), it keeps RECORDING_DEPTH
    samples, so that a recorder briefly slower than the loop buffers them instead of overwriting.

    Args:
        topic: a topic of :data:`hydro_msgs_py.topics.MESSAGE_TYPES`.
        timing: LOCKSTEP or REALTIME.

    Returns:
        The profile.

    Raises:
        ValueError: an unknown topic or timing mode.
    """
    profile = qos_for(topic, timing)
    profile.depth = RECORDING_DEPTH
    return profile
