"""The graph runner, our stand-in for ``ros2 launch``: it starts the plant, the observer, the
controller and a recorder from a scenario's parameter file, in one process or as node processes,
runs ``duration`` of simulated time and stops everything cleanly (``run_graph`` for one call,
``with GraphRunner(...) as g: g.start(); ...; g.run()`` to look first); docs/design.md, "The
three layouts" and "The graph runner", docs/interfaces.md for namespaces and the rig lock."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, cast

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from hydro_bringup.closed_loop.scenario import CONTROLLER, PLANT
from hydro_bringup.rig.lock import RigLock
from hydro_bringup.rig.plan import (
    NODE_MODULES,
    Topology,
    controller_params,
    plan_run,
    topology,
)
from hydro_bringup.rig.progress import Progress
from hydro_bringup.rig.verdict import (
    DEFAULT_MAX_MISSED,
    RunResult,
    run_record,
    summary_record,
)
from hydro_bringup.running.drain import Outcome
from hydro_bringup.running.nodes import NodeArguments, set_log_level, start_nodes
from hydro_bringup.running.param_fetch import ParameterFetch
from hydro_bringup.running.plant_view import InProcessPlant, NodePlant, PlantView
from hydro_bringup.running.processes import Children, ProcessRig
from hydro_bringup.running.recorder import NODE_NAME as RECORDER
from hydro_bringup.running.recorder import Recorder
from hydro_bringup.running.shm import remove_orphans, shm_entries, sweep
from hydro_bringup.running.switch import Switch, SwitchResult
from hydro_bringup.running.watch import Limits, Watch
from hydro_msgs_py import topics
from hydro_msgs_py.bag import BagError, BagWriter
from hydro_msgs_py.bag.run_records import RunRecord, write_parameters, write_run, write_summary
from hydro_msgs_py.qos import REALTIME
from hydro_node_common import RigNode, StopRequest, resolved_parameters, sched
from hydro_node_common.keep_awake import KeepAwake, wants_keep_awake

SPIN_S = 0.1  # longest time the runner spins idle before it looks at progress and children
TICK_S = 0.1  # period of the runner's checks (progress, errors, children) while it spins
DRAIN_S = 10.0  # longest wait for the last messages and final reports after the plant finished
STOP_DRAIN_S = 5.0  # stopped run: longest wait for every topic up to the sample it stopped at
ANNOUNCE_WAIT_S = 5.0  # longest wait for the announcements of the controllers seen (unheard)


class GraphRunner:
    """One run of the graph; a context manager that always stops what it started."""

    claims_rig = True  # claim the rig's names on its domain at start (rig.lock)

    def __init__(
        self,
        config: str | Path,
        out: str | Path | None = None,
        *,
        duration: float | None = None,
        timing: str | None = None,
        processes: bool = False,
        params: Mapping[str, Any] | None = None,
        context: Context | None = None,
        progress: Progress | None = None,
        start_timeout_s: float = 60.0,
        stall_timeout_s: float = 30.0,
        log_dir: str | Path | None = None,
        log_level: str | None = None,
        standby: Sequence[str] = (),
        namespace: str = "",
        max_missed: float = DEFAULT_MAX_MISSED,
        fifo: str = "auto",
        keep_awake: str = "off",
        paired: bool = False,
        external: Sequence[tuple[str, Sequence[str]]] = (),
        active: str = CONTROLLER,
        bag_options: Mapping[str, Any] | None = None,
    ) -> None:
        """Load and check the scenario (ParameterError / ScenarioError: one line, nothing
        started). ``out``: the bag directory (absent or empty), None for no bag. ``params``:
        name -> value given to every node on top of the file (like ``-p name:=value``; a node
        that does not declare a name ignores it), and seen by the direct engine the same way.
        ``log_level``: the nodes' log level ('warn' keeps start-up info off a progress bar);
        None: ROS's default (info). ``log_dir``: the children's ROS_LOG_DIR and output files.
        ``standby``: names of more controller nodes, started inactive (tracking the state)
        beside the active 'hydro_controller', each with the controller's section of the file
        under its own section's values (:meth:`switch_to` makes one the active one).
        ``namespace``: the rig's namespace ('/rig1'; '' for none; ValueError if malformed).
        ``max_missed``: realtime, the share of samples that may miss their deadline with the
        run still OK (RunResult.timing_held). ``fifo``: SCHED_FIFO for every rig process
        (hydro_node_common.sched.FIFO_MODES; 'auto': realtime runs; the priority is
        HYDRO_RT_PRIORITY's, default 50). ``keep_awake``: every CPU kept out of halt during
        the run (hydro_node_common.keep_awake; 'auto': realtime runs). ``paired``: with
        ``processes``, the observer and the controller in one process
        (running.observer_controller). ``external``: (node name, command line) of controllers
        that are not ours, each started as a process of its own (``processes`` only) under
        that node name; ``active``: the controller that drives the valve from sample 0, ours
        or one of them (ours then starts as a standby). ``bag_options``: BagWriter's
        compression and split limits (hydro_msgs_py.bag.options; default: one uncompressed
        file)."""
        if external and not processes:
            raise ValueError("a controller executable needs processes=True (--processes): "
                             "it runs as a process of its own")
        plan = plan_run(Path(config), duration=duration, timing=timing, params=params,
                        standby=standby, namespace=namespace, max_missed=max_missed,
                        external=external, active=active)
        # in one process the recorder takes the topics only it reads in-process (TAPPED)
        self.plan = plan if processes else replace(plan, topology=plan.topology.in_process())
        self.config, self.scenario, self.timing = self.plan.config, self.plan.scenario, \
            self.plan.timing
        self.topology, self.namespace = self.plan.topology, self.plan.namespace
        self.standby = list(self.plan.standby)
        self.out = None if out is None else Path(out)
        self.bag_options = dict(bag_options or {})
        self.processes = processes
        if paired and not processes:
            raise ValueError("paired needs processes=True: in one process every node is paired")
        self.paired = paired
        self.rt_priority = (sched.priority_from_env(os.environ)
                            if sched.wants_fifo(fifo, self.timing == REALTIME) else 0)
        # across processes this one hosts the recorder and the supervision, off the command
        # path: one priority below the rig's processes (its chunk seals took 13-27 ms of a CPU
        # every ~0.6 s at the rig's priority, where FIFO preempts nothing)
        self._fifo = sched.FifoScope(sched.helper_priority(self.rt_priority)
                                     if processes and self.rt_priority else self.rt_priority)
        self._awake = KeepAwake() if wants_keep_awake(keep_awake, self.timing == REALTIME) \
            else None
        self.progress = progress
        self.limits = Limits(start_timeout_s, stall_timeout_s)
        self.log_dir = None if log_dir is None else Path(log_dir)
        self.log_level = log_level
        self._context = context
        self._owns_context = context is None
        self._args = NodeArguments(self.config, self.namespace)
        self._writer: BagWriter | None = None
        self._executor: Any = None
        self.nodes: dict[str, Node] = {}
        self._children: Children | None = None  # processes, from start()
        self.parameters: dict[str, dict[str, Any]] = {}
        self.recorder: Recorder | None = None
        self.live: Callable[[str, bytes, int], None] | None = None
        """Set before start(): the recorder hands it every rig message (Recorder.live)."""
        self._fetch: ParameterFetch | None = None
        self._rig: ProcessRig | None = None
        self._plant: PlantView | None = None
        self._t0 = time.monotonic()
        self._started = False
        self.stop = StopRequest()
        self._done: Future = Future()
        self._watch: Watch | None = None
        self._actions: list[tuple[int, Callable[[GraphRunner], Any]]] = []
        self.switches: list[SwitchResult] = []
        self._lock: RigLock | None = None  # this rig's claim of its node names (rig_lock)
        self._stopped_at: int | None = None  # a stopped run: the samples it reports

    def __enter__(self) -> GraphRunner:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    @property
    def context(self) -> Context:
        assert self._context is not None
        return self._context

    @property
    def children(self) -> dict[str, subprocess.Popen[bytes]]:
        """Processes: the node processes (subprocess.Popen), by node name."""
        return {} if self._children is None else self._children.procs

    @property
    def exited(self) -> dict[str, int]:
        """Processes: the children ended by :meth:`kill`, with their return codes."""
        return {} if self._children is None else self._children.exited

    # --- start ---------------------------------------------------------------------------

    def start(self) -> None:
        """Create the context, the recorder and the nodes (or child processes)."""
        if self._started:
            return
        self._started = True
        sweep()  # what a runner killed earlier left in /dev/shm (only a later run can)
        self._shm_before = shm_entries()
        if self._awake is not None:  # before SCHED_FIFO: the pollers start at the normal policy
            self._awake.__enter__()
        self._fifo.__enter__()  # before rclpy.init: the DDS threads inherit it
        if self._fifo.warning is not None:
            print(f"hydro: warning: {self._fifo.warning}", file=sys.stderr)
        if self._context is None:
            self._context = Context()
            # No rclpy signal handlers: they would shut the context down before the bag is
            # complete. The caller stops a run with request_stop (hydro run installs it).
            # not sys.argv: a -p node:name:=value of ours is no rcl argument
            rclpy.init(args=[], context=self._context,
                       signal_handler_options=SignalHandlerOptions.NO)
        self._claim()  # before any node: a refused rig sends nothing, not even an announcement
        if not self.processes:  # first: a parameter a node rejects leaves no bag behind
            self.nodes = start_nodes(self.plan, self.context, self._args.arguments(),
                                     self.log_level)
        if self.out is not None:
            self._writer = BagWriter(self.out, **self.bag_options)
            write_run(self._writer, self._run_record(), self.config)
        set_log_level(self.namespace, RECORDER, self.log_level)
        self.recorder = Recorder(self._writer, self.topology.recorded, self.timing,
                                 self.scenario.te, context=self.context,
                                 samples=self.scenario.samples, namespace=self.namespace,
                                 x3_ref=self.scenario.controller.x3_ref,
                                 tapped=self.topology.tapped, live=self.live)
        self._fetch = ParameterFetch(self.recorder, self._store_parameters)
        self._executor = EventsExecutor(context=self.context)
        self._executor.add_node(self.recorder)
        for name, node in self.nodes.items():
            if isinstance(node, RigNode):
                node.taps.update(self.recorder.sinks)
            self._executor.add_node(node)
            self._store_parameters(name, resolved_parameters(node))
        if self.processes:
            self._children = Children(self.context.get_domain_id(), self._args.arguments(),
                                      self.log_dir, self.log_level, self.namespace,
                                      expected={PLANT: (0, 1)}, rt_priority=self.rt_priority)
            self._rig = self._process_rig(self._children)
            self.log_dir, self._plant = self._rig.log_dir, self._rig.plant
            self._rig.start()
        else:
            self._plant = NodePlant(self._in_process_plant())

    def _claim(self) -> None:
        """Claim this rig's node names on its domain (hydro_bringup.rig.lock);
        RigCollision (one line: how to run beside it) if another rig holds them."""
        if self.claims_rig:
            lock = RigLock(self.context.get_domain_id(), self.namespace,
                           [*NODE_MODULES, *self.plan.controllers[1:], RECORDER],
                           str(self.config))
            lock.acquire()
            self._lock = lock

    def _run_record(self) -> RunRecord:
        return run_record(self.config, self.timing, self.processes, self.scenario,
                          self.namespace, self.paired)

    def _in_process_plant(self) -> InProcessPlant:
        return cast(InProcessPlant, self.nodes[PLANT])  # a PlantNode, checked in _start_nodes

    def _process_rig(self, children: Children) -> ProcessRig:
        assert self.recorder is not None and self._fetch is not None
        return ProcessRig(self.plan, self.recorder, self._fetch, children, self.controllers,
                          self.parameters, paired=self.paired)

    # --- while it runs: switch, kill, start controllers ----------------------------------

    def at(self, sample: int, action: Callable[[GraphRunner], Any]) -> None:
        """Run ``action(self)`` once the recorder has seen a sample k >= ``sample`` (simulated
        time: in realtime the plant may skip publishing samples; checked every TICK_S, so it
        happens a little later, between samples)."""
        self._actions.append((sample, action))
        self._actions.sort(key=lambda a: a[0])

    def controllers(self) -> list[str]:
        """The controller nodes this runner started, but those it killed (a killed one never
        answers a lifecycle service again: a switch would wait for it)."""
        killed = set() if self._children is None else self._children.killed
        return [n for n in self.plan.controllers if n not in killed]

    def switch_to(self, name: str) -> Future:
        """Make ``name`` the active controller (hydro_bringup.running.switch, break-before-make);
        the future's result is the SwitchResult, also kept in ``switches``."""
        assert self.recorder is not None
        ns = self.namespace
        job = Switch(self.recorder, f"{ns}/{name.strip('/')}",
                     [f"{ns}/{c}" for c in self.controllers()])
        job.done.add_done_callback(lambda f: self.switches.append(f.result()))
        return job.done

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Processes: end a node's process with ``sig`` (default SIGKILL, as a crash). The
        plant carries on: its watchdog or lockstep.on_timeout decides what the valve gets."""
        if self._children is None:
            raise ValueError("kill needs processes=True: nodes in this process cannot die alone")
        self._children.kill(name, sig)

    def add_node(self, node: Node) -> None:
        """Spin one more node of this runner's context with the graph (a test's probe)."""
        self._executor.add_node(node)

    def subscribers_of(self, topic: str) -> list[str]:
        """Names of the nodes subscribed to ``topic``, as the ROS graph shows them."""
        assert self.recorder is not None
        infos = self.recorder.get_subscriptions_info_by_topic(
            topics.namespaced(topic, self.namespace))
        return sorted(i.node_name for i in infos)

    def spin_until(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Spin the executor until ``condition()`` or the timeout; True if it held."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                return False
            self._executor.spin_once(timeout_sec=0.01)
        return True

    # --- run -------------------------------------------------------------------------------

    def run(self) -> RunResult:
        """Run to the end of ``duration`` (or a divergence, an error, :meth:`request_stop`);
        never raises for those: the result says what happened."""
        self.start()
        assert self.recorder is not None and self._plant is not None
        n = self.scenario.samples
        result = RunResult(self.config, self.out, self.timing, self.processes, n, 0, 0.0, 0.0,
                           self.scenario.te, self.scenario.controller.x3_ref,
                           conditions=list(self.plan.conditions), namespace=self.namespace,
                           max_missed=self.plan.max_missed, paired=self.paired,
                           rt_priority=self.rt_priority if self._fifo.active else 0,
                           kept_awake=0 if self._awake is None else self._awake.running)
        done = self._done
        if not self.processes:
            plant_finished = self._in_process_plant().finished
            plant_finished.add_done_callback(lambda _: done.done() or done.set_result("plant"))
        watch = self._watch = Watch(self.recorder, self._plant, self._children, self.stop,
                                    self.limits, samples=n, started_at=self._t0,
                                    each_tick=self._each_tick, waiting=self._waiting,
                                    progress=self.progress)
        timer = self.recorder.create_timer(TICK_S, self._tick,
                                           clock=Clock(clock_type=ClockType.STEADY_TIME))
        outcome = Outcome(self.recorder, self.scenario, self.timing, self._plant)
        try:
            while not done.done():
                self._executor.spin_until_future_complete(done, timeout_sec=SPIN_S)
                self._tick()
            result.error = watch.error
            if self.stop.requested:
                result.interrupted = True
                self._stopped_at = outcome.stopped_at()
                self.spin_until(lambda: outcome.stop_drained(self._stopped_at or 0),
                                STOP_DRAIN_S)
            else:
                self.spin_until(lambda: self._drained(outcome, result), DRAIN_S)
            self._announcements_in()
            rec = self.recorder
            if self.progress is not None and rec.first_at is not None and rec.last_at:
                self.progress(rec.counts[rec.x3_topic], n, rec.last_at - rec.first_at)
        except (KeyboardInterrupt, ExternalShutdownException):
            result.interrupted = True
        finally:
            self.recorder.destroy_timer(timer)
        result.usage_error = watch.usage_error
        result.log_dir = self.log_dir if self.processes else None
        outcome.collect(result, setup_from=self._t0, stopped_at=self._stopped_at,
                        parameters=self.parameters)
        self._judge(result, outcome)
        if self._writer is not None and self._writer.failure is None:
            write_summary(self._writer, summary_record(result), result.reports)
        return result

    def _judge(self, result: RunResult, outcome: Outcome) -> None:
        """The last word on a collected result, before the bag's summary is written (a joined
        rig's recorder says what it missed: hydro_bringup.running.record_command)."""

    def _announcements_in(self) -> None:
        """Before the bag closes, however short the run: every announcement of the
        controllers the recorder has seen confirmed or commanding (Recorder.unheard; their
        transient-local history may come after a short run's last sample), within
        ANNOUNCE_WAIT_S; a warning naming those still unheard."""
        assert self.recorder is not None
        recorder = self.recorder
        if not self.spin_until(lambda: not recorder.unheard(), ANNOUNCE_WAIT_S):
            recorder.get_logger().warning(
                "the bag lacks announcements of " + ", ".join(recorder.unheard())
                + f" (not received within {ANNOUNCE_WAIT_S:g} s)")

    def _tick(self) -> None:
        if self._watch is not None and not self._done.done():
            ended = self._watch.tick()
            if ended is not None:
                self._done.set_result(ended)

    def _each_tick(self) -> None:
        """The children's parameters, the plant's release, the actions due."""
        assert self.recorder is not None and self._fetch is not None
        self._fetch.poll()
        if self._rig is not None:
            self._rig.each_tick()
        while self._actions and self.recorder.newest_sample >= self._actions[0][0]:
            self._actions.pop(0)[1](self)

    def _drained(self, outcome: Outcome, result: RunResult) -> bool:
        """The drain after the plant (Outcome.drained), but for a stop or an error."""
        assert self._fetch is not None
        self._fetch.poll()
        if self.stop.requested:
            result.interrupted = True
            return True
        if result.error:  # a dead node, no progress: nothing more is coming
            return True
        nodes = self._reporting_nodes()
        return outcome.drained(nodes, all(name in self.parameters for name in nodes)
                               and self._fetch.complete())

    def _reporting_nodes(self) -> list[str]:
        """The nodes whose final /diagnostics report and parameters the drain waits for."""
        return list(NODE_MODULES)

    def request_stop(self, signum: int = signal.SIGINT, frame: Any = None) -> None:
        """Stop the run soon (within TICK_S), keeping what was recorded; safe as a signal
        handler: ``signal.signal(signal.SIGINT, runner.request_stop)``."""
        self.stop.request(signum, frame)

    def _waiting(self) -> str:
        """What sample 0 still waits for."""
        assert self._plant is not None
        return self._plant.waiting() if self._rig is None else self._rig.waiting()

    def _store_parameters(self, name: str, values: dict[str, Any]) -> None:
        self.parameters[name] = values
        if self._writer is not None and self._writer.failure is None:
            write_parameters(self._writer, name, values)

    # --- stop ------------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the children, destroy the nodes, close the bag, shut the context down."""
        self._fifo.__exit__()  # first: the caller's thread gets its policy back whatever fails
        if self._awake is not None:
            self._awake.__exit__()
        try:
            if self._children is not None:
                self._children.stop()
        finally:
            for node in self.nodes.values():
                node.destroy_node()
            self.nodes.clear()
            if self.recorder is not None:
                self.recorder.destroy_node()
                self.recorder = None
            if self._executor is not None:
                self._executor.shutdown()
                self._executor = None
            closing: BagError | None = None
            if self._writer is not None:
                writer, self._writer = self._writer, None
                try:
                    writer.close()
                except BagError as exc:  # the last writes failed (a full disk): said below
                    closing = exc
            if self._owns_context and self._context is not None:
                rclpy.try_shutdown(context=self._context)
                self._context = None
            self._args.cleanup()
            if self.children and self._started:
                # A child killed by a signal cannot remove its Fast DDS files, and this
                # process may still map them (a caller's context notices the death ~3 s
                # later): those whose owner's lock is free go now (hydro_bringup.running.shm).
                remove_orphans(self._shm_before)
            if self._lock is not None:
                self._lock.release()
                self._lock = None
            if closing is not None:
                raise closing


def run_graph(
    config: str | Path,
    out: str | Path | None = None,
    *,
    duration: float | None = None,
    timing: str | None = None,
    processes: bool = False,
    context: Context | None = None,
    progress: Progress | None = None,
    **options: Any,
) -> RunResult:
    """Run the scenario ``config`` as a ROS 2 graph and record it to ``out`` (see GraphRunner)."""
    with GraphRunner(config, out, duration=duration, timing=timing, processes=processes,
                     context=context, progress=progress, **options) as runner:
        return runner.run()


__all__ = ["NODE_MODULES", "RECORDER", "GraphRunner", "RunResult", "Topology",
           "controller_params", "run_graph", "topology"]
