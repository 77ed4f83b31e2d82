"""The composed rig's realtime loop under SCHED_FIFO where the system permits it."""

from __future__ import annotations

import logging
import os

LOG = logging.getLogger("hydro.composed")
PRIORITY = 50
"""SCHED_FIFO priority of the realtime loop's thread (and the processes it starts after)."""

Policy = tuple[int, int]
"""A thread's scheduling policy and priority."""


def realtime_priority(priority: int = PRIORITY) -> Policy | None:
    """Put the calling thread under SCHED_FIFO at ``priority``; the policy it had, for
    :func:`restore`, or None, with one warning, where that is not permitted (the loop then runs
    under the ordinary scheduler, and its overruns say what that cost)."""
    try:
        before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as error:
        LOG.warning("SCHED_FIFO not permitted (%s): the realtime loop runs under the ordinary "
                    "scheduler", error)
        return None
    return before


def restore(policy: Policy | None) -> None:
    """Give the calling thread back the policy :func:`realtime_priority` returned."""
    if policy is not None:
        os.sched_setscheduler(0, policy[0], os.sched_param(policy[1]))
