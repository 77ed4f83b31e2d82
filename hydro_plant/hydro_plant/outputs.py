"""What the plant node publishes for a sample: truth x_k and /clock t_k always (where enabled),
the measurement y_k (position, and the pressure difference where enabled) through the sensor
chain of the faults (hydro_plant.faults), which may drop it.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import FluidPressure, JointState

from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.qos import LOCKSTEP, qos_for
from hydro_node_common import RigNode
from hydro_plant.faults import FaultConfig, SensorChain


class PlantOutputs:
    """The plant's publishers and its sensor chain, from the plant's parameter ``values``."""

    def __init__(self, node: RigNode, values: Mapping[str, Any], timing: str, te_ns: int,
                 faults: FaultConfig) -> None:
        self.te_ns = te_ns
        self.taps, self.tap = node.taps, node.tap  # in-process sinks (RigNode.taps)
        self.sensors = SensorChain(faults) if faults.sensor_active else None
        self.velocity = bool(values["ideal_state_sensor"])  # x2 on the position topic

        def publisher(kind: Any, topic: str, on: bool) -> Any:
            return node.create_publisher(kind, topic, qos_for(topic, timing)) if on else None

        self.position = publisher(JointState, topics.POSITION, True)
        self.pressure = publisher(FluidPressure, topics.PRESSURE_DIFFERENCE,
                                  bool(values["publish_pressure"]) or self.velocity)
        self.truth = publisher(JointState, topics.TRUTH, bool(values["publish_truth"]))
        self.clock = publisher(ClockMsg, topics.CLOCK, timing == LOCKSTEP)
        self._last: tuple[Any, bytes] | None = None  # the last measurement (pressure, position)
        self.expected = [(self.position, values["expected_subscribers.position"]),
                         (self.pressure, values["expected_subscribers.pressure_difference"]),
                         (self.truth, values["expected_subscribers.truth"]),
                         (self.clock, values["expected_subscribers.clock"])]

    @property
    def publishers(self) -> tuple[Any, ...]:
        """The plant's own topics' publishers (None where not published)."""
        return (self.position, self.pressure, self.truth, self.clock)

    def wait_for_acks(self, timeout_s: float, *others: Any) -> None:
        """Give the subscribers of the truth, the measurement (and ``others``) up to
        ``timeout_s`` in all to acknowledge what was published (before the process exits)."""
        deadline = time.monotonic() + timeout_s
        for pub in (self.truth, self.position, self.pressure, *others):
            left = deadline - time.monotonic()
            if pub is not None and left > 0 and pub.get_subscription_count() > 0:
                pub.wait_for_all_acked(Duration(seconds=left))

    def publish(self, k: int, x1: float, x2: float, x3: float, S: float) -> bool:
        """Sample k of the state [x1, x2, x3] (S: the piston area, for the truth's effort S x1);
        False when the sensor dropped the measurement (the truth and /clock still go out)."""
        te_ns, taps = self.te_ns, self.taps
        if self.truth is not None:
            data = cdr.truth_cdr(k, te_ns, x1, x2, x3, S)
            self.truth.publish(data)
            if taps:
                self.tap(topics.TRUTH, data)
        if self.clock is not None:
            data = cdr.clock_cdr(*cdr.stamp(k, te_ns))
            self.clock.publish(data)
            if taps:
                self.tap(topics.CLOCK, data)
        y, pressure = x3, x1
        if self.sensors is not None:
            m = self.sensors.measure(k, x3, x1)
            if m is None:
                return False
            y, pressure = m.position, m.pressure
        msg = convert.pressure_msg(k, te_ns, pressure) if self.pressure is not None else None
        data = cdr.position_cdr(k, te_ns, float(y), x2 if self.velocity else None)
        self._last = (msg, data)
        self._measure(msg, data)
        return True

    def _measure(self, pressure: Any, position: bytes) -> None:
        if pressure is not None:
            self.pressure.publish(pressure)
        self.position.publish(position)
        if self.taps:
            self.tap(topics.POSITION, position)

    def republish(self) -> None:
        """The last measurement again, as it went out (lockstep: a sample re-offered to a
        controller activated while it waited)."""
        if self._last is not None:
            self._measure(*self._last)
