"""The composed rig (``hydro run CONFIG --composed``): one process, one compiled loop
(:class:`~hydro_bringup.closed_loop.blocks.BlockLoop`), every sample of every rig topic in the
bag, lockstep or paced in realtime; the run's hooks act between blocks, at a sample boundary.
docs/design.md, "The composed rig".
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.context import Context

from hydro_bringup.closed_loop.blocks import Block, BlockLoop
from hydro_bringup.closed_loop.plugins import PluginError, check_realtime
from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT
from hydro_bringup.composed.bag_blocks import (
    COMMANDED,
    PUBLISHED,
    EventLog,
    LocalBag,
    message_counts,
)
from hydro_bringup.composed.bag_process import BagProcess
from hydro_bringup.composed.node_faces import Sample
from hydro_bringup.composed.pacing import Pacing
from hydro_bringup.composed.ros_side import RosSide
from hydro_bringup.composed.series import SampleSeries
from hydro_bringup.composed.supervision import NoController
from hydro_bringup.rig.ledger import Loss
from hydro_bringup.rig.plan import plan_run
from hydro_bringup.rig.progress import Progress
from hydro_bringup.rig.verdict import DEFAULT_MAX_MISSED, RunResult, provenance, summary_metadata
from hydro_controller.laws import make_controller, state_source
from hydro_msgs_py import convert, topics
from hydro_msgs_py.bag import BagError
from hydro_msgs_py.qos import LOCKSTEP, REALTIME
from hydro_node_common.keep_awake import KeepAwake, wants_keep_awake
from hydro_node_common.sched import FifoScope, helper_priority, priority_from_env, wants_fifo

LOG = logging.getLogger("hydro.composed")
BLOCK = 4096
"""Samples per block in lockstep (one chunk each, ~1.8 MB for fig7's five topics)."""
WAIT_S = 0.01  # lockstep without an active controller ('wait'): how often it looks again
REALTIME_CHUNK = 1024
"""Samples per chunk in realtime (~20 ms at Te = 20 us; a tick's samples wait for more)."""
REALTIME_FLUSH_S = 0.1
"""Realtime: the bag is brought up to date on disk this often (what waits in memory for the
next write stays small)."""
PROGRESS_S = 0.1  # wall seconds between progress calls
SWITCH_INTERVAL_S = 2e-4
"""Realtime: the interpreter's switch interval during the loop (Python's default: 5 ms)."""

class ComposedRunner:
    """One composed run; a context manager that closes its bag on every path."""

    def __init__(
        self,
        config: str | Path,
        out: str | Path | None = None,
        *,
        duration: float | None = None,
        timing: str | None = None,
        params: Mapping[str, Any] | None = None,
        progress: Progress | None = None,
        max_missed: float = DEFAULT_MAX_MISSED,
        block: int = BLOCK,
        faces: bool = True,
        standby: Sequence[str] = (),
        context: Context | None = None,
        fifo: str = "auto",
        keep_awake: str = "off",
        bag_options: Mapping[str, Any] | None = None,
    ) -> None:
        """Load and check the scenario as the graph runner does (ParameterError /
        ScenarioError: one line, nothing started). ``out``: the bag directory, None for no
        bag. ``faces``: the rig's ROS nodes (node_faces.py; False: the loop and its bag alone).
        ``standby``: more controller nodes, inactive, for ``hydro switch``. ``context``: the
        rclpy Context of the faces (default: one of their own). ``fifo``, ``keep_awake``: as
        the graph runner's (SCHED_FIFO for the rig's threads and its bag process, CPUs kept
        out of halt; 'auto': realtime runs). ``bag_options``: BagWriter's compression and
        split limits (hydro_msgs_py.bag.options; default: one uncompressed file)."""
        self.config = Path(config)
        self.bag_options = dict(bag_options or {})
        self.plan = plan_run(self.config, duration=duration, timing=timing, params=params,
                             standby=standby, max_missed=max_missed)  # the graph runner's checks
        self.max_missed, self.params = max_missed, self.plan.params
        self.standby = list(self.plan.standby)
        self.scenario, self.timing = self.plan.scenario, self.plan.timing
        self.topology, self.conditions = self.plan.topology, list(self.plan.conditions)
        self.out = None if out is None else Path(out)
        self.progress = progress
        self.block = block
        self.loop = BlockLoop(self.scenario, max(block, 1))
        self.overruns = 0
        self.missing_commands = 0  # samples no controller commanded (none active)
        self._no_controller = NoController(self.scenario.params[PLANT], self.timing,
                                           self.scenario.te)
        self.faces = faces
        self.ros: RosSide | None = None
        self._context = context
        self.sender = topics.DEFAULT_CONTROLLER  # the controller whose law the loop runs
        self.plugin = self.scenario.law  # a law plugin the controller face stands for
        if self.plugin is not None and self.timing == REALTIME and not self.plugin.has_compiled:
            x, z = self.scenario.x0, self.scenario.z0  # refused here, before anything starts
            check_realtime(self.plugin, self.scenario.te, float(x[2]),
                           (float(z[0]), float(z[1]), float(z[2])))
        self.switches: list[tuple[int, str]] = []  # (first sample, controller) of each switch
        self._stop = False
        self.bag_error: str | None = None  # a write the bag refused (a full disk): the run stops
        self._bag: LocalBag | BagProcess | None = None
        self._fifo: FifoScope | None = None  # realtime: SCHED_FIFO from start() to close()
        realtime = self.timing == REALTIME
        self._priority = priority_from_env(os.environ) if wants_fifo(fifo, realtime) else 0
        self._awake = KeepAwake() if wants_keep_awake(keep_awake, realtime) else None
        self._started = False
        self._t0 = time.monotonic()  # the runner's start: start-up runs from here to sample 0
        self.counts = dict.fromkeys(self.topology.recorded, 0)  # messages per rig topic
        plant_p = self.scenario.params[PLANT]
        self._x3_from_truth = topics.TRUTH in self.topology.recorded
        self._ideal = bool(plant_p.get("ideal_state_sensor", False))
        self._series = SampleSeries(self.scenario.samples, self.scenario.controller.x3_ref,
                                    self.scenario.te, defer=self.timing == REALTIME)

    def __enter__(self) -> ComposedRunner:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def request_stop(self, signum: int = signal.SIGINT, frame: Any = None) -> None:
        """Stop after the block in progress, keeping what was recorded (a signal handler)."""
        self._stop = True

    def start(self) -> None:
        """Open the bag (realtime: in a process of its own, bag_process): the configuration,
        the run's record, the rig topics."""
        if self._started:
            return
        self._started = True
        if self._awake is not None:  # before SCHED_FIFO: the pollers start at the normal policy
            self._awake.__enter__()
        if self._priority > 0:  # the bag process and the ROS threads inherit it, one below
            self._fifo = FifoScope(helper_priority(self._priority)).__enter__()
            if self._fifo.warning is not None:
                LOG.warning("%s", self._fifo.warning)
        s = self.scenario
        events = None if self.out is None or not self.faces else EventLog(
            self.timing, convert.period_ns(s.te), lambda: self.loop.k)
        if self.faces:
            overrides = {**{n: {**self.params, **o} for n, o in self.topology.overrides.items()},
                         **{name: self.plan.standby_overrides(name) for name in self.standby}}
            self.ros = RosSide(self.config, overrides,
                               self.standby, list(self.topology.recorded), self.timing, s.te,
                               float(s.plant.servo.S), self._ideal, self._report,
                               self._context, None if events is None else events.add)
            self.ros.start()
            self.ros.confirm(self.sender, 0)
        if self.out is None:
            return
        recorder = {"recorded": self.topology.recorded, "timing": self.timing, "te": s.te,
                    "ideal": self._ideal, "S": float(s.plant.servo.S)}
        if self.timing == REALTIME:
            self._bag = BagProcess(self.out, {**recorder, "chunk_samples": REALTIME_CHUNK},
                                   REALTIME_FLUSH_S, events, self.bag_options)
        else:
            self._bag = LocalBag(self.out, recorder, events, self.bag_options)
        bag = self._bag
        bag.call("add_attachment", self.config.name, self.config.read_bytes(),
                 "application/yaml")
        bag.call("add_metadata", "hydro_run", {
            "config": str(self.config), "timing": self.timing, "processes": "false",
            "composed": "true", "duration": repr(s.duration), "Te": repr(s.te),
            "samples": str(s.samples), "state_source": s.state_source,
            "controller": type(s.controller).__name__ if self.plugin is None
            else f"plugin:{self.plugin.name}", "namespace": "", **provenance()})
        for node, values in self._parameters().items():
            bag.call("add_metadata", f"parameters/{node}",
                     {k: json.dumps(v) for k, v in sorted(values.items())})

    def run(self) -> RunResult:
        """Run to the end of the duration (or a divergence, :meth:`request_stop`)."""
        self.start()
        s = self.scenario
        result = RunResult(self.config, self.out, self.timing, False, s.samples, 0, 0.0, 0.0,
                           s.te, s.controller.x3_ref, conditions=list(self.conditions),
                           max_missed=self.max_missed)
        result.composed = True
        result.compile_s, result.compiled_now = self.loop.load_s, self.loop.compiled_now
        result.rt_priority = self._priority if self._fifo is not None and self._fifo.active \
            else 0
        result.kept_awake = 0 if self._awake is None else self._awake.running
        result.faults = s.faults.describe()
        t0 = time.monotonic()
        result.setup_s = t0 - self._t0  # as the topic graph's: start() may have run before
        try:
            if self.timing == REALTIME:
                self._run_realtime(t0)
            else:
                self._run_lockstep(t0)
        except KeyboardInterrupt:
            self._stop = True
        except PluginError as exc:  # the law plugin's command raised: the run FAILED with it
            result.error = str(exc)
            self._stop = True
        result.wall_s = time.monotonic() - t0
        result.interrupted = self._stop and not self.loop.done and self.bag_error is None
        self._collect(result)
        if self.bag_error is not None:
            result.error = f"the bag could not be written: {self.bag_error}"
        return result

    def _bag_failed(self, exc: BagError) -> None:
        """The bag refused a write (it is closed at its last complete chunk): the loop stops
        after this block, no further sample is integrated, the run ends FAILED."""
        if self.bag_error is None:
            self.bag_error = str(exc)
        self._stop = True

    def _bag_call(self, name: str, *args: Any) -> None:
        if self._bag is not None and self.bag_error is None:
            try:
                self._bag.call(name, *args)
            except BagError as exc:
                self._bag_failed(exc)

    def _step(self, count: int, log_ns: Callable[[Block], Any] | None = None) -> Block:
        if self.ros is not None:  # between blocks: a switch, or no controller at all
            self.ros.confirm(self.sender, self.loop.k)  # what the loop ran until now
            face = self.ros.take_switch()
            if face is not None:
                self._switch(face.get_fully_qualified_name(), face.values)
            self._watch(self.ros.active is not None)
        block = self.loop.step(count)
        if self._bag is not None and self.bag_error is None:
            try:
                self._bag.record(block, None if log_ns is None else log_ns(block))
            except BagError as exc:
                self._bag_failed(exc)
        for topic, count in message_counts(block, self.counts).items():
            self.counts[topic] += count
        self.missing_commands += int(np.count_nonzero(block.measured[:, PUBLISHED])
                                     - np.count_nonzero(block.measured[:, COMMANDED]))
        if self.ros is not None and block.n:
            self.ros.latest = Sample(block.k0 + block.n - 1, tuple(block.x[-1]),
                                     tuple(block.z_hat[-1]), float(block.u[-1]),
                                     float(block.measured[-1, 0]),
                                     float(block.measured[-1, 1]), bool(block.measured[-1, 2]),
                                     bool(block.measured[-1, COMMANDED]))
        self._series.add(block, self._x3_from_truth)
        return block

    def _watch(self, commanded: bool) -> None:
        """No active controller: the plant's rules (supervision.NoController); lockstep's
        'wait' pauses here until a controller is active."""
        assert self.ros is not None
        if self._no_controller.watch(self.loop, commanded, time.monotonic()):
            while self.ros.active is None and not self._stop:
                time.sleep(WAIT_S)
            face = self.ros.take_switch()
            if face is not None:
                self._switch(face.get_fully_qualified_name(), face.values)
            self.loop.release()

    def _switch(self, name: str, values: Mapping[str, Any]) -> None:
        """Controller ``name`` (its parameters ``values``) drives the loop from the next
        sample on; its commands carry its name."""
        if name == self.sender:
            return
        if self.plugin is not None and name == topics.DEFAULT_CONTROLLER:
            self.loop.set_plugin(self.plugin)  # the plugin's face: a new instance of its law
        else:
            if state_source(values) != self.scenario.state_source:
                LOG.error("%s: a controller on %s feedback cannot take over a loop on %s "
                          "feedback; the loop keeps %s", name, state_source(values),
                          self.scenario.state_source, self.sender)
                return
            self.loop.set_controller(make_controller(values))
        self.sender = name
        self.switches.append((self.loop.k, name))
        self._bag_call("set_sender", name)

    def _report(self, node: str) -> dict[str, str]:
        """A node's counters now, as its /diagnostics report and the run's result show them."""
        loop, counts = self.loop, self.loop.counts
        if node == PLANT:
            intake = {} if self.ros is None else self.ros.intake.report()
            return {"sample": str(loop.k), "timing": self.timing, "guards": str(int(counts[0])),
                    "saturated": str(int(counts[3])), "diverged_at": str(loop.diverged_at),
                    "dropped_samples": str(self._series.dropped),
                    "overruns": str(self.overruns), "late_commands": "0",
                    "missing_commands": str(self.missing_commands),
                    "watchdog_trips": str(self._no_controller.trips),
                    "faults": self.scenario.faults.describe(),
                    **{key: str(value) for key, value in intake.items()}}
        if node == OBSERVER:
            return {"guards": str(int(counts[1]))}
        active = f"/{node}" == self.sender
        return {"guards": str(int(counts[2])) if active else "0",
                "active": str(active).lower()}

    def _parameters(self) -> dict[str, dict[str, Any]]:
        """Each node's parameters: the faces' declared values, or (no faces) the file's
        section and the runner's overrides."""
        law = {} if self.plugin is None else {self.plugin.node: dict(self.plugin.values)}
        if self.ros is not None:
            return {**self.ros.parameters(), **law}
        return {**{node: {**self.scenario.params[node], **self.topology.overrides.get(node, {})}
                   for node in (PLANT, OBSERVER, CONTROLLER)}, **law}

    def _ended(self) -> bool:
        return self.loop.done or self._stop or self.loop.diverged_at >= 0

    def _run_lockstep(self, t0: float) -> None:
        last = t0
        while not self._ended():
            self._step(self.block)
            now = time.monotonic()
            if self.progress is not None and now - last >= PROGRESS_S:
                self.progress(self.loop.k, self.scenario.samples, now - t0)
                last = now

    def _run_realtime(self, t0: float) -> None:
        """At each tick, the samples due by the wall clock; their log times the system
        clock's when they were due."""
        pacing = Pacing(t0, self.scenario.te, self.scenario.samples)
        self._no_controller.start(t0)
        epoch = time.time_ns() - time.monotonic_ns() + int(t0 * 1e9)
        te_ns = convert.period_ns(self.scenario.te)

        def log_ns(block: Block) -> Any:
            return epoch + np.arange(block.k0, block.k0 + block.n, dtype=np.int64) * te_ns

        # a thread waiting for the interpreter gets it after the switch interval at most: the
        # ROS thread's bursts (discovery at the start, a parameter call) held it up to 5 ms
        switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        try:  # the loop's thread above its bag process and ROS threads (FIFO preempts none of
            with FifoScope(self._priority):  # its own priority: a chunk would hold the CPU)
                self._tick_on(pacing, log_ns, t0)
        except KeyboardInterrupt:
            self._stop = True
        finally:
            sys.setswitchinterval(switch)

    def _tick_on(self, pacing: Pacing, log_ns: Callable[[Block], Any], t0: float) -> None:
        last = t0
        while not self._ended():
            due = pacing.due(time.monotonic())
            while self.loop.k < due and not self._ended():
                k0 = self.loop.k
                self._step(due - k0, log_ns)
                self.overruns += pacing.overruns(k0, self.loop.k, time.monotonic())
            now = time.monotonic()
            if self.ros is not None:
                self.ros.monitor_due(now)
            self._series.tidy()  # in the slack: the tick's samples are computed
            if self.progress is not None and now - last >= PROGRESS_S:
                self.progress(self.loop.k, self.scenario.samples, now - t0)
                last = now
            if not self._ended():  # to the tick of the next sample, not the tick after now
                time.sleep(max(0.0, pacing.wake(self.loop.k) - time.monotonic()))

    def _collect(self, result: RunResult) -> None:
        loop = self.loop
        counts = loop.counts
        result.completed = loop.k
        result.diverged_at = loop.diverged_at
        if self.ros is not None:  # every publisher of the command topic named, the states
            self.ros.intake.check()  # confirmed as the run ended
            self.ros.confirm(self.sender, loop.k)
        result.reports = {node: self._report(node)
                          for node in (PLANT, OBSERVER, CONTROLLER, *self.standby)}
        if self.ros is not None:  # the levels and messages, as the graph's reports have them
            for node, status in self.ros.statuses().items():
                result.reports[node].update(status)
        result.parameters = self._parameters()
        if self._bag is not None:
            result.counts = dict(self.counts)
            result.accounted = list(self.counts)
        # samples nobody commanded: in lockstep a loss (the graph's plant would wait); in
        # realtime missing commands, which the verdict allows up to max_missed (a switch's gap)
        if self.missing_commands and topics.COMMAND in self.counts and self.timing == LOCKSTEP:
            result.losses = [Loss(topics.COMMAND, self.missing_commands, loop.k, None)]
        result.k, result.x3, result.u = self._series.window()
        result.metrics = self._series.metrics(int(counts[3]))
        self._bag_call("add_metadata", "hydro_summary", summary_metadata(result))

    def close(self) -> None:
        """Close the bag (BagError if the bag process failed)."""
        try:
            if self.ros is not None:  # its final reports still have the intake's counts
                try:
                    self.ros.close()
                finally:
                    self.ros = None
            if self._bag is not None:
                bag, self._bag = self._bag, None
                bag.close()
        finally:
            if self._fifo is not None:
                self._fifo.__exit__()
                self._fifo = None
            if self._awake is not None:
                self._awake.__exit__()
