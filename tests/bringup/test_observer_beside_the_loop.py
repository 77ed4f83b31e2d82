"""An observer beside the loop whose gains do not hold at the run's Te (fig5 at 1 ms, gains
for 20 us): the start-up names the (E18) conditions it violates, and once its estimate leaves
the finite numbers the run is FAILED naming the observer and the sample (docs/safety.md,
"An observer beside the loop")."""

from __future__ import annotations

from pathlib import Path

from hydro_bringup.running.graph import run_graph

ROOT = Path(__file__).resolve().parents[2]


def test_an_observer_beside_the_loop_that_diverges_fails_the_run_named(tmp_path: Path) -> None:
    result = run_graph(ROOT / "config" / "fig5.yaml", tmp_path / "bag", duration=6.0,
                       params={"Te": 1e-3})
    violated = [c.equation for c in result.conditions if not c.holds]
    assert any(name.startswith("(E18)") for name in violated), violated
    line = result.status_line()
    assert result.status == "FAILED"
    assert "hydro_observer: the estimate is not finite at sample" in line, line
