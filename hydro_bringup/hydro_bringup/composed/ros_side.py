"""The ROS side of a composed run (:class:`RosSide`): the faces in one rclpy Context, spun in a
thread of the rig process, the monitor, the switches the controllers ask for, and the plant
face's intake of the command topic; docs/design.md, "The composed rig".
"""

from __future__ import annotations

import functools
import io
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT
from hydro_bringup.composed.controller_state import Recorder, StateTopic
from hydro_bringup.composed.intake import CommandIntake
from hydro_bringup.composed.node_faces import (
    MONITOR_RATE,
    ControllerFace,
    Face,
    Sample,
    monitor,
)
from hydro_bringup.rig.lock import RigLock
from hydro_msgs_py import convert, topics
from hydro_msgs_py.qos import REALTIME
from hydro_node_common.overrides import rig_specs

SPIN_S = 0.05  # the ROS thread looks at the stop request this often
PLANT_TOPICS = (topics.TRUTH, topics.POSITION, topics.PRESSURE_DIFFERENCE, topics.CLOCK)

Reports = Callable[[str], Mapping[str, Any]]
"""node name -> its counters now (the loop's, for that node)."""


class RosSide:
    """The faces of one composed run, in one rclpy Context spun in a thread of the rig process.

    The loop's thread never waits for it: it hands over the newest sample (:attr:`latest`, one
    reference swapped per block) and picks up a requested switch between blocks
    (:meth:`take_switch`). In lockstep a timer of the ROS thread publishes the monitor; in
    realtime the loop's thread does, after a tick's samples (:meth:`monitor_due`), so that a
    ROS thread publishing at the monitor rate does not hold the interpreter when a tick
    begins. Before any node exists the rig claims its node names on its domain (rig.lock).
    """

    def __init__(self, config: Path, overrides: Mapping[str, Mapping[str, Any]],
                 standby: Sequence[str], recorded: Sequence[str], timing: str, te: float,
                 S: float, ideal: bool, reports: Reports, context: Context | None = None,
                 record: Recorder | None = None) -> None:
        """``overrides``: node -> the parameters the runner sets on top of the file;
        ``record``: gets the messages for the bag that no block holds (bag_blocks.EventLog)."""
        self._record = record
        self.timing, self.te_ns, self.S, self.ideal = timing, convert.period_ns(te), S, ideal
        self._owns_context = context is None
        self.context = context if context is not None else Context()
        if self._owns_context:
            rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.latest: Sample | None = None
        self._monitored = -1  # the last sample the monitor published
        self._switch: ControllerFace | None = None
        self._lock: RigLock | None = RigLock(
            self.context.get_domain_id(), "", [PLANT, OBSERVER, CONTROLLER, *standby],
            str(config))
        self.nodes: list[Face] = []
        self._executor: Executor | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        try:
            self._lock.acquire()
            self._start_nodes(config, overrides, standby, recorded, reports)
        except BaseException:
            self.close()
            raise

    def _start_nodes(self, config: Path, overrides: Mapping[str, Mapping[str, Any]],
                     standby: Sequence[str], recorded: Sequence[str], reports: Reports) -> None:
        specs = rig_specs()
        cli = ["--ros-args", "--params-file", str(config)]

        def given(node: str, extra: Mapping[str, Any] = {}) -> list[Parameter]:
            declared = {s.name for s in specs[node]}
            values = {**overrides.get(node, {}), **extra}
            return [Parameter(k, value=v) for k, v in values.items() if k in declared]

        record = self._record
        self.plant = Face(PLANT, specs[PLANT], functools.partial(reports, PLANT),
                          context=self.context,
                          cli_args=cli, overrides=given(PLANT), record=record)
        self.plant.add_publishers([t for t in PLANT_TOPICS if t in recorded], self.timing)
        self.observer = Face(OBSERVER, specs[OBSERVER], functools.partial(reports, OBSERVER),
                             context=self.context, cli_args=cli, overrides=given(OBSERVER),
                             record=record)
        self.observer.add_publishers([topics.ESTIMATE], self.timing)
        self.nodes = [self.plant, self.observer]
        self.states = StateTopic(self.plant, record)
        self.controllers: dict[str, ControllerFace] = {}
        for name in (CONTROLLER, *standby):  # a standby's overrides start it inactive
            face = ControllerFace(name, specs[CONTROLLER], functools.partial(reports, name),
                                  self._on_active, self.states, context=self.context, cli_args=cli,
                                  overrides=given(CONTROLLER, overrides.get(name, {})),
                                  record=record)
            face.add_publishers([topics.COMMAND], self.timing)
            self.controllers[face.get_fully_qualified_name()] = face
            self.nodes.append(face)
        self.intake = CommandIntake(self.plant, self.controllers, self.te_ns, self.timing,
                                    None if record is None else functools.partial(
                                        record, topics.COMMAND),
                                    lambda: None if self.latest is None else self.latest.k)
        self.monitor_period = 1.0 / float(self.plant.values.get(MONITOR_RATE, 1000.0))
        self._next_monitor = 0.0
        if self.timing != REALTIME:
            self.plant.create_timer(self.monitor_period, self._monitor,
                                    clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._executor = _executor(self.context)
        for node in self.nodes:
            self._executor.add_node(node)

    def start(self) -> None:
        """Spin the faces in a thread (started by the caller's thread: it inherits its
        scheduling policy)."""
        if self._executor is not None and self._thread is None:
            self._thread = threading.Thread(target=self._spin, name="hydro-composed-ros",
                                            daemon=True)
            self._thread.start()

    def _spin(self) -> None:
        executor = self._executor
        assert executor is not None
        try:
            while not self._stopping.is_set():
                executor.spin_once(timeout_sec=SPIN_S)
        except Exception:  # the context shut down under it: the run is ending
            pass

    def _on_active(self, face: ControllerFace) -> None:
        self._switch = face

    def take_switch(self) -> ControllerFace | None:
        """The controller activated since the last call (None: no switch)."""
        face, self._switch = self._switch, None
        return face

    def confirm(self, sender: str, k: int) -> None:
        """The plant face's confirmations before sample ``k``
        (controller_state.StateTopic.confirm)."""
        self.states.confirm(self.controllers, sender, k)

    @property
    def active(self) -> ControllerFace | None:
        """The controller whose law the loop runs (the last one activated and still active)."""
        return next((c for c in self.controllers.values() if c.active), None)

    def monitor_due(self, now: float) -> None:
        """Realtime: publish the monitor if its period has passed at ``now`` (monotonic s)."""
        if now >= self._next_monitor:
            self._next_monitor = max(self._next_monitor + self.monitor_period, now)
            self._monitor()

    def _monitor(self) -> None:
        sample = self.latest
        if sample is not None and sample.k != self._monitored:  # each sample once at most
            self._monitored = sample.k
            monitor(self.plant, self.observer, self.active, sample, self.te_ns, self.S,
                    self.ideal, self.timing)

    def statuses(self) -> dict[str, dict[str, str]]:
        """Each face's status now: its level (as an integer) and message, the keys the graph's
        recorder adds to a node's last report."""
        return {node.get_name(): {"level": str(_level(node.diagnostics.level)),
                                  "message": node.diagnostics.message} for node in self.nodes}

    def parameters(self) -> dict[str, dict[str, Any]]:
        """Each face's declared parameter values."""
        return {node.get_name(): dict(node.values) for node in self.nodes}

    def close(self) -> None:
        """The faces' final reports, then everything down (the rig's names released)."""
        try:
            for node in self.nodes:
                node.diagnostics.publish(final=True)
            self._stopping.set()  # the spinning thread ends within SPIN_S, then the executor
            if self._thread is not None:
                self._thread.join()
            if self._executor is not None:
                self._executor.shutdown()
            intake = getattr(self, "intake", None)  # None: the nodes failed to start
            if intake is not None:
                intake.close()
            for node in self.nodes:
                node.destroy_node()
            self.nodes = []
        finally:
            if self._owns_context:
                rclpy.try_shutdown(context=self.context)
            if self._lock is not None:
                self._lock.release()
                self._lock = None


def _executor(context: Context) -> Executor:
    """An EventsExecutor: the loop's thread shares the interpreter with it, and it holds the
    interpreter far less per event than a SingleThreadedExecutor (fig7 in realtime, same
    load: ~1 % overruns with it, ~10 % with the other). A SingleThreadedExecutor where stderr
    has no file descriptor (the EventsExecutor enables faulthandler on it: pytest's capture)."""
    try:
        return EventsExecutor(context=context)
    except io.UnsupportedOperation:
        return SingleThreadedExecutor(context=context)


def _level(level: bytes | int) -> int:
    """A DiagnosticStatus level (rclpy: one byte) as an integer."""
    return int.from_bytes(level, "little") if isinstance(level, bytes) else int(level)
