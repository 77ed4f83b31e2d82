"""What the rig writes into a bag's MCAP metadata records: one typed schema, read exactly.

Each record is a TypedDict; :func:`encode` / :func:`decode` turn it into MCAP's strings and back
by the field's type (str as is, int as ``str``, float as ``repr``, the rest as JSON); keys the
schema does not name are never interpreted (bags/README.md, "The layout of a bag").
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import (
    Any,
    Final,
    NotRequired,
    Protocol,
    TypedDict,
    get_args,
    get_origin,
    get_type_hints,
)

from hydro_msgs_py.bag.layout import BagError
from hydro_msgs_py.bag.reader import BagAttachment, read_bag

RUN_RECORD: Final = "hydro_run"
PARAMETERS_PREFIX: Final = "parameters/"
SUMMARY_RECORD: Final = "hydro_summary"
REPORT_PREFIX: Final = "report/"
CONFIG_RECORD: Final = "hydro_config"
PARAMS_RECORD: Final = "hydro_params"
REDRIVE_RECORD: Final = "hydro_redrive"
CONFIG_MEDIA_TYPE: Final = "application/yaml"
"""Media type of the attachment that holds the scenario's parameter file."""


class RunRecord(TypedDict):
    """``hydro_run``: the run's settings and what made it."""

    config: str  # the scenario's parameter file, as given
    timing: str
    processes: bool
    duration: float  # [s]
    Te: float  # [s]
    samples: int
    state_source: str
    controller: str  # the law's class name
    namespace: str  # '' or '/rig1': every recorded name starts with it
    git_revision: str
    python: str
    packages: dict[str, str]  # distribution -> version
    recorded_by: NotRequired[str]  # 'hydro record'
    composed: NotRequired[bool]  # hydro run --composed
    paired: NotRequired[bool]  # hydro run --processes --paired: observer + controller in one


class SummaryRecord(TypedDict, total=False):
    """``hydro_summary``: the outcome; the rig's runners write the first group and the metrics,
    the direct engine and a redrive the guard counts."""

    completed: int
    samples: int
    diverged_at: int  # first diverged sample, -1 for none
    interrupted: bool
    error: str
    loops_per_s: float
    status: str  # OK, DEGRADED or FAILED
    status_line: str
    losses: dict[str, int]  # topic -> samples lost
    accounted_topics: list[str]
    violated_conditions: list[str]
    steady_state_error: float  # the metrics (hydro_bringup.analysis.metrics.RunMetrics)
    settling_time_2pct: float
    settling_time_5pct: float
    overshoot_pct: float
    rms_current: float
    peak_current: float
    chattering_index: float
    time_in_saturation: float
    final_position: float
    plant_guards: int
    observer_guards: int
    controller_guards: int
    saturated_samples: int


class ConfigRecord(TypedDict):
    """``hydro_config``: the scenario a bag written from the engine or a redrive ran."""

    config_file: str
    config_text: str
    source: str  # what wrote the bag
    duration: NotRequired[float]


class RedriveRecord(TypedDict):
    """``hydro_redrive``: the source of a redrive bag (never read as its configuration)."""

    source_bag: str
    config_file: str
    semantics: str
    recorded_configuration_origin: str


class RunRecords(TypedDict, total=False):
    """Everything a bag's records say, decoded; a record the bag lacks is absent."""

    run: RunRecord
    parameters: dict[str, dict[str, Any]]  # node -> resolved parameters (parameters/<node>)
    summary: SummaryRecord
    reports: dict[str, dict[str, str]]  # node -> its last diagnostics report (report/<node>)
    config: ConfigRecord
    params: dict[str, dict[str, Any]]  # node -> flat parameters (hydro_params)
    redrive: RedriveRecord
    parameter_file: BagAttachment  # the attached parameter file


class MetadataWriter(Protocol):
    """What the write_* functions need of a bag being recorded (BagWriter has it)."""

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None: ...

    def add_attachment(self, name: str, data: bytes, media_type: str) -> None: ...


