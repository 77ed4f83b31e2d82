"""A rig run as numpy arrays indexed by sample k, from a bag or from the direct engine.

A run recorded by the graph (or written from an engine run by engine_runs.write_engine_bag) is a
rosbag2 directory holding MCAP. :func:`load_bag` reads its topics with the contract's readers
(hydro_msgs_py.convert) and aligns them by sample index k = header.stamp / Te, not by arrival:
sample k of every topic lands in row k, whatever order or delay the messages had. A sample a
topic lacks is NaN in that topic's arrays (and counted in :attr:`RunData.missing`).

Te comes from the run configuration stored in the bag when there is one, else from the stamps
(the greatest common divisor of their spacing). The configuration is looked for, tolerantly,
in the bag's MCAP metadata records and attachments (:func:`read_run_config`):

- resolved parameters per node: a record value that is a JSON or YAML mapping under a key (or
  record) named for a node (``hydro_plant``, ``/hydro_observer``, ...), or a record named for a
  node whose values are the parameters themselves;
- the parameter file text: any value or attachment that is a ROS 2 parameter file (holds
  ``ros__parameters``).

Resolved per-node parameters win over the file text (they are what the nodes ran with).
Whatever cannot be found is inferred where possible and said in :attr:`RunData.notes`.

What engine_runs.write_engine_bag writes (the format proposed for the graph's recorder too),
all values strings as MCAP metadata requires:

- record ``hydro_config``: ``config_file`` (path), ``config_text`` (the file), ``source``;
- record ``hydro_params``: node name -> JSON of that node's resolved flat parameters;
- record ``hydro_summary``: ``samples``, ``plant_guards``, ``observer_guards``,
  ``controller_guards``, ``saturated_samples``, ``diverged_at`` (integers).

Truth x1 is effort / S of /hydro/plant/truth (S from the configuration): within one rounding of
the plant's x1 (topics.py), far below anything a report shows.
"""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, NamedTuple

import numpy as np
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from numpy.typing import NDArray

from hydro_bringup.closed_loop.engine import CONTROLLER, OBSERVER, PLANT, Scenario
from hydro_msgs_py import arbitration as arbitration_
from hydro_msgs_py import bag, convert, topics
from hydro_msgs_py.scenario import ScenarioError, load_params_file, params_for
from hydro_plant.params import ServoParams

Array = NDArray[np.float64]

REDRIVE_COMMAND: Final = topics.REDRIVE_COMMAND
DIAGNOSTICS: Final = topics.DIAGNOSTICS

CONFIG_RECORD: Final = "hydro_config"
PARAMS_RECORD: Final = "hydro_params"
SUMMARY_RECORD: Final = "hydro_summary"
REDRIVE_RECORD: Final = "hydro_redrive"
"""Metadata record of a redrive bag: where its data came from (never read as configuration)."""

NODE_NAMES: Final = (PLANT, OBSERVER, CONTROLLER)
SUMMARY_KEYS: Final = (
    "plant_guards",
    "observer_guards",
    "controller_guards",
    "saturated_samples",
)


class DataError(ValueError):
    """A bag cannot be turned into a run; the message is one line naming the bag and why."""


# --- run configuration -----------------------------------------------------------------------


@dataclass(frozen=True)
class RunConfig:
    """The configuration a run was made with, as far as the bag says.

    per_node: node name or pattern -> flat parameters, in the layout load_params_file returns
    (empty when unknown); text: the parameter file, when stored; origin: where it was found.
    """

    per_node: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    text: str | None = None
    origin: str = "none"
    summary: Mapping[str, int] = field(default_factory=dict)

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


def _node_key(name: str) -> str | None:
    """The graph node a metadata key names ('hydro_plant', '/hydro_plant', 'params/hydro_plant',
    'hydro_plant.params', '/ns/hydro_plant'), or None."""
    stripped = name.strip().strip("/")
    for token in (stripped, *stripped.replace(".", "/").split("/")):
        if token in NODE_NAMES:
            return token
    return None


