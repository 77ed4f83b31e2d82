"""The body of every node's ``main``: checks, init, build, spin, a clean exit code."""

from __future__ import annotations

import os
import re
import signal
import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from hydro_msgs_py.parameters import ParameterError
from hydro_node_common import sched
from hydro_node_common.overrides import (
    check_overrides,
    overridden_plain,
    ros_args_params_files,
)
from hydro_node_common.stop import StopRequest, parent_is_gone

TEARDOWN_S = 10.0
"""The longest a node process may take to destroy its nodes and shut rclpy down, after which
the kernel ends it (SIGALRM's default action, whatever holds the interpreter). Fast DDS 2.14
can deadlock there: a discovery callback for a sibling's departing writer waits on a mutex
while the main thread, destroying the participant, spins in DomainParticipant::set_listener
until that callback ends. A live runner ends such a child itself (Children.stop); an orphan
has nobody else."""


def _one_line(text: str) -> str:
    text = re.sub(r", at /\S+:\d+", "", " ".join(str(text).split()))
    return text.removeprefix("failed to initialize rcl: ")


def run_node_main(
    node_name: str,
    make_node: Callable[[], Node],
    args: Sequence[str] | None,
    errors: tuple[type[Exception], ...],
) -> int:
    """The body of every node's ``main``: init, build, spin, clean exit; returns the exit code.

    0: the node finished (a node with a ``finished`` Future returns when it is done; others
    spin until SIGINT/SIGTERM or an external shutdown). 2: a bad parameter or argument, as one
    line on stderr, no traceback. A node may set ``exit_code`` (the plant: 1 when it diverged).
    """
    return run_nodes_main([(node_name, make_node)], args, errors)


def run_nodes_main(
    nodes: Sequence[tuple[str, Callable[[], Node]]],
    args: Sequence[str] | None,
    errors: tuple[type[Exception], ...],
) -> int:
    """:func:`run_node_main` for several nodes in one process, spun by one executor (a
    component container: their messages to each other never leave the process's DDS
    participant). It returns when the first node with a ``finished`` Future is done, or on
    SIGINT/SIGTERM; the exit code is the largest of the nodes' ``exit_code``."""
    from hydro_msgs_py.scenario import ScenarioError, load_params_file

    label = "+".join(name for name, _ in nodes)
    argv = list(sys.argv if args is None else args)
    stop = StopRequest()
    stop.install()
    for path in ros_args_params_files(argv):
        try:
            load_params_file(path)
        except ScenarioError as exc:
            print(f"{label}: {_one_line(str(exc))}", file=sys.stderr)
            return 2
    for node_name, _ in nodes:
        unknown = check_overrides(node_name, argv)
        if unknown is not None:
            print(f"{node_name}: {_one_line(unknown)}", file=sys.stderr)
            return 2
        for warning in overridden_plain(node_name, argv):
            print(f"{node_name}: {_one_line(warning)}", file=sys.stderr)
    try:  # before rclpy.init, so that the DDS threads inherit it (hydro_node_common.sched)
        refused = sched.apply_from_env(os.environ)
    except ValueError as exc:
        print(f"{label}: {exc}", file=sys.stderr)
        return 2
    if refused is not None:
        print(f"{label}: warning: {refused}", file=sys.stderr)
    try:
        # rclpy's own handlers would shut the context down under our feet: ours stop cleanly
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - RCLError: bad --ros-args
        print(f"{label}: cannot parse the ROS arguments: {_one_line(str(exc))}",
              file=sys.stderr)
        return 2
    built: list[Node] = []
    rejected: tuple[type[Exception], ...] = (ParameterError, *errors)
    try:
        if parent_is_gone():
            return 0
        for node_name, make_node in nodes:
            try:
                built.append(make_node())
            except rejected as exc:
                print(f"{node_name}: {_one_line(str(exc))}", file=sys.stderr)
                return 2
        executor = EventsExecutor()
        for node in built:
            executor.add_node(node)
        stop.watch(built[0])
        done = stop.done
        for node in built:
            finished: Future | None = getattr(node, "finished", None)
            if finished is not None:
                finished.add_done_callback(lambda _: done.done() or done.set_result(None))
        while rclpy.ok() and not done.done():
            # EventsExecutor.spin() without a timeout does not return on a signal.
            executor.spin_until_future_complete(done, timeout_sec=0.1)
        if stop.requested:
            return 0
        for node in built:
            flush = getattr(node, "flush", None)
            if flush is not None and rclpy.ok():
                flush()
        return max(int(getattr(node, "exit_code", 0)) for node in built)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        signal.signal(signal.SIGALRM, signal.SIG_DFL)  # a bounded teardown (TEARDOWN_S)
        signal.setitimer(signal.ITIMER_REAL, TEARDOWN_S)
        for node in reversed(built):
            node.destroy_node()
        rclpy.try_shutdown()
        signal.setitimer(signal.ITIMER_REAL, 0.0)
