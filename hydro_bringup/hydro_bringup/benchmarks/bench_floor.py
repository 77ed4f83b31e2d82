"""The rclpy floor of the lockstep loop: the graph's own topics, QoS and messages, no work.

Stand-in nodes forward CDR bytes as the rig's nodes do but compute nothing, so the loops/s
reached is the most rclpy allows that topology (:data:`TOPOLOGIES`); ``hydro bench`` prints it
beside the rig's figures (docs/performance.md, "What limits each figure").
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hydro_bringup.running.shm import remove_orphans, shm_entries
from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.qos import LOCKSTEP, qos_for, recording_qos

TOPOLOGIES: tuple[str, ...] = ("rig", "rig_tap", "rig_no_recorder", "ring")
"""The topologies measured (messages published, deliveries per sample, as in COUNTS):

- ``rig``: position, truth, /clock, estimate, command published; position to observer,
  controller, recorder; estimate to controller, recorder; command to plant, observer, recorder;
  truth and /clock to the recorder (5 publishes, 10 deliveries);
- ``rig_tap``: the rig with a recorder that subscribes to the command topic only (truth and
  /clock are still published, to nobody): what a recorder fed in-process with the other
  topics leaves (5 publishes, 6 deliveries);
- ``rig_no_recorder``: the same without the recorder and the topics only it reads (3, 5);
- ``ring``: plant -> observer -> controller -> plant, one topic each (3, 3).

