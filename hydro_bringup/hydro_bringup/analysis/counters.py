"""The rig nodes' event counters, from their diagnostics: in the bag's summary, or on /diagnostics.

A node reports its counters as diagnostics key/values (hydro_node_common.counters); a run's
report names each as ``<node>_<counter>`` (hydro_plant's ``guards`` -> ``plant_guards``, the
direct engine's name for the same count).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any, Final

from hydro_bringup.closed_loop.engine import CONTROLLER, OBSERVER, PLANT

NODE_NAMES: Final = (PLANT, OBSERVER, CONTROLLER)
EVENT_COUNTERS: Final = frozenset({
    "guards", "saturated", "bad_messages", "stale_messages", "stale_commands", "late_commands",
    "missing_commands", "rejected_commands", "nonfinite_commands", "overruns",
    "future_commands", "watchdog_trips",
})
"""The diagnostics keys of the rig nodes that count events a report shows (among them the
guards and the valve's saturation); the other keys are states, totals or names."""


def counter_name(node: str | None, key: str) -> str:
    """'<node>_<key>' without the 'hydro_' prefix ('plant_guards'); the key alone for a
    reporter that is not a rig node."""
    return f"{node.removeprefix('hydro_')}_{key}" if node else key


def _count(raw: Any) -> int | None:
    try:
        number = float(raw)
    except (TypeError, ValueError):
        return None
    return int(number) if math.isfinite(number) and number.is_integer() else None


def report_counters(node: str, report: Mapping[str, str]) -> dict[str, int]:
    """The event counters of a node's last diagnostics report (hydro_summary's report/<node>)."""
    out: dict[str, int] = {}
    for key, raw in report.items():
        if key in EVENT_COUNTERS and (count := _count(raw)) is not None:
            out[counter_name(node, key)] = count
    return out


def diagnostic_counters(messages: Iterable[Any]) -> dict[str, int]:
    """The last value of every event counter on /diagnostics (DiagnosticArray messages), by
    reporter: its hardware_id, the node's name."""
    counts: dict[str, int] = {}
    for msg in messages:
        for status in msg.status:
            owner = str(status.hardware_id or status.name)
            node = owner if owner in NODE_NAMES else None
            for item in status.values:
                if item.key in EVENT_COUNTERS and (count := _count(item.value)) is not None:
                    counts[counter_name(node, item.key)] = count
    return counts
