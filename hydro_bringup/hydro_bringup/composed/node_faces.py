"""The composed rig's ROS faces: the plant, the observer and the controller as ROS 2 nodes of
the rig process (:class:`Face`, :class:`ControllerFace`), while their cores run in the compiled
loop; docs/design.md, "The composed rig".
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import FluidPressure, JointState

from hydro_bringup.composed.controller_state import Recorder, StateTopic
from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.arbitration import ACTIVE, INACTIVE
from hydro_msgs_py.qos import LOCKSTEP, qos_for
from hydro_node_common import CONTROLLER_STATE_QOS, DIAGNOSTICS, Diagnostics, RigNode
from hydro_node_common.arbitration import state_announcement
from hydro_node_common.specs import Spec, declare

MONITOR_RATE = "composed.monitor_rate"
"""The plant's parameter: the rate [Hz of wall time] of the faces' topics."""
ANNOUNCE_PERIOD_S = 1.0
ECHOES = 4096
"""Commands a controller face remembers having published (4 s at 1 kHz; the plant face's
intake takes them for its echoes: intake.py): more than a lockstep reader's history holds."""
MESSAGE_CLASSES = {topics.TRUTH: JointState, topics.POSITION: JointState,
                   topics.PRESSURE_DIFFERENCE: FluidPressure, topics.CLOCK: ClockMsg,
                   topics.ESTIMATE: JointState, topics.COMMAND: JointState}


class Sample(NamedTuple):
    """The newest sample of the loop, as the faces publish it."""

    k: int
    x: tuple[float, float, float]
    z_hat: tuple[float, float, float]
    u: float
    y: float
    pressure: float
    fresh: bool  # the sensor gave this sample (not dropped)
    commanded: bool  # a controller's law commanded it (one was active)


class Sent:
    """The last ``size`` messages a face published on a topic, as their CDR bytes."""

    def __init__(self, size: int = ECHOES) -> None:
        self._order: deque[bytes] = deque()
        self._set: set[bytes] = set()
        self._size = size

    def add(self, data: bytes) -> None:
        if len(self._order) == self._size:
            self._set.discard(self._order.popleft())
        self._order.append(data)
        self._set.add(data)

    def __contains__(self, data: object) -> bool:
        return data in self._set


class Face(RigNode):
    """One rig node of the composed rig, under the name it has in the topic graph.

    Its parameters are declared from its node's own spec table and the same parameter file, so
    ``ros2 param get`` answers as in the graph; its /diagnostics report holds the loop's
    counters for that node (every second and a final one; each report also to the bag); its
    topics carry the newest sample at the monitoring rate (the plant's
    ``composed.monitor_rate`` of wall time). The bag, not these topics, holds every sample.
    """

    def __init__(self, name: str, specs: Sequence[Spec], report: Callable[[], Mapping[str, Any]],
                 *, context: Any, cli_args: Sequence[str],
                 overrides: Sequence[Parameter], record: Recorder | None = None) -> None:
        self._specs, self._report, self._record = list(specs), report, record
        super().__init__(name, context=context, cli_args=cli_args, parameter_overrides=overrides)

    def _setup(self) -> None:
        self.values = declare(self, self._specs)
        record = self._record
        self.diagnostics = Diagnostics(self, self._report, None if record is None else (
            lambda report: record(DIAGNOSTICS, serialize_message(report))))
        self.publishers_by_topic: dict[str, Any] = {}

    def add_publishers(self, names: Sequence[str], timing: str) -> None:
        for topic in names:
            self.publishers_by_topic[topic] = self.create_publisher(
                MESSAGE_CLASSES[topic], topic, qos_for(topic, timing))

    def publish(self, topic: str, message: Any) -> None:
        publisher = self.publishers_by_topic.get(topic)
        if publisher is not None:
            publisher.publish(message)


