"""``hydro record --out DIR [--namespace NS] [--wait S]``: record a rig that something else
started, into the bag layout ``hydro run`` writes; docs/design.md, "hydro record".
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Collection, Iterable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from hydro_bringup.cli_support import EXIT_FAILED, EXIT_OK, Subcommand, default_bag, usage_error
from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT, Scenario
from hydro_bringup.rig.ledger import losses
from hydro_bringup.rig.plan import NODE_MODULES, RunPlan, topology
from hydro_bringup.rig.progress import ProgressBar
from hydro_bringup.rig.verdict import RunResult, format_summary
from hydro_bringup.running.drain import Outcome
from hydro_bringup.running.graph import GraphRunner
from hydro_bringup.running.param_fetch import ParameterFetch
from hydro_bringup.running.processes import Children, ProcessRig
from hydro_bringup.running.recorder import NODE_NAME as RECORDER
from hydro_bringup.running.recorder import Recorder
from hydro_msgs_py import topics
from hydro_msgs_py.bag import BagError
from hydro_msgs_py.bag.options import add_arguments as add_bag_arguments
from hydro_msgs_py.bag.options import bag_options
from hydro_msgs_py.bag.run_records import RunRecord
from hydro_msgs_py.qos import LOCKSTEP
from hydro_msgs_py.scenario import ScenarioError, dump_params_file, load_params_file
from hydro_node_common import CONTROLLER_STATE_QOS, StopRequest, rig_specs
from hydro_plant.params import ParameterError

WAIT_LOG_S = 5.0  # how often the wait for the rig's nodes says what it waits for
WAIT_S = 60.0  # default longest wait for the rig (--wait)
SCAN_S = 0.5  # how often the graph is looked at for controllers and for the plant
SETTLE_S = 1.0  # the rig complete this long before recording starts (more controllers?)
GONE_SCANS = 3  # scans in a row without the plant: it has ended
PROBE = "hydro_record_probe"
RIG_NODES = (PLANT, OBSERVER)  # the rig's own nodes, by name; its controllers by what they do
HOLD_HINT = "start it with start.hold:=true"


class RigNotFound(Exception):
    """No complete rig within the wait: one line, what is there and what is not."""


def declared_controller_parameters() -> list[str]:
    """The names of the parameters hydro_controller declares."""
    return [spec.name for spec in rig_specs().get(f"/{CONTROLLER}", [])]


@dataclass(frozen=True)
class FoundRig:
    """The rig ``hydro record`` found: each node's resolved parameters (relative name ->
    name -> value) and which of its nodes are controllers."""

    parameters: dict[str, dict[str, Any]]
    controllers: tuple[str, ...]

    def ours(self) -> list[str]:
        """The controllers that are hydro_controller (any name): the paper's laws."""
        declared = declared_controller_parameters()
        return [c for c in self.controllers if is_ours(self.parameters.get(c, {}), declared)]

    def scenario(self) -> dict[str, dict[str, Any]]:
        """The parameter file of the run's scenario: the plant's, the observer's and, if one
        is ours, a hydro_controller's (the one named so, else the first) as its section; with
        none of ours, that section has only the plant's run parameters (Te, duration, ...)."""
        ours = self.ours()
        chosen = CONTROLLER if CONTROLLER in ours else (ours[0] if ours else None)
        sections = {f"/{name}": self.parameters[name] for name in RIG_NODES}
        declared = declared_controller_parameters()
        sections[f"/{CONTROLLER}"] = self.parameters[chosen] if chosen is not None else {
            k: v for k, v in self.parameters[PLANT].items() if k in declared}  # Te, duration
        return sections


