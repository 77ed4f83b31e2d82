"""What the runner reads of the plant, the node that owns a run's time (:class:`PlantView`),
and of a plant node in the runner's own process (:class:`NodePlant`); a plant process's side is
running.processes.ChildPlant."""

from __future__ import annotations

from typing import Protocol

from rclpy.task import Future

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


__all__ = ["InProcessPlant", "NodePlant", "PlantView"]