class ControllerFace(LifecycleNodeMixin, Face):
    """A controller of the composed rig: a lifecycle node whose activation gives the loop its
    law (``on_active(face)``); its announcements go through ``states``.

    As in the graph it announces its state on /hydro/controller/state, so ``hydro switch --to
    NODE`` finds it and drives its lifecycle services. An activation hands the loop its law at
    the next block boundary (ComposedRunner.switch_to) and the commands carry its name from
    that sample on; the commands it publishes are remembered (``sent``), so that the plant
    face's intake knows its echoes.
    """

    def __init__(self, name: str, specs: Sequence[Spec], report: Callable[[], Mapping[str, Any]],
                 on_active: Callable[[ControllerFace], None], states: StateTopic, *,
                 context: Any, cli_args: Sequence[str], overrides: Sequence[Parameter],
                 record: Recorder | None = None) -> None:
        self._on_active, self._states = on_active, states
        Face.__init__(self, name, specs, report, context=context, cli_args=cli_args,
                      overrides=overrides, record=record)

    def _setup(self) -> None:
        super()._setup()
        self.lifecycle_state = "unconfigured"
        self.answered = -1  # the last sample this controller's law commanded
        self.sent = Sent()  # its commands published, for the plant face's intake
        self.pub_state = self.create_publisher(DiagnosticStatus, topics.CONTROLLER_STATE,
                                               CONTROLLER_STATE_QOS)
        self.create_timer(ANNOUNCE_PERIOD_S, self._reannounce,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _after_setup(self) -> None:
        LifecycleNodeMixin.__init__(self)
        start = self.values.get("lifecycle.start", ACTIVE)
        if start != "unconfigured":
            self.trigger_configure()
        if start == ACTIVE:
            self.trigger_activate()

    def destroy_node(self) -> None:
        machine = getattr(self, "_state_machine", None)
        if machine is not None:
            machine.destroy_when_not_in_use()
        super().destroy_node()

    def publish(self, topic: str, message: Any) -> None:
        if topic == topics.COMMAND:  # remembered first: its echo may come at once
            self.sent.add(message)
        super().publish(topic, message)

    @property
    def active(self) -> bool:
        return self.lifecycle_state == ACTIVE

    def _announce(self, state: str) -> None:
        self.lifecycle_state = state
        self._states.publish(self.pub_state, state_announcement(self, state, self.answered))
        self.diagnostics.publish()

    def _reannounce(self) -> None:
        if self.lifecycle_state != "unconfigured":
            self._states.publish(self.pub_state,
                                 state_announcement(self, self.lifecycle_state, self.answered))

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._announce(INACTIVE)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)
        self._announce(ACTIVE)
        self._on_active(self)
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_deactivate(state)
        self._announce(INACTIVE)
        return result

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._announce("unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._announce("finalized")
        return TransitionCallbackReturn.SUCCESS


def monitor(plant: Face, observer: Face, controller: ControllerFace | None, sample: Sample,
            te_ns: int, S: float, ideal: bool, timing: str) -> None:
    """Publish ``sample`` on the faces' topics, as the graph's nodes publish it (a dropped
    sample: truth and /clock only)."""
    k = sample.k
    x1, x2, x3 = sample.x
    plant.publish(topics.TRUTH, cdr.truth_cdr(k, te_ns, x1, x2, x3, S))
    if timing == LOCKSTEP:
        plant.publish(topics.CLOCK, cdr.clock_cdr(*cdr.stamp(k, te_ns)))
    if not sample.fresh:
        return
    plant.publish(topics.PRESSURE_DIFFERENCE, convert.pressure_msg(k, te_ns, sample.pressure))
    plant.publish(topics.POSITION, cdr.position_cdr(k, te_ns, sample.y, x2 if ideal else None))
    observer.publish(topics.ESTIMATE, cdr.estimate_cdr(k, te_ns, *sample.z_hat))
    if controller is not None and sample.commanded:
        controller.answered = k
        controller.publish(topics.COMMAND, cdr.command_cdr(
            k, te_ns, sample.u, controller.get_fully_qualified_name()))
