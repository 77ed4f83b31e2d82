"""A rig run as numpy arrays indexed by sample k, built from one pass through its bag.

:func:`load_bag` reads the bag once (hydro_msgs_py.bag.read_bag), asks run_config once what
the records say, and builds the arrays, the commands the plant applied and the status here.
docs/analysis.md, "From a bag to arrays", says how samples are placed and what is inferred.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from hydro_bringup.analysis.run_config import (
    GUARD_COUNTS,
    DataError,
    RunConfig,
    config_from_records,
    config_of,
    diagnostic_counters,
    read_run_config,
)
from hydro_bringup.closed_loop.scenario import CONTROLLER, PLANT
from hydro_msgs_py import arbitration as arbitration_
from hydro_msgs_py import bag, convert, topics
from hydro_msgs_py.bag.run_records import RunRecords, decode_records
from hydro_plant.params import ServoParams

Array = NDArray[np.float64]

REDRIVE_COMMAND: Final = topics.REDRIVE_COMMAND
DIAGNOSTICS: Final = topics.DIAGNOSTICS
_LOOP_TOPICS: Final = (topics.TRUTH, topics.POSITION, topics.PRESSURE_DIFFERENCE, topics.ESTIMATE,
                       topics.COMMAND, REDRIVE_COMMAND)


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
    def controller(self) -> str:
        """What drove the valve (RunConfig.drove)."""
        return self.config.drove([node for node, _, _ in self.controllers])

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


# --- the commands the plant applied (the stamp window: docs/safety.md) -------------------

Span = tuple[str, int, int]
"""(controller node, first sample, last sample) it drove."""

PLANT_SAMPLES = (topics.TRUTH, topics.POSITION)
"""The topics whose messages say which sample the plant had published (the bag's order)."""


class Window:
    """The stamp window over a bag, in its order: a command for a sample beyond the plant's
    last in the bag is never applied; with ``ordered`` (the plant refused commands stamped
    ahead: its ``future_commands``), neither is one that came before its sample was
    published. Counts the commands it leaves out by sender."""

    def __init__(self, last_sample: int, ordered: bool) -> None:
        self.last_sample, self.ordered = last_sample, ordered
        self.published = -1  # the latest plant sample seen so far in the bag's order
        self.refused: dict[str, int] = {}

    def seen(self, k: int) -> None:
        """The plant published sample ``k`` (its truth or measurement is next in the bag)."""
        self.published = max(self.published, k)

    def admits(self, sender: str, k: int) -> bool:
        """Whether a command of ``sender`` for sample ``k``, next in the bag, is in the window."""
        if k <= self.last_sample and (not self.ordered or k <= self.published):
            return True
        self.refused[sender] = self.refused.get(sender, 0) + 1
        return False

    def note(self, notes: list[str]) -> None:
        """The commands left out, in the report's notes."""
        if self.refused:
            notes.append("commands not applied (stamped for a sample the plant had not "
                         "measured): " + ", ".join(f"{n} from {sender!r}" for sender, n
                                                  in sorted(self.refused.items())))


def applied_commands(arbitration: list[tuple[str, Any]], te_ns: int, notes: list[str],
                     window: Window | None = None
                     ) -> tuple[list[tuple[Any, ...]], tuple[Span, ...]]:
    """The commands the plant applied, from the controllers' recorded announcements
    (/hydro/controller/state), the commands and the plant's samples (PLANT_SAMPLES) in the
    bag's order: per sample the first of an admitted controller in the stamp window
    (``window``), as the plant takes them (hydro_msgs_py.arbitration.replay). A command the
    contract's reader refuses (a non-finite current, which the plant does not apply) is left
    out. A bag without announcements (older, or written from the engine) keeps every command
    in the window. Also returns which controller drove which samples: (node, first k, last k)
    spans."""
    events: list[arbitration_.Announcement | arbitration_.Command] = []
    # the plant's confirmations, when the bag has them, not the claims anyone can publish
    confirmed = any(t == topics.CONTROLLER_STATE and arbitration_.is_confirmation(m)
                    for t, m in arbitration)
    for topic, m in arbitration:
        if topic in PLANT_SAMPLES:
            if window is not None:
                try:
                    window.seen(convert.sample_index(m.header.stamp, te_ns))
                except convert.MessageError:
                    pass  # not a sample: the topic's own reader says so
            continue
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
            if window is None or window.admits(m.header.frame_id, k):
                events.append((m.header.frame_id, k, u))
    if window is not None:
        window.note(notes)
    applied, refused = arbitration_.replay(events)
    if refused:
        notes.append("commands not applied (not from the active controller): " + ", ".join(
            f"{n} from {sender!r}" for sender, n in sorted(refused.items())))
    spans: list[Span] = []
    for k, (_, sender) in sorted(applied.items()):
        if spans and spans[-1][0] == sender:
            spans[-1] = (sender, spans[-1][1], k)
        else:
            spans.append((sender, k, k))
    return [(k, u) for k, (u, _) in sorted(applied.items())], tuple(spans)


@dataclass
class _Recorded:
    """A bag's messages of the loop topics and /diagnostics, by rig name (the namespace taken
    off), the message count of every topic, and the arbitration stream in the bag's order."""

    by_topic: dict[str, list[Any]] = field(
        default_factory=lambda: {t: [] for t in (*_LOOP_TOPICS, DIAGNOSTICS)})
    counts: dict[str, int] = field(default_factory=dict)
    arbitration: list[tuple[str, Any]] = field(default_factory=list)  # (topic, message)
    # (the announcements, the commands and the plant's samples: applied_commands)


def _read(path: Path) -> tuple[bag.BagView, RunRecords]:
    """The bag's one pass and its schema's records (DataError, one line, if either fails)."""
    try:
        view = bag.read_bag(path)
        return view, decode_records(view.metadata, view.attachments)
    except bag.BagError as exc:
        raise DataError(str(exc)) from None
    except OSError as exc:
        raise DataError(f"{exc.filename or path}: cannot open: {exc.strerror or exc}") from None


def _recorded(path: Path, view: bag.BagView, namespace: str) -> _Recorded:
    recorded = _Recorded()
    arbitration = (topics.CONTROLLER_STATE, topics.COMMAND, *PLANT_SAMPLES)
    for message in view.messages:
        topic = message.topic
        if namespace and topic.startswith(namespace + "/"):  # a rig run under '/rig1'
            topic = topic.removeprefix(namespace)
        recorded.counts[topic] = recorded.counts.get(topic, 0) + 1
        if topic in recorded.by_topic:
            recorded.by_topic[topic].append(message.message)
        if topic in arbitration:
            recorded.arbitration.append((topic, message.message))
    if not any(recorded.by_topic[t] for t in _LOOP_TOPICS):
        raise DataError(
            f"{path}: no hydro-rig topics in the bag (found {sorted(recorded.counts) or 'none'})"
        )
    return recorded


def _te_from_stamps(stamps: Iterable[int]) -> int:
    unique = np.unique(np.fromiter(stamps, dtype=np.int64))
    if unique.size < 2:
        raise DataError("cannot infer Te: fewer than two distinct sample stamps")
    step = int(np.gcd.reduce(np.diff(unique)))
    first = int(unique[0])
    if first % step:
        step = math.gcd(step, first)
    return step


def _sample_period(path: Path, te_param: Any, recorded: _Recorded,
                   notes: list[str]) -> tuple[int, float]:
    """(Te in ns, Te in s): the configuration's ``te_param``, else inferred from the stamps."""
    if te_param is not None:
        return convert.period_ns(float(te_param)), float(te_param)
    stamps = (
        int(m.header.stamp.sec) * convert.NS_PER_S + int(m.header.stamp.nanosec)
        for t in _LOOP_TOPICS
        for m in recorded.by_topic[t]
    )
    try:
        te_ns = _te_from_stamps(stamps)
    except DataError as exc:
        raise DataError(f"{path}: {exc}") from None
    notes.append(f"Te = {te_ns} ns inferred from the stamp spacing")
    return te_ns, te_ns / convert.NS_PER_S


Rows = list[tuple[Any, ...]]


def _rows(path: Path, recorded: _Recorded, te_ns: int, notes: list[str], forged: bool
          ) -> tuple[dict[str, Rows], tuple[Span, ...]]:
    """Each loop topic's messages through the contract's reader: (k, values...) rows, none
    beyond the plant's last sample (its truth or measurement); the commands those the plant
    applied (applied_commands: in the stamp window, in the bag's order too where the plant
    refused commands stamped ahead, ``forged``; of the active controller when the bag has
    announcements)."""

    def read_all(topic: str, reader: Callable[[Any, int], tuple[Any, ...]]) -> Rows:
        out: Rows = []
        for msg in recorded.by_topic[topic]:
            try:
                out.append(reader(msg, te_ns))
            except convert.MessageError as exc:
                raise DataError(f"{path}: {topic}: {exc}") from None
        return out

    rows = {
        topics.TRUTH: read_all(topics.TRUTH, convert.read_truth),
        topics.POSITION: read_all(topics.POSITION, convert.read_position),
        topics.PRESSURE_DIFFERENCE: read_all(topics.PRESSURE_DIFFERENCE, convert.read_pressure),
        topics.ESTIMATE: read_all(topics.ESTIMATE, convert.read_estimate),
        REDRIVE_COMMAND: read_all(REDRIVE_COMMAND, convert.read_command),
    }
    plant = [int(r[0]) for t in PLANT_SAMPLES for r in rows[t]]
    last = max(plant) if plant else max(
        (int(r[0]) for t in rows for r in rows[t]), default=-1)
    for topic in (topics.PRESSURE_DIFFERENCE, topics.ESTIMATE, REDRIVE_COMMAND):
        beyond = sum(int(r[0]) > last for r in rows[topic])
        if beyond:
            notes.append(f"{topic}: {beyond} messages stamped beyond the plant's last sample "
                         f"{last} left out")
            rows[topic] = [r for r in rows[topic] if int(r[0]) <= last]
    window = Window(last if plant else 2**62, forged)
    controllers: tuple[Span, ...] = ()
    if recorded.counts.get(topics.CONTROLLER_STATE):
        rows[topics.COMMAND], controllers = applied_commands(recorded.arbitration, te_ns, notes,
                                                             window)
    else:
        commands = []
        for topic, msg in recorded.arbitration:
            if topic in PLANT_SAMPLES:
                stamp = msg.header.stamp
                window.seen((int(stamp.sec) * convert.NS_PER_S + int(stamp.nanosec)) // te_ns)
            elif topic == topics.COMMAND:
                try:
                    k, u = convert.read_command(msg, te_ns)
                except convert.MessageError as exc:
                    raise DataError(f"{path}: {topics.COMMAND}: {exc}") from None
                if window.admits(msg.header.frame_id, k):
                    commands.append((k, u))
        window.note(notes)
        rows[topics.COMMAND] = commands
    return rows, controllers


class _Columns:
    """Rows -> arrays of n samples, NaN where a topic lacks one; what each topic lacks."""

    def __init__(self, n: int, notes: list[str]) -> None:
        self.n, self.notes = n, notes
        self.missing: dict[str, int] = {}

    def __call__(self, rows: Rows, topic: str, width: int | None = None) -> Array:
        n = self.n
        out = np.full((n,) if width is None else (n, width), np.nan)
        seen = np.zeros(n, dtype=bool)
        for row in rows:
            k = int(row[0])
            if seen[k]:
                self.notes.append(f"{topic}: sample {k} recorded twice, the later one kept")
            seen[k] = True
            out[k] = row[1]
        if rows and not seen.all():
            self.missing[topic] = int(n - seen.sum())
        return out

    def truth(self, rows: Rows, S: float) -> Array:
        """x = [x1 = effort / S, x2, x3] of /hydro/plant/truth."""
        x = np.full((self.n, 3), np.nan)
        seen = np.zeros(self.n, dtype=bool)
        for k, x3, x2, force in rows:
            x[k] = (force / S, x2, x3)
            seen[k] = True
        if not seen.all():
            self.missing[topics.TRUTH] = int(self.n - seen.sum())
        return x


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


def load_bag(
    directory: str | Path, name: str | None = None, x3_ref: float | None = None
) -> RunData:
    """Read a rig bag into a RunData, in one pass through it.

    Args:
        directory: the bag directory (or its .mcap file).
        name: the run's name (default: the directory's).
        x3_ref: the reference, when the bag's configuration does not give it (or to override).

    Returns:
        The run; what was inferred or is missing is in its notes.

    Raises:
        DataError: one line, for a missing, unreadable, corrupt or foreign bag.
    """
    path = check_bag(directory)
    view, records = _read(path)
    recorded = _recorded(path, view, records["run"]["namespace"] if "run" in records else "")
    diagnostics = recorded.by_topic[DIAGNOSTICS]
    # what the records say, in one go: the configuration, the rig nodes' parameters, counters
    config = config_of(records)
    plant, controller = config.node(PLANT), config.node(CONTROLLER)
    counters = diagnostic_counters(diagnostics)
    notes = [f"configuration: {config.origin}" if config.per_node else
             "no run configuration in the bag: Te from the stamps, S and x3_ref defaults"]
    te_ns, te = _sample_period(path, plant.get("Te"), recorded, notes)
    S = float(plant["model.S"]) if plant.get("model.S") is not None else float(ServoParams().S)
    # the summary's guard counts and the nodes' event counters, then the last on /diagnostics
    guards = {k: v for k, v in config.summary.items() if k in GUARD_COUNTS}
    guards.update(config.counters)
    guards.update(counters)
    rows, controllers = _rows(path, recorded, te_ns, notes,
                              guards.get("plant_future_commands", 0) > 0)
    n = 1 + max(int(r[0]) for topic_rows in rows.values() for r in topic_rows)

    column = _Columns(n, notes)
    truth, position = rows[topics.TRUTH], rows[topics.POSITION]
    pressure, estimate = rows[topics.PRESSURE_DIFFERENCE], rows[topics.ESTIMATE]
    command, redrive = rows[topics.COMMAND], rows[REDRIVE_COMMAND]
    x = column.truth(truth, S) if truth else np.full((n, 3), np.nan)
    y = column([(k, x3) for k, x3, _ in position], topics.POSITION)
    with_velocity = [(k, x2) for k, _, x2 in position if x2 is not None]
    y_velocity = column(with_velocity, topics.POSITION) if with_velocity else None
    p = column(pressure, topics.PRESSURE_DIFFERENCE) if pressure else None
    z = column(estimate, topics.ESTIMATE, 3) if estimate else None
    u = column(command, topics.COMMAND) if command else None
    u_re = column(redrive, REDRIVE_COMMAND) if redrive else None
    if not truth:
        notes.append("no truth topic: x3 from the measurement, x2/x1 from the sensors if any")
        x[:, 2] = y
        if y_velocity is not None:
            x[:, 1] = y_velocity
        if p is not None:
            x[:, 0] = p
    for topic, present in ((topics.POSITION, position), (topics.ESTIMATE, estimate),
                           (topics.COMMAND, command)):
        if not present:
            notes.append(f"{topic} is not in the bag")

    ref = x3_ref if x3_ref is not None else controller.get("x3_ref")
    if ref is None:
        ref = 0.2
        notes.append("x3_ref unknown: the default 0.2 m is assumed (give --x3-ref)")
    u_max_param = plant.get("u_max")
    u_max = float(u_max_param) if u_max_param is not None else None
    if u_max is None:
        notes.append("u_max unknown: time in saturation is not reported")
    saturated = None
    if u is not None and u_max is not None:
        saturated = int(np.count_nonzero(np.clip(u, -u_max, u_max) != u)) if u_max > 0 else 0
    recorded_saturation = config.summary.get("saturated_samples")
    if saturated is None and recorded_saturation is not None:
        saturated = recorded_saturation
        notes.append("time in saturation from the bag's summary record")
    return RunData(
        name=name or path.name,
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
        missing=column.missing,
        notes=tuple(dict.fromkeys(notes)),
        has_truth=bool(truth),
        topic_counts=recorded.counts,
        controllers=controllers,
        status=run_status(records, column.missing, n),
    )


__all__ = ["DIAGNOSTICS", "PLANT_SAMPLES", "REDRIVE_COMMAND", "Array", "DataError", "RunConfig",
           "RunData", "Span", "Window", "applied_commands", "check_bag", "config_from_records",
           "load_bag", "read_run_config", "run_status"]