class RigRecorder(GraphRunner):
    """A GraphRunner that starts nothing: its recorder joins the rig's running nodes (in
    ``processes`` mode, the children being someone else's), ``rig`` what it found there."""

    claims_rig = False  # it joins a rig: the rig's names are its starter's to claim

    def __init__(self, config: Path, out: Path, rig: FoundRig, **options: Any) -> None:
        super().__init__(config, out, processes=True, **options)
        self.rig = rig
        self.found = list(rig.controllers)  # grows as controllers join the graph
        if not rig.ours():  # the paper's gain conditions are of its laws only
            self.plan = replace(self.plan, conditions=())

    def _process_rig(self, children: Children) -> ProcessRig:
        assert self.recorder is not None and self._fetch is not None
        return JoinedRig(self.plan, self.recorder, self._fetch, children, self.controllers,
                         self.parameters, self.found)

    def controllers(self) -> list[str]:
        return list(self.found)

    def _run_record(self) -> RunRecord:
        record = super()._run_record()
        record["recorded_by"] = "hydro record"
        return record

    def _reporting_nodes(self) -> list[str]:
        """The plant, the observer and the controllers that are ours (others send no report)."""
        declared = declared_controller_parameters()
        return [*RIG_NODES, *(c for c in self.found
                              if is_ours(self.parameters.get(c, {}), declared))]

    def _drained(self, outcome: Outcome, result: RunResult) -> bool:
        rig = self._rig
        if isinstance(rig, JoinedRig) and rig.reported.gone and PLANT not in self.recorder_finals():
            return True  # it ended unseen: nothing more comes
        return super()._drained(outcome, result)

    def recorder_finals(self) -> set[str]:
        return set() if self.recorder is None else self.recorder.finals

    def _judge(self, result: RunResult, outcome: Outcome) -> None:
        """A plant that was not held and ran before the recorder's subscriptions matched: what
        the bag lacks, and why (the run's error). Held, or started after the recorder matched,
        the run's own verdict stands."""
        rec, rig = outcome.recorder, self._rig
        held = self.rig.parameters[PLANT].get("start.hold")  # as found: released since
        if held or result.interrupted and rec.first_at is None:
            return
        ledger = rec.ledgers[rec.x3_topic]
        if ledger.contiguous() > 0:
            return  # it has sample 0: the plant started after the recorder matched
        gone = isinstance(rig, JoinedRig) and rig.reported.gone
        try:
            reported = int(rec.last_reports().get(PLANT, {}).get("sample", 0))
        except ValueError:
            reported = 0
        ended = PLANT in rec.finals or gone
        if ledger.next == 0 and not ended and reported <= 0:
            return  # no sample yet, from a plant still there: nothing it missed is known
        end = self.scenario.samples if ended else max(ledger.next, reported)
        result.losses = losses(outcome.accounted(), end, outcome.unpublished())
        if ledger.next == 0:
            missed = f"the bag has none of its {end} samples"
        else:
            first = ledger.holes[0][1] if ledger.holes else ledger.next
            missed = f"the bag lacks samples 0-{first - 1}, has {first}-{ledger.next - 1}"
        result.error = f"the plant ran before the recorder joined ({missed}): {HOLD_HINT}"


class JoinedRig(ProcessRig):
    """The rig's processes, someone else's: none started here, the nodes' parameters fetched
    (controllers that join later too), a plant that holds sample 0 for us released, its
    divergence read off its reports, its end seen in the graph when its report is missed."""

    def __init__(self, plan: RunPlan, recorder: Recorder, fetch: ParameterFetch,
                 children: Children, controllers: Callable[[], list[str]],
                 parameters: dict[str, dict[str, Any]], found: list[str]) -> None:
        super().__init__(plan, recorder, fetch, children, controllers, parameters)
        self.reported = ReportedPlant(recorder)
        self.plant = self.reported
        self.found = found
        self._scanned = 0.0
        self._missed = 0  # scans in a row without the plant, once the graph shows the rig
        self._warm = False  # the recorder's own graph has shown a node of the rig

    @property
    def log_dir(self) -> Path | None:
        return None  # the nodes log where their starter said

    def start(self) -> None:
        for name in (*RIG_NODES, *self.found):
            self.fetch.add(name)

    def each_tick(self) -> None:
        """Look at the graph (new controllers, the plant still there); release a plant that
        holds sample 0 for us, never touch one that does not."""
        now = time.monotonic()
        if now - self._scanned >= SCAN_S:
            self._scanned = now
            self.scan()
        if self.parameters.get(PLANT, {}).get("start.hold"):
            super().each_tick()

    def scan(self) -> None:
        nodes = graph_nodes(self.recorder, self.plan.namespace)
        names = {n.name for n in nodes}
        # found by the probe, but the recorder is a participant of its own whose graph may not
        # show the rig yet: the plant is gone once that graph shows another node of the rig
        # and misses the plant GONE_SCANS scans in a row (one scan may miss a node the graph
        # is still updating)
        ns = self.plan.namespace
        present = f"{ns}/{PLANT}" in names
        self._warm = self._warm or present or bool(
            names & {f"{ns}/{n}" for n in RIG_NODES if n != PLANT})
        self._missed = 0 if present or not self._warm else self._missed + 1
        self.reported.gone = self._missed >= GONE_SCANS
        for name in controllers(nodes, self.plan.namespace, self.recorder.announced,
                                (*RIG_NODES, RECORDER, PROBE)):
            if name not in self.found:
                self.found.append(name)
                self.fetch.add(name)


class ReportedPlant:
    """A plant this recorder did not start (a PlantView): done with its final report, diverged
    if its reports say so."""

    def __init__(self, recorder: Recorder) -> None:
        self.recorder = recorder
        self.gone = False  # no longer in the graph (its final report may never have come)

    def done(self) -> bool:
        return PLANT in self.recorder.finals or self.gone

    def failed(self) -> bool:
        return int(self.recorder.last_reports().get(PLANT, {}).get("diverged_at", -1)) >= 0

    def exit_code(self) -> int | None:
        return None

    def waiting(self) -> str:
        return ""


