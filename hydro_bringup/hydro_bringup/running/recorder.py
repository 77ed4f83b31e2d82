"""A minimal recorder node 'hydro_recorder': raw subscriptions into a rosbag2/MCAP BagWriter.

It records the CDR bytes as they came, keeps a window of x3 and u for the run's summary and the
last /diagnostics report of every node. Log times and what is deterministic: docs/design.md,
"Decisions" (9); under a rig namespace: docs/interfaces.md, "Namespaced rigs".
"""

from __future__ import annotations

import time
from collections.abc import Callable, Collection, Mapping
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from rclpy.qos import qos_profile_parameter_events
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState

from hydro_bringup.analysis.metrics import RunningMetrics
from hydro_bringup.rig.ledger import SampleLedger
from hydro_bringup.rig.plan import RECORDER
from hydro_bringup.rig.verdict import WINDOW
from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.arbitration import CONFIRMED_PREFIX, is_confirmation
from hydro_msgs_py.bag import BagError, BagWriter
from hydro_msgs_py.qos import LOCKSTEP, qos_for, recording_qos
from hydro_node_common import (
    CONTROLLER_STATE_QOS,
    DIAGNOSTICS,
    DIAGNOSTICS_QOS,
    FINAL_KEY,
    Arbitration,
    Counters,
    endpoint_nodes,
    status_values,
)

NODE_NAME = RECORDER
PARAMETER_EVENTS = "/parameter_events"
KEEP_REFUSED = 100_000  # commands kept per unannounced sender, in case its 'active' comes late
MESSAGE_CLASSES: dict[str, type] = {
    "sensor_msgs/msg/JointState": JointState,
    "sensor_msgs/msg/FluidPressure": FluidPressure,
    "rosgraph_msgs/msg/Clock": Clock,
}


class SampleWindow:
    """x3_k, u_k and their monotonic receive times for the last ``capacity`` samples, in numpy
    ring buffers: constant memory whatever the run's length. A sample leaves the window when a
    sample ``capacity`` later takes its slot; ``evicted(k, x3, u)`` then gets it if it has an x3,
    with the current held over it (the plant's rule: the last command, 0 before the first) if
    it has none."""

    def __init__(self, capacity: int, evicted: Callable[[int, float, float], None]) -> None:
        self.capacity = max(1, capacity)
        self.k = np.full(self.capacity, -1, dtype=np.int64)  # the sample in each slot
        self.x3 = np.zeros(self.capacity)
        self.u = np.zeros(self.capacity)
        self.t_x3 = np.full(self.capacity, np.nan)  # NaN: no receive time (fallback decode)
        self.t_u = np.full(self.capacity, np.nan)
        self.has_x3 = np.zeros(self.capacity, dtype=bool)
        self.has_u = np.zeros(self.capacity, dtype=bool)
        self.u_held = 0.0  # the current held at the window's start (of the evicted samples)
        self.evicted_count = 0
        self.too_old = 0  # values that came for a sample that had left the window
        self._evicted = evicted

    def _slot(self, k: int) -> int | None:
        i = k % self.capacity
        old = int(self.k[i])
        if old == k:
            return i
        if old > k:
            self.too_old += 1
            return None
        if old >= 0:
            if self.has_u[i]:
                self.u_held = float(self.u[i])
            if self.has_x3[i]:
                self._evicted(old, float(self.x3[i]), self.u_held)
            self.evicted_count += 1
        self.k[i] = k
        self.has_x3[i] = self.has_u[i] = False
        self.t_x3[i] = self.t_u[i] = np.nan
        return i

    def put_x3(self, k: int, value: float, received: float | None = None) -> None:
        """Sample k's position (the last one wins) and its receive time."""
        i = self._slot(k)
        if i is not None:
            self.x3[i], self.has_x3[i] = value, True
            if received is not None:
                self.t_x3[i] = received

    def put_u(self, k: int, value: float, received: float | None = None) -> None:
        """Sample k's current: the first one only (what the plant applies)."""
        i = self._slot(k)
        if i is not None and not self.has_u[i]:
            self.u[i], self.has_u[i] = value, True
            if received is not None:
                self.t_u[i] = received

    def holds_u(self, k: int) -> bool:
        i = k % self.capacity
        return bool(self.k[i] == k and self.has_u[i])

    def retained(self) -> np.ndarray:
        """The slots of the samples in the window, in sample order."""
        slots = np.flatnonzero(self.k >= 0)
        return slots[np.argsort(self.k[slots], kind="stable")]


