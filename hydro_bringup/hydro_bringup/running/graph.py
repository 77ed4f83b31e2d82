"""The graph runner: our stand-in for ``ros2 launch`` (which has no wheel here).

It starts the plant, the observer and the controller with a scenario's parameter file, and a
recorder, runs ``duration`` of simulated time and stops everything cleanly:

- in one process (default): the three nodes and the recorder in ONE rclpy Context, spun by ONE
  EventsExecutor in the calling (main) thread;
- with ``processes=True``: each node as its own OS process (``python -m <pkg>.node --ros-args
  --params-file CONFIG --params-file <log dir>/overrides_<node>.yaml``; the second file holds the
  runner's parameters in each node's own section, since a ``-p`` is a '/**' value that a node
  section of CONFIG would override), the recorder in this process; the run ends with the
  plant's final /diagnostics report (or its exit). Children get
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, this process's ROS_DOMAIN_ID and a ROS_LOG_DIR
  (their output goes to <log dir>/<node>.log), die with this process (PR_SET_PDEATHSIG) and are
  stopped with SIGINT (then SIGTERM, then SIGKILL) on every exit path, so nothing is orphaned
  and Fast DDS removes its /dev/shm segments.

Stopping: :meth:`GraphRunner.request_stop` (a signal handler; ``hydro run`` installs it for
SIGINT and SIGTERM) ends the run within TICK_S; the bag is closed with what was recorded.

Namespaced rigs: ``namespace="/rig1"`` starts every node (the recorder too) under /rig1 (``-r
__ns:=/rig1``), which moves the rig's topics, relative names in every node, there
(hydro_msgs_py.topics.relative: /rig1/hydro/plant/position, /rig1/clock,
/rig1/diagnostics) and the parameter file's node sections moved under it, so that rigs run side
by side in one ROS domain without cross-talk; the bag stores the resolved names.

One rig per domain and namespace: before it creates a node, the runner claims its node names
on its ROS domain (hydro_bringup.running.rig_lock, an flock the kernel releases when the runner
dies);
a second rig with the same names on the same domain creates nothing and raises RigCollision,
one line saying how to run beside it (``--namespace``, another domain).

Deaths: a child that ends during the run, but by :meth:`GraphRunner.kill`, fails the run at the
next tick (TICK_S), naming the node, its exit code or signal and the sample; close() removes the
Fast DDS files a dead child left (hydro_bringup.running.shm), and start() those of a killed runner.

Start-up without sleeping: each node holds its first messages until its publishers have
matched the subscriptions this runner expects (``expected_subscribers.*`` parameters, from the
topology below), so sample 0 is published only when every consumer is matched.

Typical use::

    from hydro_bringup.running.graph import run_graph
    result = run_graph("config/fig7.yaml", "bags/fig7", duration=0.02)
    print(result.loops_per_s, result.metrics)

or, to look at the graph before running it, ``with GraphRunner(...) as g: g.start(); ...;
result = g.run()``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, cast

import numpy as np
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.logging import LoggingSeverity, set_logger_level
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from hydro_bringup.analysis.metrics import run_metrics
from hydro_bringup.closed_loop.engine import CONTROLLER, OBSERVER, PLANT, Scenario
from hydro_bringup.closed_loop.strict import checked_scenario, rig_specs
from hydro_bringup.running.ledger import SampleLedger, losses
from hydro_bringup.running.recorder import NODE_NAME as RECORDER
from hydro_bringup.running.recorder import Recorder
from hydro_bringup.running.result import (
    DEFAULT_MAX_MISSED,
    RunResult,
    provenance,
    summary_metadata,
)
from hydro_bringup.running.rig_lock import RigLock
from hydro_bringup.running.shm import remove_orphans, shm_entries, sweep
from hydro_bringup.running.switch import Switch, SwitchResult
from hydro_bringup.usage import NODE_TOKEN
from hydro_controller.conditions import check_conditions
from hydro_msgs_py import topics
from hydro_msgs_py.arbitration import INACTIVE
from hydro_msgs_py.bag import BagWriter
from hydro_msgs_py.qos import LOCKSTEP, REALTIME, TIMINGS
from hydro_msgs_py.scenario import dump_params_file, load_params_file, under_namespace
from hydro_node_common import (
    PARENT_PID_ENV,
    MatchGate,
    StopRequest,
    plain,
    resolved_parameters,
)
from hydro_plant.params import DesignBounds, ParameterError

NODE_MODULES = {PLANT: "hydro_plant.node", OBSERVER: "hydro_observer.node",
                CONTROLLER: "hydro_controller.node"}
SPIN_S = 0.1  # longest time the runner spins idle before it looks at progress and children
TICK_S = 0.1  # period of the runner's checks (progress, errors, children) while it spins
DRAIN_S = 10.0  # longest wait for the last messages and final reports after the plant finished
STOP_DRAIN_S = 5.0  # stopped run: longest wait for every topic up to the sample it stopped at
STOP_S = 5.0  # grace before a child gets SIGTERM, then SIGKILL
PARAM_RETRY_S = 2.0  # a parameter request unanswered this long is sent again


class InProcessPlant(Protocol):
    """What the runner reads of the plant node it runs in its own process
    (hydro_plant.node.PlantNode): the future of its last sample, its start gate, and the sample
    its state left the physical limits at (-1: never)."""

    finished: Future
    gate: MatchGate
    diverged_at: int


@dataclass(frozen=True)
class Topology:
    """What the runner starts for a scenario: per node the parameters it adds to the file's,
    and the topics it records."""

    timing: str
    overrides: dict[str, dict[str, Any]]
    recorded: dict[str, str]  # topic -> type


def topology(scenario: Scenario, timing: str, params: Mapping[str, Any] | None = None
             ) -> Topology:
    """Expected subscriptions per published topic: each consumer of the standard graph, and
    the recorder; the same in one process and in several."""
    plant_p = scenario.params[PLANT]
    observer_fb = scenario.state_source == "observer"
    pressure = bool(plant_p.get("publish_pressure", False) or plant_p.get("ideal_state_sensor",
                                                                          False))
    truth = bool(plant_p.get("publish_truth", True))
    recorded = [topics.POSITION, topics.ESTIMATE, topics.COMMAND]
    recorded += [topics.TRUTH] if truth else []
    recorded += [topics.PRESSURE_DIFFERENCE] if pressure else []
    recorded += [topics.CLOCK] if timing == LOCKSTEP else []
    common = {**(params or {}), "duration": float(scenario.duration), "timing": timing}
    # lockstep with the observer beside the loop (the controller does not wait for it): the
    # plant waits for its estimates too, or it falls behind and loses samples
    paced = timing == LOCKSTEP and not observer_fb
    overrides = {
        PLANT: {**common, "lockstep.await_estimate": paced,
                "expected_subscribers.position": 3,  # observer, controller, recorder
                "expected_subscribers.pressure_difference":
                    (1 + (not observer_fb)) if pressure else 0,
                "expected_subscribers.truth": 1 if truth else 0,
                "expected_subscribers.clock": 1 if timing == LOCKSTEP else 0},
        OBSERVER: {**common, "expected_subscribers.estimate": 1 + observer_fb + paced},
        CONTROLLER: {**common, "expected_subscribers.command": 3},  # plant, observer, recorder
    }
    declared = rig_specs()  # a node's own section holds only its own parameters (strict)
    overrides = {node: {k: v for k, v in o.items() if k in declared[f"/{node}"]}
                 for node, o in overrides.items()}
    order = [t for t in topics.ALL_TOPICS if t in recorded]
    return Topology(timing, overrides, {t: topics.MESSAGE_TYPES[t] for t in order})


def controller_params(per_node: Mapping[str, Mapping[str, Any]], name: str) -> dict[str, Any]:
    """A further controller node's parameters from a params file: the '/**' values, the
    'hydro_controller' section, then the node's own section on top."""
    def section(node: str) -> dict[str, Any]:
        return dict(next((v for k, v in per_node.items() if k.strip("/") == node), {}))

    return {**section("**"), **section(CONTROLLER), **section(name)}


Progress = Callable[[int, int, float], None]
"""progress(sample, samples, wall seconds since sample 0)."""


class GraphRunner:
    """One run of the graph; a context manager that always stops what it started."""

    claims_rig = True  # claim the rig's names on its domain at start (rig_lock)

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
        run still OK (RunResult.timing_held)."""
        self.config = Path(config)
        self.namespace = topics.check_namespace(namespace)
        if not 0.0 <= max_missed <= 1.0:
            raise ValueError(f"max_missed = {max_missed!r}: allowed a share in [0, 1]")
        self.max_missed = max_missed
        self.params = dict(params or {})
        per_node = load_params_file(self.config)
        self.standby = [n.strip("/") for n in standby]
        for name in self.standby:
            if not NODE_TOKEN.fullmatch(name):
                raise ParameterError("standby", name, "a node name: letters, digits and '_', "
                                     "not starting with a digit")
            if name in NODE_MODULES or name == RECORDER or self.standby.count(name) > 1:
                raise ParameterError("standby", name, "distinct node names other than the rig's")
        self._per_node = per_node
        self.scenario = checked_scenario(self.config, per_node, self.params, duration,
                                         self.standby)
        plant_timing = self.scenario.params[PLANT].get("timing", LOCKSTEP)
        self.timing = timing or str(plant_timing)
        if self.timing not in TIMINGS:
            raise ParameterError("timing", self.timing, f"one of {list(TIMINGS)}")
        self.topology = topology(self.scenario, self.timing, self.params)
        self.out = None if out is None else Path(out)
        self.processes = processes
        self.progress = progress
        self.start_timeout_s = start_timeout_s
        self.stall_timeout_s = stall_timeout_s
        self.log_dir = None if log_dir is None else Path(log_dir)
        self.log_level = log_level
        self.conditions = check_conditions(
            self.scenario.controller, DesignBounds.from_params(self.scenario.params[CONTROLLER]),
            observer_fed=self.scenario.state_source == "observer",
            observer=self.scenario.observer, te=self.scenario.te)
        self._context = context
        self._owns_context = context is None
        self._ns_dir: tempfile.TemporaryDirectory[str] | None = None
        self._writer: BagWriter | None = None
        self._executor: Any = None
        self.nodes: dict[str, Node] = {}
        self.children: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: dict[str, Path] = {}
        self._param_clients: dict[str, AsyncParameterClient] = {}
        # node -> (request, step, names, monotonic time sent)
        self._param_requests: dict[str, tuple[Future, str, list[str], float]] = {}
        self.usage_error = False
        self.parameters: dict[str, dict[str, Any]] = {}
        self.recorder: Recorder | None = None
        self._t0 = time.monotonic()
        self._started = False
        self.stop = StopRequest()
        self._done: Future = Future()
        self._result: RunResult | None = None
        self._last_count, self._last_change = -1, time.monotonic()
        self._actions: list[tuple[int, Callable[[GraphRunner], Any]]] = []
        self.switches: list[SwitchResult] = []
        self.exited: dict[str, int] = {}  # controller children that ended during the run
        self._killed: set[str] = set()  # children ended by kill(): their end is no failure
        self._lock: RigLock | None = None  # this rig's claim of its node names (rig_lock)
        self._released: tuple[Future, float] | None = None  # processes: the start signal
        self._stopped_at: int | None = None  # a stopped run: the samples it reports

    # --- start ---------------------------------------------------------------------------

    def __enter__(self) -> GraphRunner:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    @property
    def context(self) -> Context:
        assert self._context is not None
        return self._context

    def start(self) -> None:
        """Create the context, the recorder and the nodes (or child processes)."""
        if self._started:
            return
        self._started = True
        sweep()  # what a runner killed earlier left in /dev/shm (only a later run can)
        self._shm_before = shm_entries()
        if self._context is None:
            self._context = Context()
            # No rclpy signal handlers: they would shut the context down before the bag is
            # complete. The caller stops a run with request_stop (hydro run installs it).
            rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        self._claim()  # before any node: a refused rig sends nothing, not even an announcement
        if not self.processes:
            self._start_nodes()  # first: a parameter a node rejects leaves no bag behind
        if self.out is not None:
            self._writer = BagWriter(self.out)
            self._writer.add_attachment(self.config.name, self.config.read_bytes(),
                                        "application/yaml")
            self._writer.add_metadata("hydro_run", self._run_metadata())
        self._set_log_level(RECORDER)
        self.recorder = Recorder(self._writer, self.topology.recorded, self.timing,
                                 self.scenario.te, context=self.context,
                                 samples=self.scenario.samples, namespace=self.namespace,
                                 x3_ref=self.scenario.controller.x3_ref)
        self._executor = EventsExecutor(context=self.context)
        self._executor.add_node(self.recorder)
        for name, node in self.nodes.items():
            self._executor.add_node(node)
            self._store_parameters(name, resolved_parameters(node))
        if self.processes:
            self._start_processes()

    def _claim(self) -> None:
        """Claim this rig's node names on its domain (hydro_bringup.running.rig_lock); RigCollision
        (one line: how to run beside it) if another rig holds them."""
        if not self.claims_rig:
            return
        names = [*NODE_MODULES, *self.standby, RECORDER]
        self._lock = RigLock(self.context.get_domain_id(), self.namespace, names,
                             str(self.config))
        try:
            self._lock.acquire()
        except BaseException:
            self._lock = None
            raise

    def _run_metadata(self) -> dict[str, str]:
        s = self.scenario
        return {"config": str(self.config), "timing": self.timing,
                "processes": json.dumps(self.processes), "duration": repr(s.duration),
                "Te": repr(s.te), "samples": str(s.samples), "state_source": s.state_source,
                "controller": type(s.controller).__name__, "namespace": self.namespace,
                **provenance()}

    def _node_args(self) -> list[str]:
        return ["--ros-args", "--params-file", str(self._params_file()),
                *topics.namespace_arguments(self.namespace)]

    def _params_file(self) -> Path:
        """The scenario's parameter file; under a namespace, a copy with its node sections moved
        there (written once, removed by close)."""
        if not self.namespace:
            return self.config
        if self._ns_dir is None:
            self._ns_dir = tempfile.TemporaryDirectory(prefix="hydro-ns-")
            moved = under_namespace(load_params_file(self.config), self.namespace)
            dump_params_file(moved, Path(self._ns_dir.name) / self.config.name)
        return Path(self._ns_dir.name) / self.config.name

    def _start_nodes(self) -> None:
        from hydro_controller.node import ControllerNode
        from hydro_observer.node import ObserverNode
        from hydro_plant.node import PlantNode

        _: type[InProcessPlant] = PlantNode  # mypy: the plant node has what _plant() reads
        for name, cls in ((PLANT, PlantNode), (OBSERVER, ObserverNode),
                          (CONTROLLER, ControllerNode)):
            overrides = [Parameter(k, value=v) for k, v in self.topology.overrides[name].items()]
            self._set_log_level(name)
            node = cls(context=self.context, cli_args=self._node_args(),
                       parameter_overrides=overrides)
            self.nodes[name] = node
        for name in self.standby:
            self._set_log_level(name)
            self.nodes[name] = ControllerNode(
                name, context=self.context, cli_args=self._node_args(),
                parameter_overrides=[Parameter(k, value=v)
                                     for k, v in self._standby_overrides(name).items()])

    def _set_log_level(self, node: str) -> None:
        """In this process: ``log_level`` for the logger of ``node`` (under the namespace)."""
        if self.log_level is not None:
            set_logger_level(".".join([*self.namespace.split("/")[1:], node]),
                             getattr(LoggingSeverity, self.log_level.upper()))

    def _standby_overrides(self, name: str) -> dict[str, Any]:
        """A further controller's parameters: the controller's, its own, the runner's."""
        declared = rig_specs()[f"/{CONTROLLER}"]
        return {**{k: v for k, v in controller_params(self._per_node, name).items()
                   if k in declared},
                **self.topology.overrides[CONTROLLER], "lifecycle.start": INACTIVE}

    def _child_env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env["ROS_DOMAIN_ID"] = str(self.context.get_domain_id())
        env[PARENT_PID_ENV] = str(os.getpid())
        log_dir = self.log_dir
        if log_dir is None:
            base = os.environ.get("ROS_LOG_DIR") or tempfile.gettempdir()
            log_dir = Path(base) / f"hydro-run-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log_dir = log_dir
        env["ROS_LOG_DIR"] = str(log_dir)
        env["PYTHONUNBUFFERED"] = "1"
        here = [str(Path(m.__file__).resolve().parents[1]) for m in _packages() if m.__file__]
        env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(
            here + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]))
        return env

    def _start_processes(self) -> None:
        self._env = self._child_env()
        for name, module in NODE_MODULES.items():
            held = {"start.hold": True} if name == PLANT else {}  # released by _release_plant
            self._spawn(name, module, {**self.topology.overrides[name], **held})
        for name in self.standby:
            self._spawn(name, NODE_MODULES[CONTROLLER], self._standby_overrides(name))

    def _spawn(self, name: str, module: str, params: Mapping[str, Any]) -> None:
        """Start one node process. Its section of a second params file holds the runner's
        parameters: a `-p name:=value` is a '/**' value, which a node's section of CONFIG
        would override."""
        assert self.log_dir is not None and self.recorder is not None
        overrides = self.log_dir / f"overrides_{name}.yaml"
        dump_params_file({f"{self.namespace}/{name}": dict(params)}, overrides)
        cmd = [sys.executable, "-m", module, *self._node_args()]
        if name not in NODE_MODULES:
            cmd += ["-r", f"__node:={name}"]
        cmd += ["--params-file", str(overrides)]
        if self.log_level is not None:
            cmd += ["--log-level", self.log_level]
        log = self.log_dir / f"{name}.log"
        self._logs[name] = log
        with log.open("wb") as sink:
            self.children[name] = subprocess.Popen(
                cmd, env=self._env, stdin=subprocess.DEVNULL, stdout=sink,
                stderr=subprocess.STDOUT, start_new_session=True)
        self._param_clients[name] = AsyncParameterClient(self.recorder, name)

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
        return [n for n in (CONTROLLER, *self.standby) if n not in self._killed]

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
        if not self.processes:
            raise ValueError("kill needs processes=True: nodes in this process cannot die alone")
        self._killed.add(name)
        self.children[name].send_signal(sig)

    def add_node(self, node: Node) -> None:
        """Spin one more node of this runner's context with the graph (a test's probe)."""
        self._executor.add_node(node)

    # --- graph inspection ------------------------------------------------------------------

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
        assert self.recorder is not None
        n = self.scenario.samples
        result = RunResult(self.config, self.out, self.timing, self.processes, n, 0, 0.0, 0.0,
                           self.scenario.te, self.scenario.controller.x3_ref,
                           conditions=list(self.conditions), namespace=self.namespace,
                           max_missed=self.max_missed)
        self._result = result
        done = self._done
        if not self.processes:
            plant_finished = self._plant().finished
            plant_finished.add_done_callback(lambda _: done.done() or done.set_result("plant"))
        # The checks run on a steady timer: spin_until_future_complete's timeout does not
        # return while the executor is busy, and a timer is an event like any other.
        timer = self.recorder.create_timer(TICK_S, self._tick,
                                           clock=Clock(clock_type=ClockType.STEADY_TIME))
        try:
            while not done.done():
                self._executor.spin_until_future_complete(done, timeout_sec=SPIN_S)
                self._tick()
            if self.stop.requested:
                result.interrupted = True
                self._drain_stopped()
            else:
                self._drain(result)
            rec = self.recorder
            if self.progress is not None and rec.first_at is not None and rec.last_at:
                self.progress(rec.counts[rec.x3_topic], n, rec.last_at - rec.first_at)
        except (KeyboardInterrupt, ExternalShutdownException):
            result.interrupted = True
        finally:
            self.recorder.destroy_timer(timer)
        self._collect(result)
        return result

    def request_stop(self, signum: int = signal.SIGINT, frame: Any = None) -> None:
        """Stop the run soon (within TICK_S), keeping what was recorded; safe as a signal
        handler: ``signal.signal(signal.SIGINT, runner.request_stop)``."""
        self.stop.request(signum, frame)

    def _tick(self) -> None:
        """Progress, parameters, errors, the end of the plant, a stop request."""
        assert self.recorder is not None
        rec, result, done = self.recorder, self._result, self._done
        if result is None or done.done():
            return
        now = time.monotonic()
        count = rec.counts[rec.x3_topic]
        if count != self._last_count:
            self._last_count, self._last_change = count, now
        if self.progress is not None and rec.first_at is not None:
            self.progress(count, self.scenario.samples, now - rec.first_at)
        self._poll_parameters()
        self._release_plant()
        while self._actions and rec.newest_sample >= self._actions[0][0]:
            self._actions.pop(0)[1](self)
        if self.stop.requested:
            done.set_result("stop")
            return
        result.error = self._check(rec.first_at is not None, now - self._last_change)
        if result.error is not None:
            done.set_result("error")
        elif self.processes and self._plant_done():
            done.set_result("plant")

    def _release_plant(self) -> None:
        """Processes: let the plant publish sample 0 once the recorder's subscriptions have
        matched their publishers (their side of the match too: a reliable sample sent before
        it is retransmitted only on the writer's next heartbeat, or lost past the history),
        every child's parameters are in (a standby's too: its services answer, so a switch to
        it does not wait on its discovery) and the plant has confirmed what each controller
        announces (:meth:`_unconfirmed`). In one process the plant is never held."""
        if not self.processes:
            return
        released = self._released
        if released is not None:
            future, sent = released
            failed = future.done() and (future.result() is None
                                        or not all(r.successful for r in future.result().results))
            if failed or (not future.done() and time.monotonic() - sent > PARAM_RETRY_S):
                self._released = None  # refused or lost: ask again on the next tick
            return
        assert self.recorder is not None
        ready = all(s.get_publisher_count() >= 1
                    for s in self.recorder.subscriptions_by_topic.values())
        if ready and all(name in self.parameters for name in self._param_clients) \
                and not self._unconfirmed():
            self._released = (self._param_clients[PLANT].set_parameters(
                [Parameter("start.hold", value=False)]), time.monotonic())

    def _unconfirmed(self) -> list[str]:
        """The controllers this runner started whose announced state the plant has not
        confirmed yet (its confirmations on the announcements' topic): until it has, it
        refuses an active controller's commands, and in realtime its watchdog trips at the
        start (a lost get_state response costs lifecycle_check.REQUEST_TIMEOUT_S). One that
        starts unconfigured announces nothing."""
        assert self.recorder is not None
        ns = self.namespace
        confirmed = self.recorder.confirmed.get(f"{ns}/{PLANT}", {})
        announced = self.recorder.announced
        return [n for n in self.controllers() if n in self.children
                and self.parameters.get(n, {}).get("lifecycle.start") != "unconfigured"
                and confirmed.get(f"{ns}/{n}", "") != announced.get(f"{ns}/{n}")]

    def _plant_done(self) -> bool:
        """The plant has sent its final report (or, in processes, exited)."""
        assert self.recorder is not None
        if self.processes:
            return PLANT in self.recorder.finals or self._plant_exit_code() is not None
        return bool(self._plant().finished.done())

    def _check(self, started: bool, since_progress: float) -> str | None:
        """An error that ends the run: a node's ERROR report, a dead child, no progress."""
        assert self.recorder is not None
        if self.recorder.errors and not self._plant_done():
            return self.recorder.errors[0]
        for name, child in self.children.items():
            code = child.poll()
            if code is None or name in self.exited or (name == PLANT and code in (0, 1)):
                continue  # alive, known, or the plant's end (1: diverged)
            if name in self._killed:  # kill(): the plant is the safety, the run carries on
                self.exited[name] = code
                self.recorder.get_logger().warning(
                    f"{name} ended by kill ({_exit_words(code)}); the plant carries on")
                continue
            if code == 2:
                self.usage_error = True
            return self._death(name, code)
        if not started and time.monotonic() - self._t0 > self.start_timeout_s:
            return f"the graph did not start within {self.start_timeout_s:g} s{self._waiting()}"
        if started and since_progress > self.stall_timeout_s:
            return (f"no progress for {self.stall_timeout_s:g} s at sample "
                    f"{self.recorder.counts[self.recorder.x3_topic]}")
        return None

    def _death(self, name: str, code: int) -> str:
        """A child's unexpected end, named at once (which node, how, at which sample)."""
        assert self.recorder is not None
        k = self.recorder.newest_sample
        at = f"at sample {k}" if k >= 0 else "before sample 0"
        if code < 0:
            return f"{name} {_exit_words(code)} {at} (its log: {self._logs.get(name)})"
        return f"{name} {_exit_words(code)} {at}: {self._log_tail(name)}"

    def _plant(self) -> InProcessPlant:
        """The plant node of a one-process run, as what the runner reads of it."""
        return cast(InProcessPlant, self.nodes[PLANT])

    def _waiting(self) -> str:
        if self.processes and self.recorder is not None and self._unconfirmed():
            return f"; the plant has not confirmed the state of {', '.join(self._unconfirmed())}"
        if PLANT not in self.nodes:
            return ""
        missing = self._plant().gate.missing()
        return f"; the plant waits for subscribers on {', '.join(missing)}" if missing else ""

    def _log_tail(self, name: str) -> str:
        """The last line a child wrote (its one-line error, when it failed at start-up)."""
        try:
            lines = self._logs[name].read_text(errors="replace").strip().splitlines()
        except (KeyError, OSError):
            return "(no log)"
        return lines[-1] if lines else "(empty log)"

    def _drain(self, result: RunResult) -> None:
        """After the plant: wait for the recorder's last samples and each node's final report
        (and, with processes, each child's parameters). Lockstep loses nothing, so it waits for
        every sample; realtime (best effort) and a failed run only for the plant's report."""
        assert self.recorder is not None
        rec = self.recorder
        n = self.scenario.samples
        def complete() -> bool:
            self._poll_parameters()
            if self.stop.requested:
                result.interrupted = True
                return True
            if result.error:  # a dead node, no progress: nothing more is coming
                return True
            if PLANT not in rec.finals:
                return self.processes and self._plant_done() and self._plant_exit_known()
            if rec.errors or self._plant_failed():
                return True
            # the recorder takes u_k from the commands of active controllers only: it holds
            # refused commands until an 'active' announcement admits them (the transient-local
            # history may bring a controller's 'inactive' first, its 'active' a moment later)
            arbitration = rec.arbitration
            announced = bool(arbitration.arbiter.active()) or not arbitration.refused
            if self.timing == REALTIME:
                return announced
            # every sample on the truth, every published measurement answered, all reports
            # (but the observer's and controller's last sample may have been dropped)
            published, dropped = self._plant_published()
            needed = {topics.TRUTH: n, topics.POSITION: published, topics.ESTIMATE: published,
                      topics.COMMAND: published}
            nodes = list(NODE_MODULES) if not dropped else [PLANT]
            return (announced
                    and all(rec.counts[t] >= m for t, m in needed.items() if t in rec.counts)
                    and all(name in rec.finals for name in nodes)
                    and all(name in self.parameters for name in NODE_MODULES))

        self.spin_until(complete, DRAIN_S)

    def _drain_stopped(self) -> None:
        """A stopped run reports the samples 0..R-1 its x3 topic had without a hole when it
        stopped: wait (STOP_DRAIN_S at most) for every accounted topic to have them too (the
        answers to the last samples are on their way)."""
        assert self.recorder is not None
        rec = self.recorder
        self._stopped_at = rec.ledgers[rec.x3_topic].contiguous()
        accounted = self._accounted()
        self.spin_until(lambda: not losses(accounted, self._stopped_at or 0,
                                           self._unpublished()), STOP_DRAIN_S)

    def _accounted(self) -> dict[str, SampleLedger]:
        """The rig topics whose every published sample must be in the bag: all of them in
        lockstep; in realtime the truth only (the control path is best effort there: a lost
        sample is an event of the rig, which the plant counts as missing commands)."""
        assert self.recorder is not None
        ledgers = self.recorder.ledgers
        if self.timing == LOCKSTEP:
            return dict(ledgers)
        return {t: ledgers[t] for t in (topics.TRUTH,) if t in ledgers}

    def _unpublished(self) -> dict[str, int]:
        """Samples of each topic the run never published (plant's last report): a sensor's
        dropped samples are not measured, estimated nor answered; a realtime overrun's not even
        published on the truth."""
        assert self.recorder is not None
        report = self.recorder.last_reports().get(PLANT, {})
        try:
            dropped = int(report.get("dropped_samples", 0))
            overruns = int(report.get("overruns", 0))
        except ValueError:
            dropped = overruns = 0
        measured = (topics.POSITION, topics.PRESSURE_DIFFERENCE, topics.ESTIMATE, topics.COMMAND)
        return {t: overruns + (dropped if t in measured else 0) for t in self.recorder.ledgers}

    def _plant_exit_known(self) -> bool:
        """Processes: the plant exited (its final report may have been lost with it)."""
        return self._plant_exit_code() is not None

    def _plant_exit_code(self) -> int | None:
        """Processes: the plant child's exit code, None while it runs (or, for a rig this
        runner did not start, always: hydro_bringup.running.record)."""
        child = self.children.get(PLANT)
        return None if child is None else child.poll()

    def _plant_published(self) -> tuple[int, int]:
        """(measurements published, samples dropped) from the plant's last report."""
        assert self.recorder is not None
        report = self.recorder.last_reports().get(PLANT, {})
        try:
            dropped = int(report.get("dropped_samples", 0))
            return int(report.get("published", self.scenario.samples - dropped)), dropped
        except ValueError:
            return self.scenario.samples, 0

    def _plant_failed(self) -> bool:
        """The plant diverged (in processes: exited with 1)."""
        if self.processes:
            return self._plant_exit_code() == 1
        return self._plant().diverged_at >= 0

    def _poll_parameters(self) -> None:
        """Processes: ask each child for its resolved parameters once its services are up, and
        store them in the bag: list_parameters, get_parameter_types (a declared parameter
        without a value makes get_parameters answer nothing), get_parameters. A request not
        answered within PARAM_RETRY_S is sent again (a response can be lost while the
        service's side of the match is not complete)."""
        now = time.monotonic()
        for name, client in self._param_clients.items():
            if name in self.parameters:
                continue
            pending = self._param_requests.get(name)
            if pending is None:
                if client.services_are_ready():
                    self._param_requests[name] = (client.list_parameters(), "list", [], now)
                continue
            future, step, names, sent = pending
            if not future.done() or future.result() is None:
                if now - sent > PARAM_RETRY_S:
                    del self._param_requests[name]  # start over on the next tick
                continue
            response = future.result()
            if step == "list":
                names = list(response.result.names)
                self._param_requests[name] = (client.get_parameter_types(names), "types", names,
                                              now)
            elif step == "types":
                names = [n for n, t in zip(names, response.types, strict=True)
                         if t != Parameter.Type.NOT_SET.value]
                self._param_requests[name] = (client.get_parameters(names), "values", names, now)
            else:
                values = {k: plain(parameter_value_to_python(v))
                          for k, v in zip(names, response.values, strict=True)}
                self._store_parameters(name, dict(sorted(values.items())))

    def _store_parameters(self, name: str, values: dict[str, Any]) -> None:
        self.parameters[name] = values
        if self._writer is not None:
            self._writer.add_metadata(f"parameters/{name}", _metadata(values))

    def _collect(self, result: RunResult) -> None:
        assert self.recorder is not None
        rec = self.recorder
        te, n = self.scenario.te, self.scenario.samples
        result.usage_error = self.usage_error
        if result.error is None and rec.errors:  # an ERROR report after the plant's last
            result.error = rec.errors[0]  # sample (two controllers active at once) fails too
        result.faults = self.scenario.faults.describe()
        result.log_dir = self.log_dir if self.processes else None
        result.reports = rec.last_reports()
        result.parameters = dict(self.parameters)
        result.counts = dict(rec.counts)
        if rec.first_at is not None and rec.last_at is not None:
            result.setup_s = rec.first_at - self._t0
            result.wall_s = rec.last_at - rec.first_at
        try:
            result.diverged_at = int(result.reports.get(PLANT, {}).get("diverged_at", -1))
        except ValueError:
            result.diverged_at = -1
        if self.processes and self._plant_exit_code() == 1 and result.diverged_at < 0:
            result.diverged_at = 0  # diverged, but its report did not come through
        result.k, result.x3, result.u = rec.series(n)  # the window: a long run's last samples
        result.latency_s = rec.latency_s()
        before = rec.evicted_contiguous  # samples summarised before the window, from 0 on
        contiguous = before + int(np.argmin(np.append(
            result.k == before + np.arange(result.k.size), False)))
        _, dropped = self._plant_published()
        if self.timing == REALTIME:
            result.completed = int(result.k.size) + (rec.summary.count if rec.summary else 0)
        elif rec.x3_topic == topics.TRUTH or not dropped:
            result.completed = contiguous
        else:  # the positions have gaps where samples were dropped: the plant's count
            result.completed = min(n, result.counter(PLANT, "sample"))
        if self._stopped_at is not None:
            result.completed = min(result.completed, self._stopped_at)
        # every sample the run reports, of every accounted topic, is in the bag: a finished run
        # all n of them, an ended one those before where it ended
        finished = (result.error is None and not result.interrupted and result.diverged_at < 0
                    and PLANT in rec.finals)
        accounted = self._accounted()
        result.accounted = list(accounted)
        result.losses = losses(accounted, n if finished else result.completed,
                               self._unpublished())
        saturated = result.counter(PLANT, "saturated")
        if rec.summary is not None:  # longer than the window: the summary, and the window
            rec.summary.extend(result.k, result.x3, result.u)
            result.metrics = rec.summary.result(saturated)
        elif result.k.size >= 2:
            with np.errstate(all="ignore"):  # a diverged run's currents may overflow u**2
                result.metrics = run_metrics(result.k * te, result.x3, result.u,
                                             result.x3_ref, te, saturated)
        if self._writer is not None:
            self._writer.add_metadata("hydro_summary", summary_metadata(result))

    # --- stop ------------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the children, destroy the nodes, close the bag, shut the context down."""
        try:
            self._stop_children()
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
            if self._writer is not None:
                self._writer.close()
                self._writer = None
            if self._owns_context and self._context is not None:
                rclpy.try_shutdown(context=self._context)
                self._context = None
            if self._ns_dir is not None:
                self._ns_dir.cleanup()
                self._ns_dir = None
            if self.children and self._started:
                # A child killed by a signal cannot remove its Fast DDS files, and this
                # process may still map them (a caller's context notices the death ~3 s
                # later): those whose owner's lock is free go now (hydro_bringup.running.shm).
                remove_orphans(self._shm_before)
            if self._lock is not None:
                self._lock.release()
                self._lock = None

    def _stop_children(self) -> None:
        """SIGINT (the nodes exit 0 and Fast DDS cleans up), then SIGTERM, then SIGKILL."""
        alive = dict(self.children)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = {n: c for n, c in alive.items() if c.poll() is None}
            if not alive:
                return
            for child in alive.values():
                try:
                    child.send_signal(sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + STOP_S
            for child in alive.values():
                try:
                    child.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
                except KeyboardInterrupt:  # a second Ctrl-C: escalate now, never orphan
                    break


def _packages() -> list[Any]:
    import hydro_bringup
    import hydro_controller
    import hydro_msgs_py
    import hydro_node_common
    import hydro_observer
    import hydro_plant

    return [hydro_plant, hydro_observer, hydro_controller, hydro_node_common, hydro_msgs_py,
            hydro_bringup]


def _exit_words(code: int) -> str:
    """'exited with code 3' or 'died of SIGKILL' for a Popen return code."""
    if code >= 0:
        return f"exited with code {code}"
    try:
        return f"died of {signal.Signals(-code).name}"
    except ValueError:
        return f"died of signal {-code}"


def _metadata(params: Mapping[str, Any]) -> dict[str, str]:
    """Parameters as an MCAP metadata record: name -> JSON text of the value."""
    return {k: json.dumps(v) for k, v in params.items()}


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


__all__ = ["RECORDER", "GraphRunner", "RunResult", "Topology", "run_graph", "topology"]
