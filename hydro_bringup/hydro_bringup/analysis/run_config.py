"""What a bag records about its run besides the samples: configuration, summary, counters.

Read from the schema's records exactly (hydro_msgs_py.bag.run_records); :func:`config_of` is
the one call load_bag makes here. docs/analysis.md, "Configuration", says where each is found.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT, Scenario
from hydro_msgs_py.bag import BagAttachment, BagError
from hydro_msgs_py.bag.run_records import (
    CONFIG_RECORD,
    PARAMS_RECORD,
    RunRecords,
    decode_records,
    read_run_records,
)
from hydro_msgs_py.scenario import ScenarioError, load_params_file, params_for

GUARD_COUNTS = ("plant_guards", "observer_guards", "controller_guards")
"""The guard counts of a summary written from the engine or by a redrive."""


# --- the nodes' event counters: in the summary's reports, or on /diagnostics ---------------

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


# --- the configuration -------------------------------------------------------------------


class DataError(ValueError):
    """A bag cannot be turned into a run; the message is one line naming the bag and why."""


@dataclass(frozen=True)
class RunConfig:
    """The configuration a run was made with, as far as the bag says.

    per_node: node name or pattern -> flat parameters, in the layout load_params_file returns
    (empty when unknown); text: the parameter file, when stored; origin: where it was found;
    summary: the counts of the bag's summary (GUARD_COUNTS, saturated_samples, samples,
    diverged_at); counters: the nodes' event counters in it, as '<node>_<counter>'.
    """

    per_node: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    text: str | None = None
    origin: str = "none"
    summary: Mapping[str, int] = field(default_factory=dict)
    counters: Mapping[str, int] = field(default_factory=dict)

    @property
    def known(self) -> bool:
        return bool(self.per_node)

    def node(self, name: str) -> dict[str, Any]:
        """The parameters node ``name`` received ('/**' merged in), {} when unknown."""
        return params_for(name, self.per_node) if self.per_node else {}

    def value(self, node: str, key: str, default: Any = None) -> Any:
        return self.node(node).get(key, default)

    def drove(self, nodes: list[str]) -> str:
        """What drove the valve: the composed rig's law plugin ('plugin pi_servo'), else each
        of the controller ``nodes`` that did, in order, as its law's variant where it is ours
        (it has a 'variant'), by its node name otherwise ('/pi_servo_controller')."""
        law = self.value(PLANT, "composed.law")
        if law:
            return f"plugin {law}"
        names = list(dict.fromkeys(nodes)) or [f"/{CONTROLLER}"]
        return ", ".join(str(self.value(n.rpartition("/")[2], "variant") or n) for n in names)

    def scenario(self, duration: float | None = None) -> Scenario:
        """The direct engine's scenario for this configuration (raises DataError if unknown)."""
        if not self.per_node:
            raise DataError("the bag holds no run configuration")
        return Scenario.from_params(self.per_node, duration)


def _params_text(text: str) -> dict[str, dict[str, Any]] | None:
    """A ROS 2 parameter file held as text, parsed; None if it is not one."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "params.yaml"
        path.write_text(text, encoding="utf-8")
        try:
            parsed = load_params_file(path)
        except ScenarioError:
            return None
    return {name: dict(params) for name, params in parsed.items()}


def _parameter_file(records: RunRecords) -> tuple[str, dict[str, dict[str, Any]], str] | None:
    """(text, parsed, where) of the bag's parameter file: hydro_config's, else the attached."""
    if "config" in records:
        text = records["config"]["config_text"]
        where = f"metadata {CONFIG_RECORD}.config_text"
    elif "parameter_file" in records:
        text = records["parameter_file"].data.decode("utf-8", errors="replace")
        where = f"attachment {records['parameter_file'].name}"
    else:
        return None
    parsed = _params_text(text)
    return None if parsed is None else (text, parsed, where)


def _summary_counts(records: RunRecords) -> dict[str, int]:
    counted = (*GUARD_COUNTS, "saturated_samples", "samples", "diverged_at")
    return {key: value for key, value in records.get("summary", {}).items()
            if key in counted and isinstance(value, int)}


def _report_counters(records: RunRecords) -> dict[str, int]:
    counters: dict[str, int] = {}
    for node, report in records.get("reports", {}).items():
        counters.update(report_counters(node, report))
    return counters


def config_of(records: RunRecords) -> RunConfig:
    """The run configuration of a bag's decoded records (see the module doc)."""
    resolved: dict[str, Mapping[str, Any]] = {}
    resolved_from: list[str] = []
    for node, params in records.get("parameters", {}).items():
        resolved[node] = params
        resolved_from.append(f"parameters/{node}")
    for node, params in records.get("params", {}).items():
        resolved[node] = params
        resolved_from.append(f"{PARAMS_RECORD}.{node}")
    summary, counters = _summary_counts(records), _report_counters(records)
    found = _parameter_file(records)
    text, from_file, where = found if found is not None else (None, None, "")
    if resolved:
        per_node: dict[str, Mapping[str, Any]] = dict(from_file or {})  # '/**': Te, x3_ref
        for node, values in resolved.items():
            per_node[f"/{node}"] = {**per_node.get(f"/{node}", {}), **values}
        origin = "resolved parameters in metadata " + ", ".join(resolved_from)
        if from_file is not None:
            origin += f" (over the parameter file in {where})"
        return RunConfig(per_node, text, origin, summary, counters)
    if from_file is not None:
        return RunConfig(from_file, text, f"parameter file in {where}", summary, counters)
    return RunConfig({}, None, "none", summary, counters)


def config_from_records(
    records: Mapping[str, Mapping[str, str]],
    attachments: Iterable[tuple[str, str, bytes]] = (),
) -> RunConfig:
    """The run configuration in MCAP metadata records and (name, media type, data)
    attachments, as a bag holds them; DataError for a record the schema refuses."""
    try:
        decoded = decode_records(records, [BagAttachment(*a) for a in attachments])
    except BagError as exc:
        raise DataError(str(exc)) from None
    return config_of(decoded)


def read_records(directory: str | Path) -> RunRecords:
    """The schema's records of a bag (DataError, one line, if they cannot be read)."""
    try:
        return read_run_records(directory)
    except BagError as exc:
        raise DataError(str(exc)) from None
    except OSError as exc:
        raise DataError(f"{exc.filename or directory}: cannot open: {exc.strerror or exc}"
                        ) from None


def read_run_config(directory: str | Path) -> RunConfig:
    """The run configuration stored in a bag (RunConfig.known is False when there is none)."""
    return config_of(read_records(directory))