class Recorder(Node):
    """Records ``topic_types`` (topic -> type name) into ``writer`` (None: count and track only);
    ``samples``: the run's sample count, for which the x3 and u tracks are preallocated."""

    def __init__(
        self,
        writer: BagWriter | None,
        topic_types: Mapping[str, str],
        timing: str,
        te: float,
        *,
        context: Any = None,
        node_name: str = NODE_NAME,
        samples: int = 0,
        namespace: str = "",
        window: int = WINDOW,
        x3_ref: float = 0.0,
        tapped: Collection[str] = (),
        live: Callable[[str, bytes, int], None] | None = None,
    ) -> None:
        super().__init__(node_name, context=context, namespace=namespace,
                         start_parameter_services=False,
                         automatically_declare_parameters_from_overrides=False)
        self.namespace = topics.check_namespace(namespace)
        self.writer = writer
        self.timing = timing
        self.te_ns = convert.period_ns(te)
        self.counts: dict[str, int] = dict.fromkeys(topic_types, 0)
        self.ledgers = {topic: SampleLedger() for topic in topic_types}
        """Per rig topic, the samples k recorded (ledger.py: what the run's verdict checks)."""
        self.x3_topic = topics.TRUTH if topics.TRUTH in self.counts else topics.POSITION
        """Where x3 and the progress come from: the truth (every sample), else the position."""
        self._x3_layouts = ((cdr.TRUTH,) if self.x3_topic == topics.TRUTH
                            else (cdr.POSITION, cdr.POSITION_VELOCITY))
        # x3 and u of sample k, with the monotonic receive times: the loop latency as the
        # recorder sees it (measurement published -> command published, plus delivery)
        self.window = SampleWindow(min(samples + 1, window), self._evicted)
        self.summary: RunningMetrics | None = None  # a run longer than the window: its summary
        self._summary_args = (samples, te)
        self.x3_ref = x3_ref  # the summary's reference (metrics.RunningMetrics)
        self.evicted_contiguous = 0  # samples 0, 1, ... that left the window with an x3
        self.newest_sample = -1  # the latest k of an x3: where simulated time is
        self.reports: dict[str, DiagnosticStatus] = {}
        self.finals: set[str] = set()  # nodes that have sent their final report
        self.errors: list[str] = []
        self.bag_error: str | None = None  # the write that failed (a full disk): the run ends
        self.announced: dict[str, str] = {}  # controller -> the state it last announced
        self.announced_states: dict[str, set[str]] = {}  # controller -> every state it announced
        self.confirmed: dict[str, dict[str, str]] = {}  # confirmer -> controller -> state
        self.first_at: float | None = None  # monotonic time of the first sample (x3_topic)
        self.last_at: float | None = None
        self.subscriptions_by_topic = {}
        self.live = live
        """Gets (topic, CDR bytes, stamp) of every rig message recorded: the live view's tap
        (hydro_bringup.live.server.LiveServer.offer, which never waits)."""
        self.sinks: dict[str, Callable[[bytes], None]] = {}
        """The ``tapped`` topics' callbacks: the nodes in this process hand them what they
        publish (RigNode.taps), instead of a subscription."""
        for topic, type_name in topic_types.items():
            name = topics.namespaced(topic, self.namespace)
            if writer is not None:
                writer.add_topic(name, type_name, [qos_for(topic, timing)])
            if topic in tapped:
                self.sinks[topic] = self._callback(topic, name)
                continue
            self.subscriptions_by_topic[topic] = self.create_subscription(
                MESSAGE_CLASSES[type_name], name, self._callback(topic, name),
                recording_qos(topic, timing), raw=True)
        # u_k as the plant takes it: the first command of an admitted controller
        # (fed by the recorder's own subscription to the announcements, below)
        self.arbitration = Arbitration(
            self, Counters(self, Arbitration.COUNTERS), self._command, keep=KEEP_REFUSED,
            topic=None)
        self.last_stamp_ns = 0  # latest sample time seen: the log time of event topics
        self.event_counts: dict[str, int] = {DIAGNOSTICS: 0, PARAMETER_EVENTS: 0,
                                             topics.CONTROLLER_STATE: 0}
        for topic, type_name, msg_type, qos in (
            (topics.CONTROLLER_STATE, "diagnostic_msgs/msg/DiagnosticStatus", DiagnosticStatus,
             CONTROLLER_STATE_QOS),
            (DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", DiagnosticArray,
             DIAGNOSTICS_QOS),
            (PARAMETER_EVENTS, "rcl_interfaces/msg/ParameterEvent", ParameterEvent,
             qos_profile_parameter_events),
        ):
            name = topics.namespaced(topic, self.namespace) if topic != PARAMETER_EVENTS \
                else topic
            if writer is not None:
                writer.add_topic(name, type_name, [qos])
            self.create_subscription(msg_type, name, self._event_callback(topic, name), qos,
                                     raw=True)

    def _callback(self, topic: str, name: str) -> Any:
        """The callback of rig topic ``topic``, subscribed and recorded as ``name``."""
        sim_time = self.timing == LOCKSTEP
        counts, writer, te_ns = self.counts, self.writer, self.te_ns
        ledger = self.ledgers[topic]
        x3_topic = self.x3_topic
        track = {x3_topic: self._track_x3, topics.COMMAND: self._track_command}.get(topic)
        first = topic == x3_topic  # times the run: on every sample, dropped or not
        live = self.live

        def on_message(data: bytes) -> None:  # one argument: EventsExecutor's requirement
            counts[topic] += 1
            stamp = cdr.stamp_ns(data) if len(data) >= 12 else -1  # -1: no stamp in it
            k, rest = divmod(stamp, te_ns)
            if k == ledger.next and not rest:  # SampleLedger.add's usual case, inline
                ledger.next = k + 1
            elif not rest and k >= 0:
                ledger.add(k)
            if writer is not None:
                log_ns = max(stamp, 0) if sim_time else self.get_clock().now().nanoseconds
                if log_ns > self.last_stamp_ns:
                    self.last_stamp_ns = log_ns
                try:
                    writer.write(name, data, log_ns)
                except BagError as exc:
                    self._bag_failed(exc)
            if track is not None:
                track(data)
            if live is not None:
                live(topic, data, stamp)
            if first:
                now = time.monotonic()
                if self.first_at is None:
                    self.first_at = now
                self.last_at = now

        return on_message

    def _event_callback(self, topic: str, name: str) -> Any:
        """The callback of event topic ``topic``, subscribed and recorded as ``name``."""
        sim_time = self.timing == LOCKSTEP

        def on_event(data: bytes) -> None:
            if topic == PARAMETER_EVENTS and not self._own_event(data):
                return
            self.event_counts[topic] += 1
            if self.writer is not None:
                log_ns = self.last_stamp_ns if sim_time else self.get_clock().now().nanoseconds
                try:
                    self.writer.write(name, data, log_ns)
                except BagError as exc:
                    self._bag_failed(exc)
            if topic == DIAGNOSTICS:
                self._on_diagnostics(deserialize_message(data, DiagnosticArray))
            elif topic == topics.CONTROLLER_STATE:
                status = deserialize_message(data, DiagnosticStatus)
                self._on_state(status)
                self.arbitration.on_state(status)

        return on_event

    def _bag_failed(self, exc: BagError) -> None:
        """The bag refused a write (BagWriter closed it at its last complete chunk): the first
        reason is kept for the runner's checks (watch.py), which end the run."""
        if self.bag_error is None:
            self.bag_error = str(exc)

    def _own_event(self, data: bytes) -> bool:
        """A parameter event of a node in this recorder's namespace (not of another rig's)."""
        node = deserialize_message(data, ParameterEvent).node
        return bool(node.rsplit("/", 1)[0] == self.namespace)

    def _sample(self, stamp: int) -> int | None:
        k, rest = divmod(stamp, self.te_ns)
        return None if rest or k < 0 else k

    def _track_x3(self, data: bytes) -> None:
        for layout in self._x3_layouts:  # the graph's own layouts: a few us less per sample
            got = layout.decode(data, self.te_ns)
            if got is not None:
                self.window.put_x3(got[0], got[1][0], time.monotonic())
                self.newest_sample = max(self.newest_sample, got[0])
                return
        stamp, _, position, _, _ = cdr.joint_state_cdr(data)
        k = self._sample(stamp)
        if k is not None and len(position) >= 1:
            self.window.put_x3(k, position[0])
            self.newest_sample = max(self.newest_sample, k)

    def _track_command(self, data: bytes) -> None:
        got = cdr.read_command(data, self.te_ns)
        if got is not None:
            if self.arbitration.admit(*got):
                self._command(got[1], got[2], time.monotonic())
            return
        stamp, _, _, _, effort = cdr.joint_state_cdr(data)
        k = self._sample(stamp)
        if k is not None and len(effort) == 1 and self.arbitration.admit(
                cdr.frame_id(data) or "", k, effort[0]):
            self._command(k, effort[0], None)

    def _command(self, k: int, u: float, received: float | None) -> None:
        """The current the plant applies at sample k: the first admitted command (``received``:
        when it arrived; None: not timed, a message of another layout)."""
        if not self.window.holds_u(k):
            self.window.put_u(k, u, received)

    def _on_state(self, status: DiagnosticStatus) -> None:
        """A controller's announcement, or a confirmation of one (arbitration.CONFIRMED_PREFIX)."""
        if is_confirmation(status):
            confirmer = status.hardware_id.removeprefix(CONFIRMED_PREFIX)
            self.confirmed.setdefault(confirmer, {})[status.name] = status.message
        else:
            self.announced[status.name] = status.message
            self.announced_states.setdefault(status.name, set()).add(status.message)

    def unheard(self) -> list[str]:
        """The controllers whose own announcements have not all reached the recorder yet,
        while they still publish on the announcements' topic (transient local: their history
        comes on its own once matched): each state the plant confirmed of a controller, and
        any announcement of one whose commands the recorder has seen. Fully qualified names,
        sorted; empty when the bag has every announcement it can get."""
        wanted: dict[str, set[str]] = {}
        for states in self.confirmed.values():
            for controller, state in states.items():
                wanted.setdefault(controller, set()).add(state)
        for sender in self.arbitration.refused:
            wanted.setdefault(sender, set())
        if not wanted:
            return []
        name = topics.namespaced(topics.CONTROLLER_STATE, self.namespace)
        publishing = set(endpoint_nodes(self.get_publishers_info_by_topic(name)))
        return sorted(c for c, states in wanted.items() if c in publishing and (
            not self.announced_states.get(c) or not states <= self.announced_states[c]))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            name = status.hardware_id or status.name
            self.reports[name] = status
            if status_values(status).get(FINAL_KEY) == "true":
                self.finals.add(name)
            if status.level == DiagnosticStatus.ERROR and status.message not in self.errors:
                self.errors.append(f"{status.hardware_id}: {status.message}")

    def last_reports(self) -> dict[str, dict[str, str]]:
        """Node name -> its last report's values (with 'level' and 'message' added)."""
        out = {}
        for name, s in self.reports.items():
            level = int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else s.level
            out[name] = {**status_values(s), "level": str(level), "message": s.message}
        return out

    def latency_s(self) -> dict[str, float]:
        """p50, p99 and max of (command k received - x3 k received) [s] over the samples in the
        window; empty if none."""
        w = self.window
        lat = w.t_u - w.t_x3
        lat = lat[~np.isnan(lat)]  # the samples with both receive times
        if not lat.size:
            return {}
        return {"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                "max": float(lat.max())}

    def _evicted(self, k: int, x3: float, u: float) -> None:
        if k == self.evicted_contiguous:
            self.evicted_contiguous += 1
        if self.summary is None:
            samples, te = self._summary_args
            self.summary = RunningMetrics(samples, self.x3_ref, te)
        self.summary.add(k, x3, u)

    def series(self, samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(k, x3_k, u_k) for the samples k < ``samples`` the window has x3 of, in order; u_k
        is the command of sample k, or the one held over it (the plant's rule: the last
        command, 0 before the first) where there is none (a dropped or lost sample)."""
        w = self.window
        slots = w.retained()
        slots = slots[w.has_x3[slots] & (w.k[slots] < samples)]
        ks = w.k[slots].copy()
        has_u, u_k = w.has_u[slots], w.u[slots]
        # position (in ks) of the last sample up to each one that has a command; -1: none yet
        last = np.maximum.accumulate(np.where(has_u, np.arange(ks.size), -1))
        u = np.where(last >= 0, u_k[np.maximum(last, 0)], w.u_held)
        return ks, w.x3[slots].copy(), u
