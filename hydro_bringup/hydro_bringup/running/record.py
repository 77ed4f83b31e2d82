"""``hydro record --out DIR [--namespace NS]``: record a rig that something else started.

The rig's nodes (hydro_plant, hydro_observer, hydro_controller) may come from ``ros2 run``,
``ros2 launch hydro_bringup rig.launch.py``, their console scripts or a ``hydro run`` elsewhere.
``hydro record`` waits for their parameter services, reads their resolved parameters (what the
nodes run with: Te, duration, timing, what the plant publishes), and from them the topics the
runner would record; then the graph runner's own recorder and bookkeeping record them, with
/diagnostics, /parameter_events and each node's parameters, in the bag layout ``hydro run``
writes, so that ``hydro report``, ``hydro replay`` and ``hydro run --from-bag`` take the bag.
It stops when the plant sends its final report (the end of its ``duration``), or on Ctrl-C /
SIGTERM with the bag closed and kept.

Lockstep loses no sample only if the nodes count the recorder among their subscribers before
sample 0. A plant started with ``start.hold:=true`` holds sample 0 until ``hydro record`` has
matched every rig topic and read the parameters, and then releases it (the runner's start
signal); the launch file's ``record:=true`` sets that and the recorder-inclusive
``expected_subscribers.*``. A plant that is already running is recorded from where the
recorder joined, and the summary says how many samples the bag lacks.
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from hydro_bringup.closed_loop.engine import PLANT, Scenario
from hydro_bringup.running.children import Children
from hydro_bringup.running.graph import GraphRunner
from hydro_bringup.running.param_fetch import ParameterFetch
from hydro_bringup.running.processes import ProcessRig
from hydro_bringup.running.progress import ProgressBar
from hydro_bringup.running.recorder import Recorder
from hydro_bringup.running.summary import format_summary
from hydro_bringup.running.topology import NODE_MODULES, RunPlan, topology
from hydro_bringup.usage import EXIT_FAILED, EXIT_OK, Subcommand, default_bag, usage_error
from hydro_msgs_py import topics
from hydro_msgs_py.bag import BagError
from hydro_msgs_py.bag.run_records import RunRecord
from hydro_msgs_py.qos import LOCKSTEP
from hydro_msgs_py.scenario import ScenarioError, dump_params_file, load_params_file
from hydro_node_common import StopRequest
from hydro_plant.params import ParameterError

WAIT_LOG_S = 5.0  # how often the wait for the rig's nodes says what it waits for


class RigRecorder(GraphRunner):
    """A GraphRunner that starts nothing: its recorder joins the rig's running nodes (in
    ``processes`` mode, the children being someone else's)."""

    claims_rig = False  # it joins a rig: the rig's names are its starter's to claim

    def _process_rig(self, children: Children) -> ProcessRig:
        assert self.recorder is not None and self._fetch is not None
        return JoinedRig(self.plan, self.recorder, self._fetch, children, self.controllers,
                         self.parameters)

    def _run_record(self) -> RunRecord:
        record = super()._run_record()
        record["recorded_by"] = "hydro record"
        return record


class JoinedRig(ProcessRig):
    """The rig's processes, someone else's: none started here, the three nodes' parameters
    fetched, a plant that holds sample 0 for us released, its divergence read off its
    reports."""

    def __init__(self, plan: RunPlan, recorder: Recorder, fetch: ParameterFetch,
                 children: Children, controllers: Callable[[], list[str]],
                 parameters: dict[str, dict[str, Any]]) -> None:
        super().__init__(plan, recorder, fetch, children, controllers, parameters)
        self.plant = ReportedPlant(recorder)

    @property
    def log_dir(self) -> Path | None:
        return None  # the nodes log where their starter said

    def start(self) -> None:
        for name in NODE_MODULES:
            self.fetch.add(name)

    def each_tick(self) -> None:
        """Release a plant that holds sample 0 for us; never touch one that does not."""
        if self.parameters.get(PLANT, {}).get("start.hold"):
            super().each_tick()


class ReportedPlant:
    """A plant this recorder did not start (a PlantView): done with its final report, diverged
    if its reports say so."""

    def __init__(self, recorder: Recorder) -> None:
        self.recorder = recorder

    def done(self) -> bool:
        return PLANT in self.recorder.finals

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


def rig_parameters(context: Context, namespace: str, stop: StopRequest
                   ) -> dict[str, dict[str, Any]]:
    """'/<node>' -> resolved parameters of each of the rig's three nodes (waits for their
    services, saying every WAIT_LOG_S which it waits for; KeyboardInterrupt when ``stop`` is
    requested)."""
    node = Node("hydro_record_probe", namespace=namespace or None, context=context,
                start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    found: dict[str, dict[str, Any]] = {}
    fetch = ParameterFetch(node, found.__setitem__)
    for name in NODE_MODULES:
        fetch.add(name)
    try:
        waited = time.monotonic()
        while not fetch.complete():
            fetch.poll()
            _spin(executor, stop)
            if time.monotonic() - waited > WAIT_LOG_S:
                missing = [f"{namespace}/{n}" for n in NODE_MODULES if n not in found]
                print(f"hydro record: waiting for {', '.join(missing)}", file=sys.stderr)
                waited = time.monotonic()
        return {f"/{name}": found[name] for name in NODE_MODULES}
    finally:
        executor.shutdown()
        node.destroy_node()


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=None,
                        help="bag directory to create (default: bags/record-<time>)")
    parser.add_argument("--namespace", default="", metavar="NS",
                        help="the rig's namespace ('/rig1'; default: none)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--verbose", action="store_true",
                        help="the recorder's info messages too (default: warnings and errors)")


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
            dump_params_file(rig_parameters(context, namespace, stop), config)
            try:
                runner = RigRecorder(config, out, processes=True, context=context,
                                     namespace=namespace,
                                     log_level=None if args.verbose else "warn")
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
