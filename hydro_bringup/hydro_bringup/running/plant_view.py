"""What the runner reads of the plant, the node that owns a run's time: the same questions
(:class:`PlantView`) of a plant node in the runner's own process (:class:`NodePlant`) and of a
plant process (:class:`ChildPlant`); and the release of a plant that holds sample 0
(:class:`PlantRelease`, processes only).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

from rclpy.parameter import Parameter
from rclpy.task import Future

from hydro_bringup.closed_loop.scenario import PLANT
from hydro_bringup.running.children import Children
from hydro_bringup.running.param_fetch import PARAM_RETRY_S, ParameterFetch
from hydro_bringup.running.recorder import Recorder
from hydro_node_common import MatchGate


class InProcessPlant(Protocol):
    """What the runner reads of the plant node it runs in its own process
    (hydro_plant.node.PlantNode): the future of its last sample, its start gate, and the sample
    its state left the physical limits at (-1: never)."""

    finished: Future
    gate: MatchGate
    diverged_at: int


class PlantView(Protocol):
    """The plant as the runner sees it."""

    def done(self) -> bool:
        """It has sent its final report (or, a process, exited)."""

    def failed(self) -> bool:
        """It diverged (a process: exited with 1)."""

    def exit_code(self) -> int | None:
        """A process's exit code; None while it runs, and for a node in this process."""

    def waiting(self) -> str:
        """What it still waits for before sample 0 ('; the plant waits for ...'), or ''."""


class NodePlant:
    """The plant node of a one-process run."""

    def __init__(self, node: InProcessPlant) -> None:
        self.node = node

    def done(self) -> bool:
        return bool(self.node.finished.done())

    def failed(self) -> bool:
        return self.node.diverged_at >= 0

    def exit_code(self) -> int | None:
        return None

    def waiting(self) -> str:
        missing = self.node.gate.missing()
        return f"; the plant waits for subscribers on {', '.join(missing)}" if missing else ""


class ChildPlant:
    """The plant process of a run (``children`` has none for a rig this runner did not
    start: hydro_bringup.running.record_command)."""

    def __init__(self, children: Children, recorder: Recorder) -> None:
        self.children = children
        self.recorder = recorder

    def done(self) -> bool:
        return PLANT in self.recorder.finals or self.exit_code() is not None

    def failed(self) -> bool:
        return self.exit_code() == 1

    def exit_code(self) -> int | None:
        return self.children.exit_code(PLANT)

    def waiting(self) -> str:
        return ""


class PlantRelease:
    """Processes: let the plant publish sample 0 (``start.hold`` false) once the recorder's
    subscriptions have matched their publishers (their side of the match too: a reliable sample
    sent before it is retransmitted only on the writer's next heartbeat, or lost past the
    history), every fetched node's parameters are in (a standby's too: its services answer, so
    a switch to it does not wait on its discovery) and the plant has confirmed what each
    controller announces (:meth:`unconfirmed`). ``controllers()``: the fully qualified names of
    the controllers to wait for."""

    def __init__(self, recorder: Recorder, fetch: ParameterFetch, plant: str,
                 controllers: Callable[[], list[str]],
                 states: Callable[[], dict[str, str]] = dict) -> None:
        self.recorder = recorder
        self.fetch = fetch
        self.plant = plant  # the plant's fully qualified name (its confirmations' sender)
        self.controllers = controllers
        self.states = states  # controllers the plant must have confirmed in these states
        self._sent: tuple[Future, float] | None = None

    def unconfirmed(self) -> list[str]:
        """The controllers whose announced state the plant has not confirmed yet (its
        confirmations on the announcements' topic): until it has, it refuses an active
        controller's commands, and in realtime its watchdog trips at the start (a lost
        get_state response costs lifecycle_check.REQUEST_TIMEOUT_S)."""
        confirmed = self.recorder.confirmed.get(self.plant, {})
        announced = self.recorder.announced
        return [n for n in self.controllers() if confirmed.get(n, "") != announced.get(n)] \
            + [n for n, state in self.states().items() if confirmed.get(n, "") != state]

    def poll(self) -> None:
        """Release the plant when it may start; ask again when a request is refused or lost."""
        if self._sent is not None:
            future, sent = self._sent
            failed = future.done() and (future.result() is None
                                        or not all(r.successful for r in future.result().results))
            if failed or (not future.done() and time.monotonic() - sent > PARAM_RETRY_S):
                self._sent = None  # refused or lost: ask again on the next tick
            return
        ready = all(s.get_publisher_count() >= 1
                    for s in self.recorder.subscriptions_by_topic.values())
        if ready and self.fetch.complete() and not self.unconfirmed():
            request = self.fetch.clients[PLANT].set_parameters(
                [Parameter("start.hold", value=False)])
            self._sent = (request, time.monotonic())


__all__ = ["ChildPlant", "InProcessPlant", "NodePlant", "PlantRelease", "PlantView"]
