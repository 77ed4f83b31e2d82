"""The rig as node processes (``processes=True``): what each child is (:class:`ChildSpec`), its
command line and environment, how its end is named and how they all stop (:class:`Children`),
and the runner's side of them (:class:`ProcessRig`: parameters fetched, the plant process's
answers, its release from sample 0); docs/design.md, "Node processes"."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclpy.parameter import Parameter
from rclpy.task import Future

from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT
from hydro_bringup.rig.plan import NODE_MODULES, RunPlan
from hydro_bringup.running.param_fetch import PARAM_RETRY_S, ParameterFetch
from hydro_bringup.running.plant_view import PlantView
from hydro_bringup.running.recorder import Recorder
from hydro_bringup.running.switch import Switch
from hydro_msgs_py.scenario import dump_params_file
from hydro_node_common import PARENT_PID_ENV, sched

STOP_S = 5.0  # grace before a child gets SIGTERM, then SIGKILL


@dataclass(frozen=True)
class ChildSpec:
    """One node process: its node name (also its log's), the module it runs with ``python -m``,
    the parameters the runner adds in the node's own section, and whether the node takes the
    name instead of the module's own (``-r __node:=NAME``, a further controller)."""

    name: str
    module: str
    params: Mapping[str, Any]
    rename: bool = False
    partners: tuple[tuple[str, Mapping[str, Any]], ...] = ()  # more nodes in the process
    executable: tuple[str, ...] = ()  # a command line of its own instead of the module's

    @property
    def nodes(self) -> dict[str, Mapping[str, Any]]:
        """Every node of the process (its own first) with the runner's parameters for it."""
        return {self.name: self.params, **dict(self.partners)}


def command(spec: ChildSpec, node_args: Sequence[str], overrides: Path,
            log_level: str | None) -> list[str]:
    """The child's command line (``node_args``: --ros-args, the scenario's file, the
    namespace)."""
    cmd = [*(spec.executable or (sys.executable, "-m", spec.module)), *node_args]
    if spec.rename:
        cmd += ["-r", f"__node:={spec.name}"]
    cmd += ["--params-file", str(overrides)]
    if log_level is not None:
        cmd += ["--log-level", log_level]
    return cmd


def _packages() -> list[Any]:
    import hydro_bringup
    import hydro_controller
    import hydro_msgs_py
    import hydro_node_common
    import hydro_observer
    import hydro_plant

    return [hydro_plant, hydro_observer, hydro_controller, hydro_node_common, hydro_msgs_py,
            hydro_bringup]


def child_env(domain_id: int, log_dir: Path, rt_priority: int = 0) -> dict[str, str]:
    """The children's environment: this one, on the rig's domain, discovering on this host
    only, logging to ``log_dir``, with the packages of this checkout first on PYTHONPATH, and
    the SCHED_FIFO priority each takes before its rclpy.init (0: none; hydro_node_common.sched)."""
    env = dict(os.environ)
    env[sched.PRIORITY_ENV] = str(rt_priority)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env[PARENT_PID_ENV] = str(os.getpid())
    env["ROS_LOG_DIR"] = str(log_dir)
    env["PYTHONUNBUFFERED"] = "1"
    here = [str(Path(m.__file__).resolve().parents[1]) for m in _packages() if m.__file__]
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(
        here + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]))
    return env


def default_log_dir() -> Path:
    """<ROS_LOG_DIR or the temp dir>/hydro-run-<time>-<pid>."""
    base = os.environ.get("ROS_LOG_DIR") or tempfile.gettempdir()
    return Path(base) / f"hydro-run-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"


def exit_words(code: int) -> str:
    """'exited with code 3' or 'died of SIGKILL' for a Popen return code."""
    if code >= 0:
        return f"exited with code {code}"
    try:
        return f"died of {signal.Signals(-code).name}"
    except ValueError:
        return f"died of signal {-code}"


