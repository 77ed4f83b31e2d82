"""The same configuration run twice, as the topic graph and composed, each into its own bag."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hydro_bringup.composed.runner import ComposedRunner
from hydro_bringup.rig.verdict import RunResult
from hydro_bringup.running.graph import run_graph


def graph_and_composed(config: Path, tmp_path: Path, duration: float, ros_context: Any
                       ) -> tuple[RunResult, RunResult]:
    """Both runs of ``config`` for ``duration``, bags in tmp_path/graph and tmp_path/composed;
    each must be OK."""
    graph = run_graph(config, tmp_path / "graph", duration=duration, context=ros_context)
    assert graph.ok, graph.status_line()
    with ComposedRunner(config, tmp_path / "composed", duration=duration) as runner:
        composed = runner.run()
    assert composed.ok, composed.status_line()
    return graph, composed
