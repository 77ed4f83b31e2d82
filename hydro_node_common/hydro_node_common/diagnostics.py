"""A node's reports on /diagnostics: its counters and state, every second and at the end."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Final

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from hydro_msgs_py import topics

DIAGNOSTICS: Final = topics.DIAGNOSTICS

DIAGNOSTICS_QOS: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=50,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""Reliable: the runner reads the final report of each node from it."""

FINAL_KEY: Final = "final"
"""DiagnosticStatus value key: 'true' in a node's last report of a run."""

DIAGNOSTICS_PERIOD_S: Final = 1.0


class Diagnostics:
    """Publishes a node's counters and state on /diagnostics: every second and when asked."""

    def __init__(self, node: Node, values: Callable[[], Mapping[str, Any]],
                 sink: Callable[[DiagnosticArray], None] | None = None) -> None:
        """``sink``: gets each report published too (the composed rig's bag)."""
        self._node = node
        self._values = values
        self._sink = sink
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.level = DiagnosticStatus.OK
        self.message = "running"
        self.stamp: Any = None  # a builtin_interfaces/Time or (sec, nanosec)
        node.create_timer(
            DIAGNOSTICS_PERIOD_S, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def publish(self, final: bool = False) -> None:
        status = DiagnosticStatus(
            level=self.level,
            name=self._node.get_fully_qualified_name(),
            message=self.message,
            hardware_id=self._node.get_name(),
            values=[KeyValue(key=k, value=str(v)) for k, v in self._values().items()]
            + [KeyValue(key=FINAL_KEY, value="true" if final else "false")],
        )
        array = DiagnosticArray(status=[status])
        if isinstance(self.stamp, tuple):  # (sec, nanosec), as the plant keeps it per sample
            array.header.stamp = Time(sec=self.stamp[0], nanosec=self.stamp[1])
        elif self.stamp is not None:
            array.header.stamp = self.stamp
        self.pub.publish(array)
        if self._sink is not None:
            self._sink(array)

    def fail(self, message: str) -> None:
        """Report an error that ends the run (divergence): level ERROR, published at once."""
        self.level = DiagnosticStatus.ERROR
        self.message = message
        self.publish(final=True)


def status_values(status: Any) -> dict[str, str]:
    """key -> value of a DiagnosticStatus."""
    return {kv.key: kv.value for kv in status.values}