class Children:
    """The node processes of one run, by node name. ``expected``: per node the exit codes that
    are its normal end (the plant's 0, and 1 when it diverged)."""

    def __init__(self, domain_id: int, node_args: Sequence[str], log_dir: Path | None,
                 log_level: str | None, namespace: str,
                 expected: Mapping[str, tuple[int, ...]], rt_priority: int = 0) -> None:
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: dict[str, Path] = {}
        self.exited: dict[str, int] = {}  # children ended by kill(): their return codes
        self.killed: set[str] = set()  # children ended by kill(): their end is no failure
        self.log_dir = log_dir or default_log_dir()
        self._domain_id = domain_id
        self._node_args = list(node_args)
        self._log_level = log_level
        self._namespace = namespace
        self._expected = dict(expected)
        self._rt_priority = rt_priority
        self._env: dict[str, str] | None = None

    def spawn(self, spec: ChildSpec) -> None:
        """Start one node process, its output to <log dir>/<name>.log."""
        if self._env is None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            self._env = child_env(self._domain_id, self.log_dir, self._rt_priority)
        overrides = self.log_dir / f"overrides_{spec.name}.yaml"
        dump_params_file({f"{self._namespace}/{n}": dict(p) for n, p in spec.nodes.items()},
                         overrides)
        log = self.log_dir / f"{spec.name}.log"
        with log.open("wb") as sink:
            child = subprocess.Popen(
                command(spec, self._node_args, overrides, self._log_level), env=self._env,
                stdin=subprocess.DEVNULL, stdout=sink, stderr=subprocess.STDOUT,
                start_new_session=True)
        for name in spec.nodes:  # the nodes of one process share its Popen and its log
            self.logs[name] = log
            self.procs[name] = child

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """End a child with ``sig``; its end is then no failure of the run (nor that of the
        nodes sharing its process: they end with it)."""
        child = self.procs[name]
        self.killed.update(n for n, c in self.procs.items() if c is child)
        child.send_signal(sig)

    def exit_code(self, name: str) -> int | None:
        """A child's exit code; None while it runs (or if there is no such child)."""
        child = self.procs.get(name)
        return None if child is None else child.poll()

    def unexpected_end(self, sample: int, warn: Callable[[str], None]) -> tuple[str, int] | None:
        """The first child that ended unexpectedly, named (which node, how, at which sample)
        with its exit code; one ended by :meth:`kill` is kept in ``exited`` and ``warn``-ed
        about once (the plant is the safety: the run carries on)."""
        for name, child in self.procs.items():
            code = child.poll()
            if code is None or name in self.exited or code in self._expected.get(name, ()):
                continue
            if name in self.killed:
                self.exited[name] = code
                warn(f"{name} ended by kill ({exit_words(code)}); the plant carries on")
                continue
            return self._death(name, code, sample), code
        return None

    def _death(self, name: str, code: int, sample: int) -> str:
        at = f"at sample {sample}" if sample >= 0 else "before sample 0"
        if code < 0:
            return f"{name} {exit_words(code)} {at} (its log: {self.logs.get(name)})"
        return f"{name} {exit_words(code)} {at}: {self._log_tail(name)}"

    def _log_tail(self, name: str) -> str:
        """The last line a child wrote (its one-line error, when it failed at start-up)."""
        try:
            lines = self.logs[name].read_text(errors="replace").strip().splitlines()
        except (KeyError, OSError):
            return "(no log)"
        return lines[-1] if lines else "(empty log)"

    def stop(self) -> None:
        """SIGINT (the nodes exit 0 and Fast DDS cleans up), then SIGTERM, then SIGKILL."""
        alive = {str(c.pid): c for c in self.procs.values()}  # one entry per process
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


PAIRED_MODULE = "hydro_bringup.running.observer_controller"  # observer + controller


class ProcessRig:
    """One run's node processes. ``controllers()``: the controllers still running (the
    runner's, without those it killed); ``parameters``: what the runner has fetched so far."""

    def __init__(self, plan: RunPlan, recorder: Recorder, fetch: ParameterFetch,
                 children: Children, controllers: Callable[[], list[str]],
                 parameters: dict[str, dict[str, Any]], paired: bool = False) -> None:
        self.plan = plan
        self.paired = paired
        self.recorder = recorder
        self.fetch = fetch
        self.children = children
        self.controllers = controllers
        self.parameters = parameters
        self.plant: PlantView = ChildPlant(children, recorder)
        self.release = PlantRelease(recorder, fetch, f"{plan.namespace}/{PLANT}",
                                    self.announcing, self.must_be)
        self._switches: dict[str, Switch] = {}  # external controller -> its start-up switch

    @property
    def log_dir(self) -> Path | None:
        """The children's ROS_LOG_DIR and output files."""
        return self.children.log_dir

    def specs(self) -> list[ChildSpec]:
        """The plant (holding sample 0 until released), the observer, the controller (or both
        in one process, ``paired``) and the standby controllers."""
        overrides = self.plan.topology.overrides
        specs = [ChildSpec(name, module, {**overrides[name],
                                          **({"start.hold": True} if name == PLANT else {})})
                 for name, module in NODE_MODULES.items()
                 if not (self.paired and name in (OBSERVER, CONTROLLER))]
        if self.paired:  # an observer-fed controller takes the estimate in-process
            observer = dict(overrides[OBSERVER])
            if self.plan.scenario.state_source == "observer":
                observer["expected_subscribers.estimate"] -= 1
            specs.append(ChildSpec(OBSERVER, PAIRED_MODULE, observer,
                                   partners=((CONTROLLER, overrides[CONTROLLER]),)))
        # the plant, the observer, the recorder, the standbys (ours in standby too)
        watching = 3 + len(self.plan.standby) + (self.plan.active != CONTROLLER)
        common = {**{k: v for k, v in overrides[CONTROLLER].items()
                     if k in ("Te", "duration", "timing")},
                  "expected_subscribers.command": watching}
        return specs + [ChildSpec(name, NODE_MODULES[CONTROLLER],
                                  self.plan.standby_overrides(name), rename=True)
                        for name in self.plan.standby] + [
            ChildSpec(name, "", common, rename=True, executable=command)
            for name, command in self.plan.external]

    def start(self) -> None:
        for spec in self.specs():
            self.children.spawn(spec)
            for name in spec.nodes:
                self.fetch.add(name)

    def announcing(self) -> list[str]:
        """The controllers started here that announce their state (one that starts
        unconfigured announces nothing), fully qualified: the plant confirms them before
        sample 0."""
        outside = {name for name, _ in self.plan.external}  # announce nothing
        return [f"{self.plan.namespace}/{n}" for n in self.controllers()
                if n in self.children.procs and n not in outside
                and self.parameters.get(n, {}).get("lifecycle.start") != "unconfigured"]

    def each_tick(self) -> None:
        self._activate()
        self.release.poll()

    def _activate(self) -> None:
        """The external controllers, once their parameters are in and before the plant is
        released: each configured through its lifecycle services (a standby), the one that
        drives the valve from sample 0 activated too."""
        ns = self.plan.namespace
        for name, _ in self.plan.external:
            if name in self._switches or name not in self.parameters:
                continue
            self._switches[name] = Switch(
                self.recorder, f"{ns}/{name}", [f"{ns}/{c}" for c in self.controllers()],
                timeout_s=30.0, standby_only=name != self.plan.active)

    def must_be(self) -> dict[str, str]:
        """The external controllers (which announce nothing) and the state the plant must
        have confirmed each in before sample 0, fully qualified."""
        ns, plan = self.plan.namespace, self.plan
        return {f"{ns}/{n}": "active" if n == plan.active else "inactive"
                for n, _ in plan.external}

    def waiting(self) -> str:
        """What sample 0 still waits for."""
        failed = [f"{n}: {j.result.error}" for n, j in self._switches.items()
                  if j.done.done() and not j.result.ok]
        if failed:
            return "; starting the external controllers failed: " + "; ".join(failed)
        unconfirmed = self.release.unconfirmed()
        if unconfirmed:
            return f"; the plant has not confirmed the state of {', '.join(unconfirmed)}"
        return ""