def recording_overrides(config: Path, duration: float | None = None) -> dict[str, dict[str, Any]]:
    """Per node, the parameters that make a rig started from ``config`` wait for ``hydro
    record`` (the graph runner's own for its children): every publisher counts the recorder
    among its expected subscribers, the plant holds sample 0 until the recorder releases it."""
    scenario = Scenario.from_params(load_params_file(config), duration)
    timing = str(scenario.params[PLANT].get("timing", LOCKSTEP))
    overrides = topology(scenario, timing).overrides
    return {name: {**overrides[name], **({"start.hold": True} if name == PLANT else {})}
            for name in NODE_MODULES}


def _spin(executor: SingleThreadedExecutor, stop: StopRequest) -> None:
    """One short spin; KeyboardInterrupt once Ctrl-C / SIGTERM came (raised here, between
    spins: never from inside the executor, so that rclpy shuts down cleanly)."""
    if stop.requested:
        raise KeyboardInterrupt
    executor.spin_once(timeout_sec=0.1)


def graph_nodes(node: Node, namespace: str) -> list[GraphNode]:
    """The nodes in ``namespace`` as ``node`` sees the graph, with their topics and services."""
    found = []
    for name, node_ns in node.get_node_names_and_namespaces():
        if node_ns != (namespace or "/"):
            continue
        try:
            publishes = node.get_publisher_names_and_types_by_node(name, node_ns)
            subscribes = node.get_subscriber_names_and_types_by_node(name, node_ns)
            services = node.get_service_names_and_types_by_node(name, node_ns)
        except Exception:  # noqa: BLE001 - its entities not known yet, or it just left
            publishes = subscribes = services = []
        found.append(GraphNode(f"{namespace}/{name}", frozenset(t for t, _ in publishes),
                               frozenset(t for t, _ in subscribes),
                               frozenset((s, t) for s, types in services for t in types)))
    return found


def find_rig(context: Context, namespace: str, stop: StopRequest, wait_s: float) -> FoundRig:
    """The rig under ``namespace``: the plant, the observer and at least one controller, each
    one's parameters fetched (saying every WAIT_LOG_S what it waits for). RigNotFound after
    ``wait_s`` (0: no limit); KeyboardInterrupt when ``stop`` is requested."""
    node = Node(PROBE, namespace=namespace or None, context=context,
                start_parameter_services=False)
    announced: set[str] = set()

    def on_state(status: Any) -> None:
        announced.add(str(status.name))

    node.create_subscription(DiagnosticStatus, topics.CONTROLLER_STATE, on_state,
                             CONTROLLER_STATE_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    found: dict[str, dict[str, Any]] = {}
    fetch = ParameterFetch(node, found.__setitem__)
    for name in RIG_NODES:
        fetch.add(name)
    seen: list[str] = []
    present: set[str] = set()
    try:
        started = logged = scanned = time.monotonic()
        ready = 0.0  # since when the rig has been complete
        while True:
            now = time.monotonic()
            if now - scanned >= SCAN_S or not seen:
                scanned = now
                nodes = graph_nodes(node, namespace)
                present = {n.name for n in nodes}
                for name in controllers(nodes, namespace, announced,
                                        (*RIG_NODES, RECORDER, PROBE)):
                    if name not in seen:
                        seen.append(name)
                        fetch.add(name)
            if seen and fetch.complete():
                ready = ready or now
                if now - ready >= SETTLE_S:  # a controller a moment behind is found too
                    return FoundRig(dict(found), tuple(seen))
            else:
                ready = 0.0
            fetch.poll()
            _spin(executor, stop)
            missing = [f"{namespace}/{n}" for n in RIG_NODES if n not in found] + (
                [] if seen else ["a controller"]) + [f"{namespace}/{c}" for c in seen
                                                     if c not in found]
            if wait_s > 0 and now - started > wait_s:
                raise RigNotFound(_not_found(namespace, missing, present, wait_s))
            if now - logged > WAIT_LOG_S:
                print(f"hydro record: waiting for {', '.join(missing)}", file=sys.stderr)
                logged = now
    finally:
        executor.shutdown()
        node.destroy_node()


def _not_found(namespace: str, missing: list[str], present: set[str], wait_s: float) -> str:
    """The one line of a rig not found: what is missing, what is there, and a plant's why."""
    there = sorted(present - {f"{namespace}/{PROBE}"})
    line = (f"no complete rig{f' under {namespace}' if namespace else ''} within {wait_s:g} s: "
            f"no {', '.join(missing)} (in the graph: {', '.join(there) or 'nothing'})")
    if f"{namespace}/{PLANT}" in missing and there:
        line += ("; a plant that ran before the recorder joined has ended with its duration: "
                 f"{HOLD_HINT}")
    return line


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=None,
                        help="bag directory to create (default: bags/record-<time>)")
    parser.add_argument("--namespace", default="", metavar="NS",
                        help="the rig's namespace ('/rig1'; default: none)")
    parser.add_argument("--wait", type=float, default=WAIT_S, metavar="S",
                        help=f"longest wait for the rig's nodes, seconds (default {WAIT_S:g}; "
                             "0: no limit)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--verbose", action="store_true",
                        help="the recorder's info messages too (default: warnings and errors)")
    add_bag_arguments(parser)


