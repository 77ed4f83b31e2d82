"""The rclpy floor of the lockstep loop: the graph's own topics, QoS and messages, no work.

Three stand-in nodes forward CDR bytes exactly as the rig's nodes do in one process (one
Context, one EventsExecutor, raw subscriptions, Fast DDS), but compute nothing: the plant
answers command k with sample k+1's messages, the observer answers position k with estimate
k, the controller answers (position k, estimate k) with command k. Whatever loops/s this
reaches is the most the rig can reach in rclpy with that topology, whatever its Python does;
``hydro bench`` prints it beside the rig's figure (docs/performance.md, where the time goes).

Topologies (messages published, deliveries per sample):

- ``rig``: the graph as recorded today: position, truth, /clock, estimate, command published;
  position to observer, controller, recorder; estimate to controller, recorder; command to
  plant, observer, recorder; truth and /clock to the recorder (5 publishes, 10 deliveries);
- ``rig_tap``: the rig with a recorder that subscribes to the command topic only (truth and
  /clock are still published, to nobody): what a recorder fed in-process with the other
  topics would leave (5 publishes, 6 deliveries);
- ``rig_no_recorder``: the same without the recorder and the topics only it reads (3, 5): what
  a recorder fed in-process (not over DDS) would leave;
- ``ring``: plant -> observer -> controller -> plant, one topic each (3, 3).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.qos import LOCKSTEP, qos_for, recording_qos

TOPOLOGIES: tuple[str, ...] = ("rig", "rig_tap", "rig_no_recorder", "ring")
TE_NS = convert.period_ns(2e-5)


@dataclass(frozen=True)
class FloorFigures:
    topology: str
    samples: int
    loops_per_s: float
    publishes_per_sample: int
    deliveries_per_sample: int


def _wait(executor: Any, done: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.01)
    return True


def measure_floor(topology: str, samples: int = 5000, context: Context | None = None
                  ) -> FloorFigures:
    """Run ``samples`` loops of ``topology`` (TOPOLOGIES) and time them."""
    if topology not in TOPOLOGIES:
        raise ValueError(f"topology must be one of {TOPOLOGIES}; got {topology!r}")
    own = context is None
    ctx = Context() if context is None else context
    if own:
        rclpy.init(context=ctx)
    q = {t: qos_for(t, LOCKSTEP) for t in topics.ALL_TOPICS}
    nodes = [Node(f"floor_{n}", context=ctx) for n in ("plant", "observer", "controller")]
    plant, observer, controller = nodes
    ring = topology == "ring"
    record = topology == "rig"
    tap = topology == "rig_tap"
    state = {"k": 0, "done": False}
    estimates: dict[int, bool] = {}
    positions: dict[int, bool] = {}
    pub_position = plant.create_publisher(JointState, topics.POSITION, q[topics.POSITION])
    pub_truth = plant.create_publisher(JointState, topics.TRUTH, q[topics.TRUTH]) \
        if record or tap else None
    pub_clock = plant.create_publisher(Clock, topics.CLOCK, q[topics.CLOCK]) \
        if record or tap else None
    pub_estimate = observer.create_publisher(JointState, topics.ESTIMATE, q[topics.ESTIMATE])
    pub_command = controller.create_publisher(JointState, topics.COMMAND, q[topics.COMMAND])

    def publish_sample(k: int) -> None:
        if pub_truth is not None and pub_clock is not None:
            pub_truth.publish(cdr.truth_cdr(k, TE_NS, 1.0, 0.0, 0.1, 1.0))
            pub_clock.publish(cdr.clock_cdr(*cdr.stamp(k, TE_NS)))
        pub_position.publish(cdr.position_cdr(k, TE_NS, 0.1))

    def on_command(data: bytes) -> None:
        got = cdr.read_command(data, TE_NS)
        if got is None or got[1] != state["k"]:
            return
        if got[1] + 1 >= samples:
            state["done"] = True
            return
        state["k"] = got[1] + 1
        publish_sample(state["k"])

    def on_position_observer(data: bytes) -> None:
        got = cdr.read_position(data, TE_NS)
        if got is not None:
            pub_estimate.publish(cdr.estimate_cdr(got[0], TE_NS, 1.0, 0.0, 0.1))

    def answer(k: int) -> None:
        if ring or (estimates.pop(k, False) and positions.pop(k, False)):
            pub_command.publish(cdr.command_cdr(k, TE_NS, 0.0))

    def on_estimate(data: bytes) -> None:
        got = cdr.read_estimate(data, TE_NS)
        if got is not None:
            estimates[got[0]] = True
            answer(got[0])

    def on_position_controller(data: bytes) -> None:
        got = cdr.read_position(data, TE_NS)
        if got is not None:
            positions[got[0]] = True
            answer(got[0])

    def ignore(_: bytes) -> None:
        pass

    plant.create_subscription(JointState, topics.COMMAND, on_command, q[topics.COMMAND],
                              raw=True)
    observer.create_subscription(JointState, topics.POSITION, on_position_observer,
                                 q[topics.POSITION], raw=True)
    if ring:
        controller.create_subscription(JointState, topics.ESTIMATE, on_estimate,
                                       q[topics.ESTIMATE], raw=True)
    else:
        observer.create_subscription(JointState, topics.COMMAND, ignore, q[topics.COMMAND],
                                     raw=True)
        controller.create_subscription(JointState, topics.POSITION, on_position_controller,
                                       q[topics.POSITION], raw=True)
        controller.create_subscription(JointState, topics.ESTIMATE, on_estimate,
                                       q[topics.ESTIMATE], raw=True)
    if record or tap:
        recorder = Node("floor_recorder", context=ctx)
        nodes.append(recorder)
        for topic in ((topics.POSITION, topics.TRUTH, topics.CLOCK, topics.ESTIMATE,
                       topics.COMMAND) if record else (topics.COMMAND,)):
            msg_type = Clock if topic == topics.CLOCK else JointState
            recorder.create_subscription(msg_type, topic, ignore,
                                         recording_qos(topic, LOCKSTEP), raw=True)
    executor = EventsExecutor(context=ctx)
    for node in nodes:
        executor.add_node(node)
    want = {pub_position: 1 if ring else 2 + record, pub_estimate: 1 + record,
            pub_command: 1 if ring else 2 + (record or tap)}
    if pub_truth is not None and pub_clock is not None and record:
        want.update({pub_truth: 1, pub_clock: 1})
    try:
        if not _wait(executor, lambda: all(p.get_subscription_count() >= n
                                           for p, n in want.items()), 10.0):
            raise RuntimeError("the floor benchmark's nodes did not match")
        t0 = time.perf_counter()
        publish_sample(0)
        if not _wait(executor, lambda: bool(state["done"]), 120.0):
            raise RuntimeError(f"the floor benchmark stalled at sample {state['k']}")
        wall = time.perf_counter() - t0
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        if own:
            rclpy.try_shutdown(context=ctx)
    pubs, deliveries = {"rig": (5, 10), "rig_tap": (5, 6), "rig_no_recorder": (3, 5),
                        "ring": (3, 3)}[topology]
    return FloorFigures(topology, samples, samples / wall, pubs, deliveries)


if __name__ == "__main__":
    for name in TOPOLOGIES:
        print(measure_floor(name))
