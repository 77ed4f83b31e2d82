"""Switch the active controller at runtime: ``hydro switch --to NODE`` (:class:`Switch`), through
the standard lifecycle services only; docs/safety.md, "Managed controllers and command
arbitration" ("Switching").
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future

from hydro_bringup.cli_support import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_USAGE,
    Subcommand,
    node_name,
    positive_float,
)
from hydro_msgs_py import topics
from hydro_node_common import CONTROLLER_STATE_QOS, endpoint_nodes, split_name

POLL_S = 0.01
REQUEST_MATCH_S = 2.0  # how long a switch waits for the plant to hear its requests
TRANSITIONS = {"configure": Transition.TRANSITION_CONFIGURE,
               "activate": Transition.TRANSITION_ACTIVATE,
               "deactivate": Transition.TRANSITION_DEACTIVATE}


@dataclass
class SwitchResult:
    """What a switch did: the transitions, in order, and how long it took."""

    target: str
    steps: list[str] = field(default_factory=list)  # e.g. '/hydro_controller deactivate'
    states: dict[str, str] = field(default_factory=dict)  # each controller's state before
    error: str | None = None
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None


def fully_qualified(name: str) -> str:
    return name if name.startswith("/") else f"/{name}"


class Switch:
    """One break-before-make switch to ``target`` among ``controllers`` (node names);
    ``standby_only``: only configure ``target`` (if unconfigured), leaving it inactive and the
    others as they are.

    Every other active controller is deactivated first, then the target is configured (if it
    was unconfigured) and activated, through the standard lifecycle services only. It runs on
    any node's executor without blocking it (the graph runner uses it from its own recorder
    node, between samples).
    """

    def __init__(self, node: Node, target: str, controllers: Sequence[str],
                 timeout_s: float = 10.0, standby_only: bool = False) -> None:
        self.node = node
        self.standby_only = standby_only
        self.target = fully_qualified(target)
        self.names = sorted({fully_qualified(n) for n in controllers} | {self.target})
        self.timeout_s = timeout_s
        self.result = SwitchResult(self.target)
        self.done: Future = Future()
        self._get = {n: node.create_client(GetState, f"{n}/get_state") for n in self.names}
        self._change = {n: node.create_client(ChangeState, f"{n}/change_state")
                        for n in self.names}
        namespace = self.target.rpartition("/")[0]
        self._requests = node.create_publisher(
            DiagnosticStatus, f"{namespace}{topics.CONTROLLER_REQUESTS}", CONTROLLER_STATE_QOS)
        self._t0 = time.monotonic()
        self._steps: list[tuple[str, str]] = []
        self._timer: Any = node.create_timer(POLL_S, self._wait_for_services,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _finish(self, error: str | None = None) -> None:
        if self.done.done():
            return
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None
        for client in [*self._get.values(), *self._change.values()]:
            self.node.destroy_client(client)
        self.node.destroy_publisher(self._requests)
        self.result.error = error
        self.result.wall_s = time.monotonic() - self._t0
        self.done.set_result(self.result)

    def _wait_for_services(self) -> None:
        missing = [n for n in self.names if not self._get[n].service_is_ready()
                   or not self._change[n].service_is_ready()]
        heard = self._requests.get_subscription_count() > 0 \
            or time.monotonic() - self._t0 > REQUEST_MATCH_S  # no plant to tell: go on
        if not missing and heard:
            assert self._timer is not None
            self.node.destroy_timer(self._timer)
            self._timer = None
            self._ask_states()
        elif time.monotonic() - self._t0 > self.timeout_s:
            self._finish(f"no lifecycle services of {', '.join(missing)} (is the node running, "
                         "and a managed controller?)")

    def _ask_states(self) -> None:
        futures = {n: self._get[n].call_async(GetState.Request()) for n in self.names}

        def collected(_: Future) -> None:
            if not all(f.done() for f in futures.values()) or self.result.states:
                return  # each future calls back; the last one to finish goes on
            states = {n: f.result().current_state for n, f in futures.items()}
            self.result.states = {n: s.label for n, s in states.items()}
            for n, s in states.items():
                if n != self.target and s.id == State.PRIMARY_STATE_ACTIVE \
                        and not self.standby_only:
                    self._steps.append((n, "deactivate"))
            target = states[self.target].id
            if target == State.PRIMARY_STATE_UNCONFIGURED:
                self._steps.append((self.target, "configure"))
            elif target not in (State.PRIMARY_STATE_INACTIVE, State.PRIMARY_STATE_ACTIVE):
                self._finish(f"{self.target} is {states[self.target].label}: it cannot be "
                             "activated")
                return
            if target != State.PRIMARY_STATE_ACTIVE and not self.standby_only:
                self._steps.append((self.target, "activate"))
            self._next()

        for f in futures.values():
            f.add_done_callback(collected)

    def _next(self) -> None:
        if not self._steps:
            self._finish()
            return
        name, label = self._steps.pop(0)
        self._requests.publish(DiagnosticStatus(
            name=name, message=label, hardware_id=self.node.get_fully_qualified_name()))
        request = ChangeState.Request()
        request.transition.id = TRANSITIONS[label]
        future = self._change[name].call_async(request)

        def answered(f: Future) -> None:
            response = f.result()
            if response is None or not response.success:
                self._finish(f"{name} refused the transition {label}")
                return
            self.result.steps.append(f"{name} {label}")
            self._next()

        future.add_done_callback(answered)


class ControllerStates:
    """The controllers a switch may involve: those announced on /hydro/controller/state (name ->
    label) and the managed nodes that publish on the command topic (:meth:`names`)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.states: dict[str, str] = {}
        node.create_subscription(DiagnosticStatus, topics.CONTROLLER_STATE, self._on_msg,
                                 CONTROLLER_STATE_QOS)

    def _on_msg(self, msg: DiagnosticStatus) -> None:
        self.states[msg.name] = msg.message

    def managed_publishers(self) -> list[str]:
        """The command topic's publishers that offer ``<node>/get_state``."""
        found = []
        for name in endpoint_nodes(self.node.get_publishers_info_by_topic(topics.COMMAND)):
            namespace, base = split_name(name)
            try:
                services = self.node.get_service_names_and_types_by_node(base, namespace)
            except Exception:  # noqa: BLE001 - rclpy's NodeNameNonExistentError: it left
                continue
            if any(s == f"{name}/get_state" for s, _ in services):
                found.append(name)
        return found

    def names(self) -> list[str]:
        """Every controller known now, sorted."""
        return sorted({*self.states, *self.managed_publishers()})