def main(args: argparse.Namespace) -> int:
    try:
        namespace = topics.check_namespace(args.namespace)
    except ValueError as exc:
        return usage_error(str(exc))
    out = args.out if args.out is not None else default_bag(Path("record"))
    stop = StopRequest()  # while it waits for the rig: a flag, then the runner's own
    previous = stop.install()
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    bar: ProgressBar | None = None
    try:
        with tempfile.TemporaryDirectory(prefix="hydro-record-") as tmp:
            config = Path(tmp) / "recorded_parameters.yaml"
            try:
                rig = find_rig(context, namespace, stop, args.wait)
            except RigNotFound as exc:
                print(f"hydro record: FAILED: {exc}; nothing recorded", file=sys.stderr)
                return EXIT_FAILED
            dump_params_file(rig.scenario(), config)
            try:
                runner = RigRecorder(config, out, rig, context=context, namespace=namespace,
                                     log_level=None if args.verbose else "warn",
                                     bag_options=bag_options(args))
            except (ParameterError, ScenarioError) as exc:
                return usage_error(f"the rig's parameters: {exc}")
            bar = None if args.quiet else ProgressBar(runner.scenario.te)
            runner.progress = bar
            for sig in previous:
                signal.signal(sig, runner.request_stop)
            if stop.signal is not None:  # came while the runner was being made
                runner.request_stop(stop.signal)
            with runner:
                try:
                    runner.start()
                except BagError as exc:
                    return usage_error(str(exc))
                result = runner.run()
        if bar is not None:
            bar.end()
        result.config = Path(f"the rig under {namespace}" if namespace else "the rig")
        print(format_summary(result).replace("hydro run:", "hydro record:", 1))
        return EXIT_FAILED if result.error is not None or result.diverged_at >= 0 else EXIT_OK
    except KeyboardInterrupt:  # before the rig was found, or while closing
        if bar is not None:
            bar.end()
        print(f"hydro record: interrupted; {out if out.exists() else 'nothing recorded'}",
              file=sys.stderr)
        return EXIT_OK
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        rclpy.try_shutdown(context=context)


SUBCOMMAND = Subcommand(
    "record", "record a running rig (however it was started) to a bag", _arguments, main)


GET_STATE = "lifecycle_msgs/srv/GetState"


@dataclass(frozen=True)
class GraphNode:
    """One node of the graph: its fully qualified name, the topics it publishes and subscribes
    to and its services (name, type), all fully qualified."""

    name: str
    publishes: frozenset[str] = frozenset()
    subscribes: frozenset[str] = frozenset()
    services: frozenset[tuple[str, str]] = frozenset()


def is_controller(node: GraphNode, namespace: str, announced: Collection[str]) -> bool:
    """Whether ``node`` is a controller of the rig under ``namespace``: it publishes on the
    command topic, or it is a managed node (it offers ``<node>/get_state``) that announced
    itself on the controllers' state topic (``announced``: fully qualified names) or takes the
    controllers' inputs (the position or the estimate)."""
    if topics.namespaced(topics.COMMAND, namespace) in node.publishes:
        return True
    if (f"{node.name}/get_state", GET_STATE) not in node.services:
        return False
    inputs = {topics.namespaced(t, namespace) for t in (topics.POSITION, topics.ESTIMATE)}
    return node.name in announced or bool(inputs & node.subscribes)


def controllers(nodes: Iterable[GraphNode], namespace: str, announced: Collection[str],
                exclude: Collection[str]) -> list[str]:
    """The names, relative to ``namespace``, of the controllers among ``nodes`` in that
    namespace (not in it: another rig's), but those in ``exclude`` (relative names), sorted."""
    prefix = f"{namespace}/"
    found = []
    for node in nodes:
        if not node.name.startswith(prefix) or "/" in node.name[len(prefix):]:
            continue
        name = node.name[len(prefix):]
        if name not in exclude and is_controller(node, namespace, announced):
            found.append(name)
    return sorted(found)


def is_ours(parameters: Mapping[str, Any], declared: Collection[str]) -> bool:
    """Whether a controller with these resolved ``parameters`` is hydro_controller (any name):
    it has every parameter hydro_controller declares (``declared``: their names), the law's
    ``variant`` among them."""
    return "variant" in parameters and set(declared) <= set(parameters)

