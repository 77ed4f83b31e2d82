"""The configuration and outcome a bag records, read from its schema's records exactly.

Where the configuration is (hydro_msgs_py.bag.run_records):

- a rig run (hydro run, hydro record, --composed): each node's resolved parameters in
  ``parameters/<node>``, over the scenario's parameter file attached (its ``/**`` values);
- a bag written from the direct engine or by a redrive: ``hydro_params`` (node -> its flat
  parameters), over the file text in ``hydro_config``.

Resolved per-node parameters win over the file (they are what the nodes ran with).
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydro_bringup.analysis.counters import report_counters
from hydro_bringup.closed_loop.engine import Scenario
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


def run_status(records: RunRecords, missing: Mapping[str, int], samples: int) -> str:
    """The run's status line: the runner's (``hydro_summary``'s ``status_line``: every sample
    of every rig topic accounted for, result.RunResult.status_line); for a bag without one
    (killed before its end, older, the engine's) the samples it lacks between 0 and its last."""
    summary = records.get("summary")
    if summary and summary.get("status_line"):
        return summary["status_line"]
    if "run" in records and not summary:
        return "FAILED: the run did not end (no summary in the bag: killed?)"
    if missing:
        return "DEGRADED: " + "; ".join(f"{topic} lost {n} of {samples} samples"
                                        for topic, n in missing.items())
    return "OK"
