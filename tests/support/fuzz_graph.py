"""A live rig graph for message fuzzing (tests/bringup/running/test_fuzz_messages.py,
scripts/fuzz_messages_soak.py): every node that subscribes a rig topic, one context, one
executor, reused across examples.

- hydro_plant (lockstep, fig7, ideal state sensor and pressure published): it waits for the
  command of its sample k, which only the fuzzer sends, so it advances only when an example
  sends an admitted command for k;
- hydro_observer;
- hydro_controller (observer feedback) and hydro_controller_fs (full-state feedback), both
  standby: they subscribe their inputs and compute, and publish nothing;
- /fuzz_controller: a real lifecycle node, active: the one confirmed sender of commands;
- /fuzzer: a bare node with a publisher on every rig topic.

Each message is followed on its topic by a sentinel from the same publisher (reliable, in
order), bad in a known way, so that :meth:`FuzzGraph.settle` knows every subscriber has taken
the message before the counters are compared.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState

from hydro_controller.node import ControllerNode
from hydro_msgs_py import convert, topics
from hydro_msgs_py.qos import LOCKSTEP, qos_for
from hydro_node_common import CONTROLLER_STATE_QOS, DIAGNOSTICS_QOS
from hydro_observer.node import ObserverNode
from hydro_plant.node import PlantNode

CONFIG = Path(__file__).resolve().parents[2] / "config" / "fig7.yaml"
TE = 2e-5
TE_NS = convert.period_ns(TE)
DRIVER = "/fuzz_controller"
STANDBY = ("hydro_controller", "hydro_controller_fs")
TYPES: dict[str, Any] = {
    topics.POSITION: JointState, topics.PRESSURE_DIFFERENCE: FluidPressure,
    topics.TRUTH: JointState, topics.ESTIMATE: JointState, topics.COMMAND: JointState,
    topics.CLOCK: Clock, topics.CONTROLLER_STATE: DiagnosticStatus,
    topics.DIAGNOSTICS: DiagnosticArray,
}


def _qos(topic: str) -> Any:
    if topic == topics.CONTROLLER_STATE:
        return CONTROLLER_STATE_QOS
    if topic == topics.DIAGNOSTICS:
        return DIAGNOSTICS_QOS
    return qos_for(topic, LOCKSTEP)


class FuzzGraph:
    """The nodes of the module docstring, spun by one executor."""

    def __init__(self, context: Context) -> None:
        self.context = context
        self.executor = SingleThreadedExecutor(context=context)
        args = ["--ros-args", "--params-file", str(CONFIG)]
        common = [Parameter("duration", value=1.0)]
        self.plant = PlantNode(context=context, cli_args=args, parameter_overrides=[
            *common, Parameter("ideal_state_sensor", value=True),
            Parameter("publish_pressure", value=True)])
        self.observer = ObserverNode(context=context, cli_args=args, parameter_overrides=[
            *common, Parameter("expected_subscribers.estimate", value=0)])
        standby = [*common, Parameter("lifecycle.start", value="inactive"),
                   Parameter("expected_subscribers.command", value=0)]
        self.controllers = [
            ControllerNode(STANDBY[0], context=context, cli_args=args,
                           parameter_overrides=standby),
            ControllerNode(STANDBY[1], context=context, cli_args=args, parameter_overrides=[
                *standby, Parameter("state_source", value="full_state")])]
        self.driver = LifecycleNode(DRIVER.strip("/"), context=context)
        self.driver.trigger_configure()
        self.driver.trigger_activate()
        self.fuzzer = Node("fuzzer", context=context)
        self.pubs = {t: self.fuzzer.create_publisher(cls, t, _qos(t)) for t, cls in TYPES.items()}
        announce = self.driver.create_publisher(DiagnosticStatus, topics.CONTROLLER_STATE,
                                                CONTROLLER_STATE_QOS)
        announce.publish(DiagnosticStatus(name=DRIVER, message="active"))
        self._announce = announce
        self.nodes: list[Node] = [self.plant, self.observer, *self.controllers, self.driver,
                                  self.fuzzer]
        for node in self.nodes:
            self.executor.add_node(node)
        self._sentinels = 0
        if not self.wait(self._ready, 20.0):
            raise RuntimeError("the fuzz graph did not come up: " + self._waiting())

    def _ready(self) -> bool:
        plant_a = self.plant.arbitration.arbiter
        obs_a = self.observer.arbitration.arbiter
        subscribed = all(self.pubs[t].get_subscription_count() >= n for t, n in (
            (topics.POSITION, 3), (topics.COMMAND, 4), (topics.ESTIMATE, 1),
            (topics.PRESSURE_DIFFERENCE, 1), (topics.CONTROLLER_STATE, 2)))
        known = {DRIVER: "active", **{f"/{n}": "inactive" for n in STANDBY}}
        return subscribed and self.observer.estimated >= 0 and all(
            a.controllers.get(n) is not None and a.controllers[n].state == s
            for a in (plant_a, obs_a) for n, s in known.items())

    def _waiting(self) -> str:
        counts = {t: p.get_subscription_count() for t, p in self.pubs.items()}
        return (f"subscriptions {counts}; plant knows {self.plant.arbitration.arbiter.controllers}"
                f"; observer estimated {self.observer.estimated}")

    def wait(self, predicate: Any, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    # --- publishing ------------------------------------------------------------------------

    def counts(self) -> dict[str, dict[str, int]]:
        """Every rig node's counters, copied."""
        nodes = {"plant": self.plant, "observer": self.observer,
                 **{n.get_name(): n for n in self.controllers}}
        return {name: dict(node.counters.counts) for name, node in nodes.items()}

    def publish(self, topic: str, msg: Any, bad: dict[str, int] | None = None) -> None:
        """``msg`` on ``topic``, then its sentinel; returns once every subscriber took both:
        each reader's bad_messages went up by ``bad[reader]`` (what ``msg`` should add) + 1."""
        before = {r: self._bad(r) for r in SENTINEL_READERS.get(topic, ())}
        self.pubs[topic].publish(msg)
        self._sentinels += 1
        if topic == topics.CONTROLLER_STATE:
            name = f"/sentinel_{self._sentinels}"
            self.pubs[topic].publish(DiagnosticStatus(name=name, message="sentinel"))
            done = lambda: all(name in n.arbitration.claims  # noqa: E731
                               for n in (self.plant, self.observer))
        elif topic in SENTINEL_READERS:
            readers = SENTINEL_READERS[topic]
            more = bad or {}
            self.pubs[topic].publish(sentinel(topic))
            done = lambda: all(self._bad(r) >= before[r] + more.get(r, 0) + 1  # noqa: E731
                               for r in readers)
        else:  # nobody of the rig subscribes it: the diagnostics probe of the plant is enough
            return
        if not self.wait(done, 10.0):
            raise AssertionError(f"the sentinel on {topic} was not taken within 10 s")
        self.wait(lambda: False, 0.005)  # anything else in flight

    def _bad(self, reader: str) -> int:
        node = {"plant": self.plant, "observer": self.observer,
                **{n.get_name(): n for n in self.controllers}}[reader]
        return int(node.counters.counts["bad_messages"])

    def settle(self, names: list[str]) -> bool:
        """Until the plant's and the observer's lifecycle checks of ``names`` are done (those
        of nodes in the graph; the others are retried, and never confirmed)."""
        real = {DRIVER, *(f"/{n}" for n in STANDBY)}
        checks = [self.plant.arbitration.check, self.observer.arbitration.check]
        return self.wait(lambda: not any(c.checking(n) for c in checks for n in names
                                         if n in real), 10.0)

    def close(self) -> None:
        for node in reversed(self.nodes):
            self.executor.remove_node(node)
            machine = getattr(node, "_state_machine", None)
            if machine is not None and node is self.driver:
                machine.destroy_when_not_in_use()
            node.destroy_node()
        self.executor.shutdown()


SENTINEL_READERS: dict[str, tuple[str, ...]] = {
    topics.POSITION: ("observer", *STANDBY),
    topics.COMMAND: ("plant", "observer"),
    topics.ESTIMATE: (STANDBY[0],),
    topics.PRESSURE_DIFFERENCE: (STANDBY[1],),
}
"""The rig nodes that count a sentinel on each topic as a bad message."""


def sentinel(topic: str) -> Any:
    """A message of ``topic``'s type that each reader counts as one bad message."""
    if topic == topics.PRESSURE_DIFFERENCE:
        msg = convert.pressure_msg(0, TE_NS, 0.0)
        msg.header.stamp.nanosec = 1  # not a sample time
        return msg
    msg = JointState(name=["sentinel"])
    return msg


@contextmanager
def fuzz_graph(domain_id: int) -> Iterator[FuzzGraph]:
    """A FuzzGraph in a context of its own on ``domain_id``; everything shut down after."""
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    graph: FuzzGraph | None = None
    try:
        graph = FuzzGraph(context)
        yield graph
    finally:
        if graph is not None:
            graph.close()
        context.try_shutdown()
