"""/hydro/controller/state in the composed rig: the controller faces' announcements, the plant
face's confirmations (:class:`StateTopic`), and the topic in the bag; docs/safety.md,
"Managed controllers and command arbitration".
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.serialization import serialize_message

from hydro_msgs_py import topics
from hydro_msgs_py.arbitration import ACTIVE, CONFIRMED_PREFIX, LAST_ANSWERED_KEY
from hydro_node_common import CONTROLLER_STATE_QOS

UNCONFIGURED = "unconfigured"

Recorder = Callable[[str, bytes], None]
"""Gets each message for the composed bag that no block holds: (rig topic, CDR bytes)
(bag_blocks.EventLog.add)."""


class Lifecycled(Protocol):
    """What :meth:`StateTopic.confirm` reads of a controller face: its lifecycle state."""

    @property
    def lifecycle_state(self) -> str: ...


class StateTopic:
    """The rig's side of /hydro/controller/state.

    The graph's plant confirms each announced state by the controller's lifecycle service and
    republishes it (arbitration.CONFIRMED_PREFIX: what a bag's analysis replays). Here the plant
    face confirms the state the loop takes, between blocks (:meth:`confirm`). The bag holds the
    topic as the graph's recorder records it: what the faces publish goes in as they publish it,
    what anyone else publishes (transient local: also before the rig started) through the plant
    face's subscription, which knows the faces' own messages by their bytes.
    """

    def __init__(self, plant: Node, record: Recorder | None) -> None:
        """``plant``: the plant face, which confirms and subscribes; ``record``: the bag."""
        self._record = record
        self._plant = CONFIRMED_PREFIX + plant.get_fully_qualified_name()
        self._publisher = plant.create_publisher(DiagnosticStatus, topics.CONTROLLER_STATE,
                                                 CONTROLLER_STATE_QOS)
        self._own: Counter[bytes] = Counter()  # published, not heard back yet
        self._lock = threading.Lock()  # the ROS thread and the loop's publish
        self._confirmed: dict[str, tuple[str, int]] = {}  # controller -> (state, last_answered)
        self.heard = 0  # messages of other publishers recorded
        if record is not None:
            plant.create_subscription(DiagnosticStatus, topics.CONTROLLER_STATE, self._heard,
                                      CONTROLLER_STATE_QOS, raw=True)

    def publish(self, publisher: Any, message: DiagnosticStatus) -> None:
        """``message`` on ``publisher`` (a face's, on the topic), and to the bag."""
        data = serialize_message(message)
        if self._record is not None:
            with self._lock:
                self._own[data] += 1
            self._record(topics.CONTROLLER_STATE, data)
        publisher.publish(data)

    def _heard(self, data: bytes) -> None:
        with self._lock:
            own = self._own[data] > 0
            if own:
                self._own[data] -= 1
                if not self._own[data]:
                    del self._own[data]
        if not own and self._record is not None:
            self.heard += 1
            self._record(topics.CONTROLLER_STATE, data)

    def confirm(self, controllers: Mapping[str, Lifecycled], sender: str, k: int) -> None:
        """Before sample ``k`` (a block boundary): confirm each controller whose state changed.

        A controller that leaves 'active' is confirmed with ``last_answered`` the sample before
        ``k``, the last the loop may have commanded under its name.

        Args:
            controllers: the rig's controller faces by fully qualified name.
            sender: the one whose law the loop ran until then.
            k: the next sample the loop computes.
        """
        for name, face in controllers.items():
            state = face.lifecycle_state
            known = self._confirmed.get(name)
            if known is None and state == UNCONFIGURED:  # never announced
                continue
            if known is not None and known[0] == state:
                continue
            last = -1 if known is None else known[1]
            if known is not None and known[0] == ACTIVE and name == sender:
                last = k - 1
            self._confirmed[name] = (state, last)
            self.publish(self._publisher, DiagnosticStatus(
                name=name, message=state, hardware_id=self._plant,
                values=[KeyValue(key=LAST_ANSWERED_KEY, value=str(last))]))