The plant answers command k with sample k+1's messages, the observer answers position k with
estimate k, the controller answers (position k, estimate k) with command k.
"""
COUNTS = {"rig": (5, 10), "rig_tap": (5, 6), "rig_no_recorder": (3, 5), "ring": (3, 3)}
TE_NS = convert.period_ns(2e-5)
MATCH_TIMEOUT_S = 20.0
RESEND_S = 0.5  # sample 0 unanswered this long is sent again


@dataclass(frozen=True)
class FloorFigures:
    topology: str
    processes: bool
    samples: int
    loops_per_s: float
    publishes_per_sample: int
    deliveries_per_sample: int
    latency_us: dict[str, float] = field(default_factory=dict)  # p50, p99, max


def _wait(executor: Any, done: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.01)
    return True


def _ignore(_: bytes) -> None:
    pass


def _observer(ctx: Context, topology: str) -> Node:
    node = Node("floor_observer", context=ctx)
    q = qos_for(topics.ESTIMATE, LOCKSTEP)
    pub = node.create_publisher(JointState, topics.ESTIMATE, q)

    def on_position(data: bytes) -> None:
        got = cdr.read_position(data, TE_NS)
        if got is not None:
            pub.publish(cdr.estimate_cdr(got[0], TE_NS, 1.0, 0.0, 0.1))

    node.create_subscription(JointState, topics.POSITION, on_position, q, raw=True)
    if topology != "ring":
        node.create_subscription(JointState, topics.COMMAND, _ignore, q, raw=True)
    return node


def _controller(ctx: Context, topology: str) -> Node:
    node = Node("floor_controller", context=ctx)
    q = qos_for(topics.COMMAND, LOCKSTEP)
    pub = node.create_publisher(JointState, topics.COMMAND, q)
    ring = topology == "ring"
    seen: dict[int, int] = {}

    def answer(k: int) -> None:
        seen[k] = seen.get(k, 0) + 1
        if ring or seen[k] == 2:
            del seen[k]
            pub.publish(cdr.command_cdr(k, TE_NS, 0.0))

    def on_estimate(data: bytes) -> None:
        got = cdr.read_estimate(data, TE_NS)
        if got is not None:
            answer(got[0])

    def on_position(data: bytes) -> None:
        got = cdr.read_position(data, TE_NS)
        if got is not None:
            answer(got[0])

    node.create_subscription(JointState, topics.ESTIMATE, on_estimate, q, raw=True)
    if not ring:
        node.create_subscription(JointState, topics.POSITION, on_position, q, raw=True)
    return node


def _recorder(ctx: Context, topology: str) -> Node:
    node = Node("floor_recorder", context=ctx)
    wanted = (topics.POSITION, topics.TRUTH, topics.CLOCK, topics.ESTIMATE, topics.COMMAND) \
        if topology == "rig" else (topics.COMMAND,)
    for topic in wanted:
        node.create_subscription(Clock if topic == topics.CLOCK else JointState, topic, _ignore,
                                 recording_qos(topic, LOCKSTEP), raw=True)
    return node


ROLES: dict[str, Callable[[Context, str], Node]] = {
    "observer": _observer, "controller": _controller, "recorder": _recorder}


class _Plant:
    """Publishes sample k+1 when command k comes; times the loop."""

    def __init__(self, ctx: Context, topology: str, samples: int) -> None:
        self.node = Node("floor_plant", context=ctx)
        q = {t: qos_for(t, LOCKSTEP) for t in topics.ALL_TOPICS}
        extra = topology in ("rig", "rig_tap")
        self.samples, self.k, self.done = samples, 0, False
        self.sent = np.zeros(samples)
        self.latency = np.zeros(samples)
        self.position = self.node.create_publisher(JointState, topics.POSITION,
                                                   q[topics.POSITION])
        self.truth = self.node.create_publisher(JointState, topics.TRUTH, q[topics.TRUTH]) \
            if extra else None
        self.clock = self.node.create_publisher(Clock, topics.CLOCK, q[topics.CLOCK]) \
            if extra else None
        self.command = self.node.create_subscription(JointState, topics.COMMAND,
                                                     self._on_command, q[topics.COMMAND],
                                                     raw=True)
        record, ring = topology == "rig", topology == "ring"
        self.wanted = [(self.position, 1 if ring else 2 + record)]
        if record and self.truth is not None and self.clock is not None:
            self.wanted += [(self.truth, 1), (self.clock, 1)]

    def ready(self) -> bool:
        return self.command.get_publisher_count() >= 1 and all(
            p.get_subscription_count() >= n for p, n in self.wanted)

    def publish(self, k: int) -> None:
        if self.truth is not None and self.clock is not None:
            self.truth.publish(cdr.truth_cdr(k, TE_NS, 1.0, 0.0, 0.1, 1.0))
            self.clock.publish(cdr.clock_cdr(*cdr.stamp(k, TE_NS)))
        self.sent[k] = time.perf_counter()
        self.position.publish(cdr.position_cdr(k, TE_NS, 0.1))

    def _on_command(self, data: bytes) -> None:
        got = cdr.read_command(data, TE_NS)
        if got is None or got[1] != self.k:
            return
        self.latency[self.k] = time.perf_counter() - self.sent[self.k]
        if self.k + 1 >= self.samples:
            self.done = True
            return
        self.k += 1
        self.publish(self.k)


def _start(executor: Any, plant: _Plant) -> float:
    """Publish sample 0 until it is answered; return the time of the last send. The plant's
    endpoints matching says nothing of the children's among themselves (the observer's
    estimate to the controller): a sample 0 sent before those match is lost (reliable, but
    volatile), so it is sent again every RESEND_S until command 0 comes back. A repeated
    sample 0 is harmless: the plant takes the first command 0 and ignores any other."""
    deadline = time.perf_counter() + MATCH_TIMEOUT_S
    while time.perf_counter() < deadline:
        t0 = time.perf_counter()
        plant.publish(0)
        if _wait(executor, lambda: plant.k > 0 or plant.done, RESEND_S):
            return t0
    raise RuntimeError("the floor benchmark's sample 0 was never answered")


def _child_env(ctx: Context) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(ctx.get_domain_id())
    return env


def measure_floor(topology: str, samples: int = 5000, context: Context | None = None,
                  processes: bool = False) -> FloorFigures:
    """Run ``samples`` loops of ``topology`` and time them.

    The stand-ins use the rig's raw subscriptions, the EventsExecutor and Fast DDS with
    ``config/fastdds_localhost.xml``. The loop latency is the plant's: command k received minus
    sample k published.

    Args:
        topology: one of :data:`TOPOLOGIES`.
        samples: loops to time.
        context: an initialised rclpy context to use; None: one of its own, shut down at the end.
        processes: observer, controller and recorder each in a process of their own (``python
            -m hydro_bringup.benchmarks.bench_floor --role ROLE --topology T``), the plant in
            the calling one: the layout of ``hydro run --processes``.

    Returns:
        The loops per second, the counts per sample and the latency's p50, p99 and max [us].

    Raises:
        ValueError: an unknown topology.
        RuntimeError: the nodes did not match, or the loop stalled.
    """
    if topology not in TOPOLOGIES:
        raise ValueError(f"topology must be one of {TOPOLOGIES}; got {topology!r}")
    own = context is None
    ctx = Context() if context is None else context
    if own:
        rclpy.init(context=ctx)
    roles = ["observer", "controller"] + (["recorder"] if topology in ("rig", "rig_tap")
                                          else [])
    shm_before = shm_entries()
    plant = _Plant(ctx, topology, samples)
    nodes = [plant.node] + ([] if processes else [ROLES[r](ctx, topology) for r in roles])
    children = [subprocess.Popen(
        [sys.executable, "-m", "hydro_bringup.benchmarks.bench_floor", "--role", role, "--topology",
         topology], env=_child_env(ctx), stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        for role in roles] if processes else []
    executor = EventsExecutor(context=ctx)
    for node in nodes:
        executor.add_node(node)
    try:
        if not _wait(executor, plant.ready, MATCH_TIMEOUT_S):
            raise RuntimeError("the floor benchmark's nodes did not match")
        t0 = _start(executor, plant)
        if not _wait(executor, lambda: plant.done, 120.0):
            raise RuntimeError(f"the floor benchmark stalled at sample {plant.k}")
        wall = time.perf_counter() - t0
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        for child in children:
            child.send_signal(signal.SIGINT)
        for child in children:
            try:
                child.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
        if children:  # a child that died without cleaning up leaves its Fast DDS files
            remove_orphans(shm_before)
        if own:
            rclpy.try_shutdown(context=ctx)
    lat = plant.latency * 1e6
    pubs, deliveries = COUNTS[topology]
    return FloorFigures(topology, processes, samples, samples / wall, pubs, deliveries,
                        {"p50": float(np.percentile(lat, 50)),
                         "p99": float(np.percentile(lat, 99)), "max": float(lat.max())})


def _child(role: str, topology: str) -> int:
    """A stand-in node in a process of its own, until SIGINT."""
    rclpy.init()
    node = ROLES[role](rclpy.get_default_context(), topology)
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--role", choices=sorted(ROLES), default=None,
                        help="run one stand-in node (used by processes=True)")
    parser.add_argument("--topology", choices=TOPOLOGIES, default=None)
    parser.add_argument("--processes", action="store_true")
    parser.add_argument("--samples", type=int, default=5000)
    args = parser.parse_args(argv)
    if args.role is not None:
        return _child(args.role, args.topology or "rig")
    for name in [args.topology] if args.topology else TOPOLOGIES:
        print(measure_floor(name, args.samples, processes=args.processes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