class Departures:
    """Which of a switch's controllers ``names`` (fully qualified, ``target`` among them) have
    left the ROS graph: seen in it once, absent now. A name not seen yet is not gone: node
    discovery may lag its services."""

    def __init__(self, names: Sequence[str], target: str) -> None:
        self.names = tuple(sorted({*names, target}))
        self.target = target
        self.seen: set[str] = set()

    def update(self, present: Sequence[str]) -> tuple[str, ...]:
        """The names that have left, given the fully qualified node names ``present`` now."""
        here = set(present)
        self.seen |= here & set(self.names)
        return tuple(n for n in self.names if n in self.seen and n not in here)

    def hopeless(self, left: Sequence[str]) -> bool:
        """Whether a switch cannot end: every controller seen has left, or the target has."""
        return bool(left) and (set(left) >= self.seen or self.target in left)

    def line(self, left: Sequence[str]) -> str:
        """One line on the controllers that left (``left``: :meth:`update`'s answer)."""
        if set(left) >= self.seen:
            return (f"the controllers are gone: {', '.join(left)} left the ROS graph before "
                    "answering (the run has ended?)")
        return f"{', '.join(left)} left the ROS graph before answering"


def graph_names(node: Node) -> list[str]:
    """The fully qualified names of the nodes in ``node``'s ROS graph now."""
    return [f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()]


# --- hydro switch --------------------------------------------------------------------------


ANNOUNCE_GRACE_S = 1.0
"""How long after the first controller is found the others may still be discovered."""

GONE_CHECK_S = 0.25
"""How often a switch under way looks whether its controllers have left the ROS graph."""


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--to", required=True, metavar="NODE", type=node_name,
                        help="the controller node to activate (e.g. hydro_controller_b)")
    parser.add_argument("--timeout", type=positive_float, default=10.0,
                        help="seconds to wait for the controllers and their services")


def switch(args: argparse.Namespace) -> int:
    """``hydro switch``: a :class:`Switch` in a node of its own, among the controllers it finds
    in the ROS graph (the managed nodes on the command topic, and those announced on
    /hydro/controller/state)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    target = fully_qualified(args.to)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node("hydro_switch")
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        announced = ControllerStates(node)
        start = time.monotonic()
        deadline = start + args.timeout
        first: float | None = None  # when the first controller was announced
        # the others' announcements arrive with discovery, as the target's services do
        probe = node.create_client(GetState, f"{target}/get_state")
        known: list[str] = []
        while True:  # the controllers are found with discovery, as the target's services are
            now = time.monotonic()
            known = announced.names()
            if first is None and known:
                first = now
            settled = first is not None and now - first > ANNOUNCE_GRACE_S
            if (probe.service_is_ready() and settled) or now > deadline:
                break
            if settled and target not in known and not probe.service_is_ready():
                print(f"hydro switch: no controller {target}: the controllers in the rig are "
                      f"{', '.join(known)}", file=sys.stderr)
                return EXIT_USAGE
            executor.spin_once(timeout_sec=POLL_S)
        ready = probe.service_is_ready()
        node.destroy_client(probe)
        if not known and not ready:
            print(f"hydro switch: no managed node publishes on {topics.COMMAND} or announces "
                  f"itself on {topics.CONTROLLER_STATE}, and no {target}/get_state within "
                  f"{args.timeout:g} s (is a rig running?)", file=sys.stderr)
            return EXIT_USAGE
        job = Switch(node, target, known, max(0.1, deadline - time.monotonic()))
        departures = Departures(job.names, job.target)
        left = departures.update(graph_names(node))
        end = time.monotonic() + args.timeout + 1.0
        while not job.done.done() and not departures.hopeless(left) \
                and time.monotonic() < end:
            executor.spin_until_future_complete(job.done, timeout_sec=GONE_CHECK_S)
            left = departures.update(graph_names(node))
        result = job.result
        if left and (not job.done.done() or result.error is not None):
            result.error = departures.line(left)
        elif not job.done.done():
            result.error = (f"the lifecycle services of {', '.join(job.names)} did not answer "
                            f"within {args.timeout + 1.0:g} s")
        if result.error is not None:
            print(f"hydro switch: {result.error} (after {time.monotonic() - start:.3g} s)",
                  file=sys.stderr)
            return EXIT_FAILED
        before = ", ".join(f"{n} {s}" for n, s in sorted(result.states.items()))
        print(f"hydro switch: {target} is active ({'; '.join(result.steps) or 'already'}) in "
              f"{result.wall_s * 1e3:.1f} ms; before: {before}")
        return EXIT_OK
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


SUBCOMMAND = Subcommand(
    "switch", "make another managed controller the active one (lifecycle services)", _arguments,
    switch)
