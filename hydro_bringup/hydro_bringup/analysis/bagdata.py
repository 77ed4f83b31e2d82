"""A rig run as numpy arrays indexed by sample k, from a bag.

A run recorded by the graph (or written from an engine run by engine_runs.write_engine_bag) is a
rosbag2 directory holding MCAP. :func:`load_bag` reads its topics with the one bag reader
(hydro_msgs_py.bag.read_messages) and the contract's readers (hydro_msgs_py.convert) and aligns
them by sample index k = header.stamp / Te, not by arrival: sample k of every topic lands in
row k, whatever order or delay the messages had. A sample a topic lacks is NaN in that topic's
arrays (and counted in :attr:`RunData.missing`).

Te comes from the run configuration stored in the bag when there is one (run_config, read
from the bag's records exactly), else from the stamps (the greatest common divisor of their
spacing). Whatever cannot be found is inferred where possible and said in
:attr:`RunData.notes`. Truth x1 is effort / S of /hydro/plant/truth (S from the
configuration): within one rounding of the plant's x1 (topics.py), far below anything a report
shows.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from hydro_bringup.analysis.applied_commands import PLANT_SAMPLES, Span, Window, applied_commands
from hydro_bringup.analysis.counters import diagnostic_counters
from hydro_bringup.analysis.run_config import (
    GUARD_COUNTS,
    DataError,
    RunConfig,
    config_from_records,
    config_of,
    read_records,
    read_run_config,
    run_status,
)
from hydro_bringup.closed_loop.engine import CONTROLLER, PLANT
from hydro_msgs_py import bag, convert, topics
from hydro_plant.params import ServoParams

Array = NDArray[np.float64]

REDRIVE_COMMAND: Final = topics.REDRIVE_COMMAND
DIAGNOSTICS: Final = topics.DIAGNOSTICS
_LOOP_TOPICS: Final = (
    topics.TRUTH,
    topics.POSITION,
    topics.PRESSURE_DIFFERENCE,
    topics.ESTIMATE,
    topics.COMMAND,
    REDRIVE_COMMAND,
)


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


def sample_time_ns(message: bag.BagMessage) -> int:
    """Sample time of a message: header.stamp, or Clock.clock, else its log time [ns]."""
    decoded = message.message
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
    def controller(self) -> str:
        """What drove the valve: the composed rig's law plugin ('plugin pi_servo'), else each
        controller node that did, in order, as its law's variant where it is ours (it has a
        'variant' parameter), by its node name otherwise ('/pi_servo_controller')."""
        law = self.config.value(PLANT, "composed.law")
        if law:
            return f"plugin {law}"
        names = list(dict.fromkeys(node for node, _, _ in self.controllers)) \
            or [f"/{CONTROLLER}"]
        return ", ".join(str(self.config.value(n.rpartition("/")[2], "variant") or n)
                         for n in names)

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



@dataclass
class _Recorded:
    """A bag's messages of the loop topics and /diagnostics, by rig name (the namespace taken
    off), the message count of every topic, and the arbitration stream in the bag's order."""

    by_topic: dict[str, list[Any]] = field(
        default_factory=lambda: {t: [] for t in (*_LOOP_TOPICS, DIAGNOSTICS)})
    counts: dict[str, int] = field(default_factory=dict)
    arbitration: list[tuple[str, Any]] = field(default_factory=list)  # (topic, message)
    # (the announcements, the commands and the plant's samples: applied_commands)


def _read_topics(path: Path, namespace: str) -> _Recorded:
    recorded = _Recorded()
    try:
        for message in bag.read_messages(path):
            topic = message.topic
            if namespace and topic.startswith(namespace + "/"):  # a rig run under '/rig1'
                topic = topic.removeprefix(namespace)
            recorded.counts[topic] = recorded.counts.get(topic, 0) + 1
            if topic in recorded.by_topic:
                recorded.by_topic[topic].append(message.message)
            if topic in (topics.CONTROLLER_STATE, topics.COMMAND, *PLANT_SAMPLES):
                recorded.arbitration.append((topic, message.message))
    except bag.BagError as exc:
        raise DataError(str(exc)) from None
    except OSError as exc:
        raise DataError(f"{exc.filename or path}: cannot open: {exc.strerror or exc}") from None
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


def _sample_period(path: Path, config: RunConfig, recorded: _Recorded,
                   notes: list[str]) -> tuple[int, float]:
    """(Te in ns, Te in s): the configuration's, else inferred from the stamps."""
    te_param = config.value(PLANT, "Te")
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


def _servo_area(config: RunConfig) -> float:
    value = config.value(PLANT, "model.S")
    return float(value) if value is not None else float(ServoParams().S)


def _guards(config: RunConfig, diagnostics: list[Any]) -> dict[str, int]:
    """The summary's guard counts and the nodes' event counters, then the last ones on
    /diagnostics."""
    guards = {k: v for k, v in config.summary.items() if k in GUARD_COUNTS}
    guards.update(config.counters)
    guards.update(diagnostic_counters(diagnostics))
    return guards


def load_bag(
    directory: str | Path, name: str | None = None, x3_ref: float | None = None
) -> RunData:
    """Read a rig bag into a RunData. Raises DataError (one line) for a missing/corrupt bag.

    x3_ref: the reference, when the bag's configuration does not give it (or to override it).
    """
    path = check_bag(directory)
    notes: list[str] = []
    records = read_records(path)
    config = config_of(records)
    if not config.known:
        notes.append("no run configuration in the bag: Te from the stamps, S and x3_ref defaults")
    else:
        notes.append(f"configuration: {config.origin}")
    recorded = _read_topics(path, records["run"]["namespace"] if "run" in records else "")
    te_ns, te = _sample_period(path, config, recorded, notes)
    S = _servo_area(config)
    guards = _guards(config, recorded.by_topic[DIAGNOSTICS])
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


__all__ = ["DIAGNOSTICS", "REDRIVE_COMMAND", "Array", "DataError", "RunConfig", "RunData",
           "check_bag", "config_from_records", "load_bag", "read_run_config", "sample_time_ns"]