def _parse_scalar(text: str) -> Any:
    """A metadata value as the number, bool, list or string it spells (JSON, then YAML)."""
    try:
        return json.loads(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        pass
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def _flatten(prefix: str, tree: Mapping[str, Any], out: dict[str, Any]) -> None:
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            _flatten(f"{name}.", value, out)
        else:
            out[name] = value


def _params_mapping(value: Any) -> dict[str, Any] | None:
    """Flat parameters from a parsed mapping (possibly nested, possibly under ros__parameters)."""
    if not isinstance(value, Mapping) or not value:
        return None
    if "ros__parameters" in value and isinstance(value["ros__parameters"], Mapping):
        value = value["ros__parameters"]
    out: dict[str, Any] = {}
    _flatten("", value, out)
    return out


def _params_text(text: str, origin: str) -> dict[str, dict[str, Any]] | None:
    """Parse a ROS 2 parameter file held as text; None if it is not one."""
    if "ros__parameters" not in text:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "params.yaml"
        path.write_text(text, encoding="utf-8")
        try:
            parsed = load_params_file(path)
        except ScenarioError:
            return None
    return {name: dict(params) for name, params in parsed.items()}


def _attachments(directory: Path) -> list[tuple[str, str, bytes]]:
    out: list[tuple[str, str, bytes]] = []
    for path in _mcap_files(directory):
        with path.open("rb") as stream:
            try:
                for attachment in make_reader(stream).iter_attachments():
                    out.append((attachment.name, attachment.media_type, bytes(attachment.data)))
            except Exception:  # noqa: BLE001, S112 - attachments are optional extras
                continue
    return out


COUNTER_WORDS: Final = (
    "guard",
    "saturat",
    "bad_",
    "stale_",
    "lost_",
    "late_",
    "missing_",
    "rejected_",
    "nonfinite_",
    "overrun",
)
"""Counter names (parts of) that a node's diagnostics report carries: read as event counts."""


def _short(node: str) -> str:
    return node.removeprefix("hydro_")


def _node_counters(node: str, report: Any) -> dict[str, int]:
    """Event counters of a node's last diagnostics report (a mapping), as '<node>_<counter>'
    (e.g. hydro_plant's 'guards' -> 'plant_guards', the engine's name for the same count)."""
    out: dict[str, int] = {}
    if not isinstance(report, Mapping):
        return out
    for name, raw in report.items():
        if not any(word in str(name).lower() for word in COUNTER_WORDS):
            continue
        try:
            number = float(raw)
        except (TypeError, ValueError):
            continue
        if math.isfinite(number) and number.is_integer():
            out[f"{_short(node)}_{name}"] = int(number)
    return out


def config_from_records(
    records: Mapping[str, Mapping[str, str]],
    attachments: Iterable[tuple[str, str, bytes]] = (),
) -> RunConfig:
    """Find the run configuration in MCAP metadata records and attachments (see module doc)."""
    resolved: dict[str, dict[str, Any]] = {}
    resolved_from: list[str] = []
    text: str | None = None
    text_params: dict[str, dict[str, Any]] | None = None
    text_from = ""
    summary: dict[str, int] = {}
    for record_name, entries in records.items():
        if record_name in (bag.ROSBAG2_RECORD, REDRIVE_RECORD):
            continue
        record_node = _node_key(record_name)
        scalars: dict[str, Any] = {}
        for key, raw in entries.items():
            if text_params is None:
                parsed_text = _params_text(raw, f"{record_name}.{key}")
                if parsed_text is not None:
                    text, text_params, text_from = raw, parsed_text, f"metadata {record_name}.{key}"
                    continue
            node = _node_key(key)
            value = _parse_scalar(raw)
            if node is not None and key.lower().startswith("report"):
                summary.update(_node_counters(node, value))
                continue
            if node is not None:
                params = _params_mapping(value)
                if params is not None:
                    resolved.setdefault(node, {}).update(params)
                    resolved_from.append(f"{record_name}.{key}")
                    continue
            if record_node is not None:
                scalars[key] = value
            lowered = key.lower()
            if any(word in lowered for word in ("guard", "saturat", "samples", "diverged")):
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    if math.isfinite(value) and float(value).is_integer():
                        summary[key] = int(value)
        if record_node is not None and scalars:
            resolved.setdefault(record_node, {}).update(scalars)
            resolved_from.append(record_name)
    for name, media_type, data in attachments:
        if text_params is not None:
            break
        if "yaml" in media_type.lower() or name.endswith((".yaml", ".yml")):
            decoded = data.decode("utf-8", errors="replace")
            parsed_text = _params_text(decoded, name)
            if parsed_text is not None:
                text, text_params, text_from = decoded, parsed_text, f"attachment {name}"
    if resolved:
        per_node: dict[str, dict[str, Any]] = {}
        if text_params is not None:  # '/**' shared values (Te, x3_ref, model.*) from the file
            per_node.update(text_params)
        for node, params in resolved.items():
            per_node[f"/{node}"] = {**per_node.get(f"/{node}", {}), **params}
        origin = "resolved parameters in metadata " + ", ".join(resolved_from)
        if text_params is not None:
            origin += f" (over the parameter file in {text_from})"
        return RunConfig(per_node, text, origin, summary)
    if text_params is not None:
        return RunConfig(text_params, text, f"parameter file in {text_from}", summary)
    return RunConfig({}, None, "none", summary)


def read_run_config(directory: str | Path) -> RunConfig:
    """The run configuration stored in a bag (RunConfig.known is False when there is none)."""
    directory = Path(directory)
    try:
        records = bag.read_metadata(directory)
    except bag.BagError as exc:
        raise DataError(str(exc)) from None
    return config_from_records(records, _attachments(directory))


def run_status(records: Mapping[str, Mapping[str, str]], missing: Mapping[str, int],
               samples: int) -> str:
    """The run's status line: the runner's (``hydro_summary``'s ``status_line``: every sample
    of every rig topic accounted for, result.RunResult.status_line); for a bag without one
    (killed before its end, older, the engine's) the samples it lacks between 0 and its last."""
    summary = records.get(SUMMARY_RECORD, {})
    if summary.get("status_line"):
        return summary["status_line"]
    if "hydro_run" in records and not summary:
        return "FAILED: the run did not end (no summary in the bag: killed?)"
    if missing:
        return "DEGRADED: " + "; ".join(f"{topic} lost {n} of {samples} samples"
                                        for topic, n in missing.items())
    return "OK"


# --- raw access (replay, redrive) ------------------------------------------------------------


class RawMessage(NamedTuple):
    """One message of a bag: its CDR bytes, and the message decoded from the bag's schema."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    decoded: Any


def _mcap_files(directory: Path) -> list[Path]:
    try:
        info = yaml.safe_load((directory / bag.METADATA_FILE).read_text(encoding="utf-8"))
        names = info["rosbag2_bagfile_information"]["relative_file_paths"]
        return [directory / Path(name).name for name in names]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return sorted(directory.glob("*.mcap"))


def check_bag(directory: str | Path) -> Path:
    """Return the bag directory, or raise DataError saying in one line why it is no bag."""
    path = Path(directory)
    if not path.exists():
        raise DataError(f"{path}: no such bag")
    if path.is_file() and path.suffix == ".mcap":
        path = path.parent
    if not path.is_dir():
        raise DataError(f"{path}: not a bag directory")
    if not (path / bag.METADATA_FILE).is_file():
        raise DataError(f"{path}: not a rosbag2 bag (no {bag.METADATA_FILE})")
    return path


def iter_raw(directory: str | Path, wanted: Iterable[str] | None = None) -> Iterator[RawMessage]:
    """Yield a bag's messages in log-time order with their CDR bytes and decoded form."""
    path = check_bag(directory)
    names = None if wanted is None else list(wanted)
    files = _mcap_files(path)
    if not files:
        raise DataError(f"{path}: the bag lists no storage file")
    for file in files:
        try:
            stream = file.open("rb")
        except OSError as exc:
            raise DataError(f"{file}: cannot open: {exc.strerror or exc}") from None
        with stream:
            try:
                reader = make_reader(stream, decoder_factories=[DecoderFactory()])
                reader.get_summary()
                for schema, channel, message, decoded in reader.iter_decoded_messages(
                    topics=names, log_time_order=True
                ):
                    yield RawMessage(
                        channel.topic,
                        schema.name if schema is not None else "",
                        message.log_time,
                        message.publish_time,
                        bytes(message.data),
                        decoded,
                    )
            except DataError:
                raise
            except Exception as exc:  # noqa: BLE001 - any decoding failure: a corrupt file
                raise DataError(f"{file}: not a readable MCAP bag ({exc}); run `hydro repair "
                                f"{path}`") from None


def sample_time_ns(message: RawMessage) -> int:
    """Sample time of a message: header.stamp, or Clock.clock, else its log time [ns]."""
    decoded = message.decoded
    stamp = getattr(getattr(decoded, "header", None), "stamp", None)
    if stamp is None:
        stamp = getattr(decoded, "clock", None)
    if stamp is None:
        return message.log_time_ns
    return int(stamp.sec) * convert.NS_PER_S + int(stamp.nanosec)


# --- the run as arrays -----------------------------------------------------------------------


@dataclass(frozen=True)
class RunData:
    """One run, row k = sample k at t_k = k Te; NaN where a topic has no sample k.

    x: truth [x1 Pa, x2 m/s, x3 m] (from /hydro/plant/truth; x1 = effort / S); y: measured
    position; y_velocity, pressure: the ideal-sensor velocity and the measured x1, when
    published; z_hat: estimate [z~1 Pa, z~2 m/s, z3 m]; u: commanded current [A]; u_redrive:
    the command of an open-loop redrive, when the bag is one.
    """

    name: str
    source: str
    te: float
    t: Array
    x: Array
    y: Array
    y_velocity: Array | None
    pressure: Array | None
    z_hat: Array | None
    u: Array | None
    u_redrive: Array | None
    x3_ref: float
    u_max: float | None
    S: float
    config: RunConfig
    guards: Mapping[str, int]
    saturated_samples: int | None
    missing: Mapping[str, int]
    notes: tuple[str, ...]
    has_truth: bool = True
    topic_counts: Mapping[str, int] = field(default_factory=dict)
    controllers: tuple[tuple[str, int, int], ...] = ()  # (node, first k, last k) it drove
    status: str = "OK"  # the run's status line: OK, DEGRADED: ..., FAILED: ... (run_status)

    @property
    def samples(self) -> int:
        return int(self.t.size)

    @property
    def position(self) -> Array:
        """x3: the truth when recorded, else the measurement."""
        return self.x[:, 2] if self.has_truth else self.y

    @property
    def variant(self) -> str | None:
        value = self.config.value(CONTROLLER, "variant")
        return None if value is None else str(value)

    @property
    def state_source(self) -> str | None:
        value = self.config.value(CONTROLLER, "state_source")
        return None if value is None else str(value)

    def applied_current(self) -> Array | None:
        """Current the valve got: u clipped to +-u_max (u when the saturation is off/unknown)."""
        if self.u is None:
            return None
        if not self.u_max:
            return self.u
        return np.clip(self.u, -self.u_max, self.u_max)


def _servo_area(config: RunConfig) -> float:
    value = config.value(PLANT, "model.S")
    return float(value) if value is not None else float(ServoParams().S)


def _te_from_stamps(stamps: Iterable[int]) -> int:
    unique = np.unique(np.fromiter(stamps, dtype=np.int64))
    if unique.size < 2:
        raise DataError("cannot infer Te: fewer than two distinct sample stamps")
    step = int(np.gcd.reduce(np.diff(unique)))
    first = int(unique[0])
    if first % step:
        step = math.gcd(step, first)
    return step


_LOOP_TOPICS: Final = (
    topics.TRUTH,
    topics.POSITION,
    topics.PRESSURE_DIFFERENCE,
    topics.ESTIMATE,
    topics.COMMAND,
    REDRIVE_COMMAND,
)


def _diagnostic_counts(messages: Iterable[Any]) -> dict[str, int]:
    """Last integer value of every diagnostics key that counts guards or saturation."""
    counts: dict[str, int] = {}
    for msg in messages:
        for status in getattr(msg, "status", ()):
            for item in getattr(status, "values", ()):
                key = str(getattr(item, "key", ""))
                if not any(w in key.lower() for w in COUNTER_WORDS):
                    continue
                try:
                    number = float(str(getattr(item, "value", "")))
                except ValueError:
                    continue
                if math.isfinite(number) and number.is_integer():
                    owner = str(getattr(status, "hardware_id", "") or getattr(status, "name", ""))
                    node = _node_key(owner.split(":")[0])
                    counts[f"{_short(node)}_{key}" if node else key] = int(number)
    return counts


def _applied_commands(arbitration: list[tuple[str, Any]], te_ns: int, notes: list[str]
                      ) -> tuple[list[tuple[Any, ...]], tuple[tuple[str, int, int], ...]]:
    """The commands the plant applied, from the controllers' recorded announcements
    (/hydro/controller/state) and the commands in the bag's order: per sample the first of an
    admitted controller, as the plant takes them (hydro_msgs_py.arbitration.replay). A command
    the contract's reader refuses (a non-finite current, which the plant does not apply) is left
    out. A bag without announcements (older, or written from the engine) keeps every command.
    Also returns which controller drove which samples: (node, first k, last k) spans."""
    events: list[arbitration_.Announcement | arbitration_.Command] = []
    # the plant's confirmations, when the bag has them, not the claims anyone can publish
    confirmed = any(t == topics.CONTROLLER_STATE and arbitration_.is_confirmation(m)
                    for t, m in arbitration)
    for topic, m in arbitration:
        if topic == topics.CONTROLLER_STATE and confirmed \
                and not arbitration_.is_confirmation(m):
            continue
        if topic == topics.CONTROLLER_STATE:
            values = {kv.key: kv.value for kv in m.values}
            events.append(arbitration_.Announcement(m.name, m.message,
                                                    arbitration_.announcement_values(values)))
        else:
            try:
                k, u = convert.read_command(m, te_ns)
            except convert.MessageError:
                notes.append(f"{topics.COMMAND}: a command the plant does not apply left out")
                continue
            events.append((m.header.frame_id, k, u))
    applied, refused = arbitration_.replay(events)
    if refused:
        notes.append("commands not applied (not from the active controller): " + ", ".join(
            f"{n} from {sender!r}" for sender, n in sorted(refused.items())))
    spans: list[tuple[str, int, int]] = []
    for k, (_, sender) in sorted(applied.items()):
        if spans and spans[-1][0] == sender:
            spans[-1] = (sender, spans[-1][1], k)
        else:
            spans.append((sender, k, k))
    return [(k, u) for k, (u, _) in sorted(applied.items())], tuple(spans)


def load_bag(
    directory: str | Path, name: str | None = None, x3_ref: float | None = None
) -> RunData:
    """Read a rig bag into a RunData. Raises DataError (one line) for a missing/corrupt bag.

    x3_ref: the reference, when the bag's configuration does not give it (or to override it).
    """
    path = check_bag(directory)
    label = name or path.name
    notes: list[str] = []
    config = read_run_config(path)
    if not config.known:
        notes.append("no run configuration in the bag: Te from the stamps, S and x3_ref defaults")
    else:
        notes.append(f"configuration: {config.origin}")
    by_topic: dict[str, list[Any]] = {t: [] for t in (*_LOOP_TOPICS, DIAGNOSTICS)}
    counts: dict[str, int] = {}
    arbitration: list[tuple[str, Any]] = []  # (topic, message): announcements and commands
    # a rig run under a namespace ('/rig1') stores /rig1/hydro/plant/position, ...: read as the
    # rig's own names
    namespace = bag.read_metadata(path).get("hydro_run", {}).get("namespace", "")
    try:
        for message in bag.read_messages(path):
            topic = message.topic
            if namespace and topic.startswith(namespace + "/"):
                topic = topic.removeprefix(namespace)
            counts[topic] = counts.get(topic, 0) + 1
            if topic in by_topic:
                by_topic[topic].append(message.message)
            if topic in (topics.CONTROLLER_STATE, topics.COMMAND):
                arbitration.append((topic, message.message))
    except bag.BagError as exc:
        raise DataError(str(exc)) from None
    except Exception as exc:  # noqa: BLE001 - a decoder failure means a corrupt bag
        raise DataError(f"{path}: not a readable bag ({type(exc).__name__}: {exc}); run "
                        f"`hydro repair {path}`") from None
    if not any(by_topic[t] for t in _LOOP_TOPICS):
        raise DataError(
            f"{path}: no hydro-rig topics in the bag (found {sorted(counts) or 'none'})"
        )

    te_param = config.value(PLANT, "Te")
    if te_param is not None:
        te_ns = convert.period_ns(float(te_param))
    else:
        stamps = (
            int(m.header.stamp.sec) * convert.NS_PER_S + int(m.header.stamp.nanosec)
            for t in _LOOP_TOPICS
            for m in by_topic[t]
        )
        try:
            te_ns = _te_from_stamps(stamps)
        except DataError as exc:
            raise DataError(f"{path}: {exc}") from None
        notes.append(f"Te = {te_ns} ns inferred from the stamp spacing")
    te = te_ns / convert.NS_PER_S if te_param is None else float(te_param)
    S = _servo_area(config)

    def read_all(topic: str, reader: Any) -> list[tuple[Any, ...]]:
        out: list[tuple[Any, ...]] = []
        for msg in by_topic[topic]:
            try:
                out.append(reader(msg, te_ns))
            except convert.MessageError as exc:
                raise DataError(f"{path}: {topic}: {exc}") from None
        return out

    truth = read_all(topics.TRUTH, convert.read_truth)
    position = read_all(topics.POSITION, convert.read_position)
    pressure = read_all(topics.PRESSURE_DIFFERENCE, convert.read_pressure)
    estimate = read_all(topics.ESTIMATE, convert.read_estimate)
    controllers: tuple[tuple[str, int, int], ...] = ()
    if counts.get(topics.CONTROLLER_STATE):
        command, controllers = _applied_commands(arbitration, te_ns, notes)
    else:
        command = read_all(topics.COMMAND, convert.read_command)
    redrive = read_all(REDRIVE_COMMAND, convert.read_command)
    every = (truth, position, pressure, estimate, command, redrive)
    n = 1 + max(int(r[0]) for rows in every for r in rows)

    missing: dict[str, int] = {}

    def column(rows: list[tuple[Any, ...]], topic: str, width: int | None = None) -> Array:
        shape = (n,) if width is None else (n, width)
        out = np.full(shape, np.nan)
        seen = np.zeros(n, dtype=bool)
        for row in rows:
            k = int(row[0])
            if seen[k]:
                notes.append(f"{topic}: sample {k} recorded twice, the later one kept")
            seen[k] = True
            out[k] = row[1]
        if rows and not seen.all():
            missing[topic] = int(n - seen.sum())
        return out

    has_truth = bool(truth)
    x = np.full((n, 3), np.nan)
    if truth:
        tr = np.full((n, 3), np.nan)
        seen = np.zeros(n, dtype=bool)
        for k, x3, x2, force in truth:
            tr[k] = (force / S, x2, x3)
            seen[k] = True
        if not seen.all():
            missing[topics.TRUTH] = int(n - seen.sum())
        x = tr
    y = column([(k, x3) for k, x3, _ in position], topics.POSITION)
    with_velocity = [(k, x2) for k, _, x2 in position if x2 is not None]
    y_velocity = column(with_velocity, topics.POSITION) if with_velocity else None
    p = column(list(pressure), topics.PRESSURE_DIFFERENCE) if pressure else None
    z = column(list(estimate), topics.ESTIMATE, 3) if estimate else None
    u = column(list(command), topics.COMMAND) if command else None
    u_re = column(list(redrive), REDRIVE_COMMAND) if redrive else None
    if not has_truth:
        notes.append("no truth topic: x3 from the measurement, x2/x1 from the sensors if any")
        x[:, 2] = y
        if y_velocity is not None:
            x[:, 1] = y_velocity
        if p is not None:
            x[:, 0] = p
    for topic, present in (
        (topics.POSITION, bool(position)),
        (topics.ESTIMATE, bool(estimate)),
        (topics.COMMAND, bool(command)),
    ):
        if not present:
            notes.append(f"{topic} is not in the bag")

    ref = x3_ref if x3_ref is not None else config.value(CONTROLLER, "x3_ref")
    if ref is None:
        ref = 0.2
        notes.append("x3_ref unknown: the default 0.2 m is assumed (give --x3-ref)")
    u_max_param = config.value(PLANT, "u_max")
    u_max = float(u_max_param) if u_max_param is not None else None
    if u_max is None:
        notes.append("u_max unknown: time in saturation is not reported")
    saturated = None
    if u is not None and u_max is not None:
        saturated = int(np.count_nonzero(np.clip(u, -u_max, u_max) != u)) if u_max > 0 else 0
    guards = {
        k: v
        for k, v in config.summary.items()
        if any(w in k.lower() for w in COUNTER_WORDS) and k != "saturated_samples"
    }
    guards.update(_diagnostic_counts(by_topic[DIAGNOSTICS]))
    recorded_saturation = config.summary.get("saturated_samples")
    if saturated is None and recorded_saturation is not None:
        saturated = recorded_saturation
        notes.append("time in saturation from the bag's summary record")
    try:
        status = run_status(bag.read_metadata(path), missing, n)
    except bag.BagError as exc:
        raise DataError(str(exc)) from None
    return RunData(
        name=label,
        source=str(path),
        te=te,
        t=np.arange(n, dtype=np.float64) * te,
        x=x,
        y=y,
        y_velocity=y_velocity,
        pressure=p,
        z_hat=z,
        u=u,
        u_redrive=u_re,
        x3_ref=float(ref),
        u_max=u_max,
        S=S,
        config=config,
        guards=guards,
        saturated_samples=saturated,
        missing=missing,
        notes=tuple(dict.fromkeys(notes)),
        has_truth=has_truth,
        topic_counts=counts,
        controllers=controllers,
        status=status,
    )