class ChildPlant:
    """The plant process of a run (``children`` has none for a rig this runner did not
    start: hydro_bringup.running.record_command)."""

    def __init__(self, children: Children, recorder: Recorder) -> None:
        self.children = children
        self.recorder = recorder

    def done(self) -> bool:
        return PLANT in self.recorder.finals or self.exit_code() is not None

    def failed(self) -> bool:
        return self.exit_code() == 1

    def exit_code(self) -> int | None:
        return self.children.exit_code(PLANT)

    def waiting(self) -> str:
        return ""


class PlantRelease:
    """Processes: let the plant publish sample 0 (``start.hold`` false) once the recorder's
    subscriptions have matched their publishers (their side of the match too: a reliable sample
    sent before it is retransmitted only on the writer's next heartbeat, or lost past the
    history), every fetched node's parameters are in (a standby's too: its services answer, so
    a switch to it does not wait on its discovery) and the plant has confirmed what each
    controller announces (:meth:`unconfirmed`). ``controllers()``: the fully qualified names of
    the controllers to wait for."""

    def __init__(self, recorder: Recorder, fetch: ParameterFetch, plant: str,
                 controllers: Callable[[], list[str]],
                 states: Callable[[], dict[str, str]] = dict) -> None:
        self.recorder = recorder
        self.fetch = fetch
        self.plant = plant  # the plant's fully qualified name (its confirmations' sender)
        self.controllers = controllers
        self.states = states  # controllers the plant must have confirmed in these states
        self._sent: tuple[Future, float] | None = None

    def unconfirmed(self) -> list[str]:
        """The controllers whose announced state the plant has not confirmed yet (its
        confirmations on the announcements' topic): until it has, it refuses an active
        controller's commands, and in realtime its watchdog trips at the start (a lost
        get_state response costs lifecycle_check.REQUEST_TIMEOUT_S)."""
        confirmed = self.recorder.confirmed.get(self.plant, {})
        announced = self.recorder.announced
        return [n for n in self.controllers() if confirmed.get(n, "") != announced.get(n)] \
            + [n for n, state in self.states().items() if confirmed.get(n, "") != state]

    def poll(self) -> None:
        """Release the plant when it may start; ask again when a request is refused or lost."""
        if self._sent is not None:
            future, sent = self._sent
            failed = future.done() and (future.result() is None
                                        or not all(r.successful for r in future.result().results))
            if failed or (not future.done() and time.monotonic() - sent > PARAM_RETRY_S):
                self._sent = None  # refused or lost: ask again on the next tick
            return
        ready = all(s.get_publisher_count() >= 1
                    for s in self.recorder.subscriptions_by_topic.values())
        if ready and self.fetch.complete() and not self.unconfirmed():
            request = self.fetch.clients[PLANT].set_parameters(
                [Parameter("start.hold", value=False)])
            self._sent = (request, time.monotonic())


__all__ = ["STOP_S", "ChildPlant", "ChildSpec", "Children", "PlantRelease", "ProcessRig",
           "child_env", "command", "exit_words"]