def _encode_value(value: Any) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, (bool, list, dict)):
        return json.dumps(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    raise BagError(f"metadata value {value!r} is not a str, int, float, bool, list or dict")


def encode(record: Mapping[str, Any]) -> dict[str, str]:
    """A record of the schema as MCAP metadata (strings).

    Args:
        record: Key -> str, int, float, bool, list or dict.

    Returns:
        Key -> text: strings as they are, ints and floats as Python writes them, the rest as JSON.

    Raises:
        BagError: a value of another type.
    """
    return {key: _encode_value(value) for key, value in record.items()}


def encode_json(values: Mapping[str, Any]) -> dict[str, str]:
    """``parameters/<node>`` and ``hydro_params``: each value as JSON.

    Args:
        values: Key -> a JSON-serializable value.

    Returns:
        Key -> the value's JSON text.

    Raises:
        TypeError: a value JSON cannot represent.
    """
    return {key: json.dumps(value) for key, value in values.items()}


def write_run(writer: MetadataWriter, run: RunRecord, parameter_file: Path | None = None) -> None:
    """Write ``hydro_run`` (and attach the scenario's parameter file) to a bag being recorded.

    Args:
        writer: The bag being recorded.
        run: The ``hydro_run`` record.
        parameter_file: The scenario's parameter file to attach (none when None).

    Raises:
        BagError: a value :func:`encode` refuses, or the writer's own.
        OSError: the parameter file cannot be read.
    """
    if parameter_file is not None:
        writer.add_attachment(parameter_file.name, parameter_file.read_bytes(), CONFIG_MEDIA_TYPE)
    writer.add_metadata(RUN_RECORD, encode(run))


def write_parameters(writer: MetadataWriter, node: str, values: Mapping[str, Any]) -> None:
    """Write ``parameters/<node>``: the node's resolved parameters.

    Args:
        writer: The bag being recorded.
        node: The node's name.
        values: Parameter name -> value.

    Raises:
        TypeError: a value JSON cannot represent.
        BagError: the writer's own.
    """
    writer.add_metadata(PARAMETERS_PREFIX + node, encode_json(values))


def write_summary(writer: MetadataWriter, summary: SummaryRecord,
                  reports: Mapping[str, Mapping[str, str]] | None = None) -> None:
    """Write ``hydro_summary``, with each node's last diagnostics report as report/<node>.

    Args:
        writer: The bag being recorded.
        summary: The ``hydro_summary`` record.
        reports: Node -> its last diagnostics report, key -> value (none when None).

    Raises:
        BagError: a value :func:`encode` refuses, or the writer's own.
    """
    entries = encode(summary)
    for node, report in (reports or {}).items():
        entries[REPORT_PREFIX + node] = json.dumps(dict(report), sort_keys=True)
    writer.add_metadata(SUMMARY_RECORD, entries)


def _decode_value(kind: Any, text: str) -> Any:
    base = get_origin(kind) or kind
    if base is str:
        return text
    if base is float:
        return float(text)
    if base is int:
        return int(text)
    value = json.loads(text)
    if not isinstance(value, base):
        raise ValueError(f"{text!r} is not a {base.__name__}")
    return value


def decode(schema: Any, name: str, entries: Mapping[str, str]) -> Any:
    """Record ``name`` read as the TypedDict ``schema``: its keys typed, others left out.

    Args:
        schema: The record's TypedDict.
        name: The record's name (in the messages).
        entries: The record's key -> text.

    Returns:
        The schema's keys found in ``entries``, each decoded to its annotated type.

    Raises:
        BagError: a missing required key, or a value that does not decode to its type.
    """
    out: dict[str, Any] = {}
    # NotRequired read from the hints: under postponed annotations Python 3.11's
    # __required_keys__ counts every key as required
    for key, kind in get_type_hints(schema, include_extras=True).items():
        optional = get_origin(kind) is NotRequired
        if key not in entries:
            if schema.__total__ and not optional:
                raise BagError(f"metadata record {name!r} lacks {key!r}")
            continue
        kind = get_args(kind)[0] if optional else kind
        try:
            out[key] = _decode_value(kind, entries[key])
        except ValueError as exc:
            raise BagError(f"metadata record {name!r}: {key} = {entries[key]!r}: {exc}") from None
    return out


def _decode_json(name: str, entries: Mapping[str, str]) -> dict[str, Any]:
    try:
        return {key: json.loads(text) for key, text in entries.items()}
    except ValueError as exc:
        raise BagError(f"metadata record {name!r}: a value is not JSON ({exc})") from None


def _json_mapping(name: str, key: str, text: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except ValueError:
        value = None
    if not isinstance(value, dict):
        raise BagError(f"metadata record {name!r}: {key} is not a JSON object")
    return value


def decode_records(records: Mapping[str, Mapping[str, str]],
                   attachments: list[BagAttachment] | tuple[BagAttachment, ...] = ()
                   ) -> RunRecords:
    """The schema's records among a bag's MCAP metadata records and attachments.

    Args:
        records: The bag's metadata records, name -> key/value.
        attachments: The bag's attachments (the first parameter file is kept).

    Returns:
        The records found; absent ones are left out.

    Raises:
        BagError: a record that does not decode (:func:`decode`), or a parameters, report or
            ``hydro_params`` value that is not JSON (an object).
    """
    out = RunRecords()
    if RUN_RECORD in records:
        out["run"] = decode(RunRecord, RUN_RECORD, records[RUN_RECORD])
    parameters = {name.removeprefix(PARAMETERS_PREFIX): _decode_json(name, entries)
                  for name, entries in records.items() if name.startswith(PARAMETERS_PREFIX)}
    if parameters:
        out["parameters"] = parameters
    if SUMMARY_RECORD in records:
        entries = records[SUMMARY_RECORD]
        out["summary"] = decode(SummaryRecord, SUMMARY_RECORD, entries)
        out["reports"] = {key.removeprefix(REPORT_PREFIX): _json_mapping(SUMMARY_RECORD, key, text)
                          for key, text in entries.items() if key.startswith(REPORT_PREFIX)}
    if CONFIG_RECORD in records:
        out["config"] = decode(ConfigRecord, CONFIG_RECORD, records[CONFIG_RECORD])
    if PARAMS_RECORD in records:
        out["params"] = {node: _json_mapping(PARAMS_RECORD, node, text)
                         for node, text in records[PARAMS_RECORD].items()}
    if REDRIVE_RECORD in records:
        out["redrive"] = decode(RedriveRecord, REDRIVE_RECORD, records[REDRIVE_RECORD])
    attached = [a for a in attachments if a.media_type == CONFIG_MEDIA_TYPE]
    if attached:
        out["parameter_file"] = attached[0]
    return out


def read_run_records(directory: str | Path) -> RunRecords:
    """The schema's records of the bag ``directory``.

    Args:
        directory: The bag directory.

    Returns:
        The records, as :func:`decode_records` gives them.

    Raises:
        BagError: as :func:`hydro_msgs_py.bag.reader.read_bag` and :func:`decode_records`.
        OSError: a storage file cannot be opened.
    """
    view = read_bag(directory, topics=())
    return decode_records(view.metadata, view.attachments)

