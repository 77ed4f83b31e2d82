"""The rig's node processes (``processes=True``): how each one starts, how its end is named,
how they all stop.

A child runs ``python -m <module> --ros-args --params-file CONFIG [-r __ns:=NS] [-r
__node:=NAME] --params-file <log dir>/overrides_<name>.yaml [--log-level L]``: the second file
holds the runner's parameters in the node's own section, since a ``-p`` is a '/**' value that a
node section of CONFIG would override. Children get ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
the runner's ROS_DOMAIN_ID and a ROS_LOG_DIR (their output goes to <log dir>/<name>.log), die
with the runner (PR_SET_PDEATHSIG, through PARENT_PID_ENV) and are stopped with SIGINT (then
SIGTERM, then SIGKILL) on every exit path, so that nothing is orphaned and Fast DDS removes its
/dev/shm segments.

How a process runs is said in one place: what it is (:class:`ChildSpec`), its command line
(:func:`command`) and its environment (:func:`child_env`); options such as its scheduling or
several nodes in one process go there.
"""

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


__all__ = ["STOP_S", "ChildSpec", "Children", "child_env", "command", "exit_words"]
