"""Write the small fixture bags of tests/bringup/fixtures/ from direct-engine runs (no ROS).

Usage::

    PYTHONPATH=hydro_plant:hydro_controller:hydro_observer:hydro_msgs_py:hydro_node_common:\
hydro_bringup \
        python scripts/make_fixture_bags.py [--out tests/bringup/fixtures]

Each bag is what the graph records for that scenario
(hydro_bringup.analysis.engine_runs.write_engine_bag:
the topics the plant's parameters enable, the configuration and guard counts as metadata), for
a short run, zstd-compressed so that all of them stay well under 1 MB:

- fig7_observer: config/fig7.yaml (controller on the observer's estimate, 10 mA saturation,
  position-only sensor), 0.02 s;
- fig2_full_state: config/fig2.yaml (full-state feedback, ideal state sensor: position with
  velocity, and pressure difference), 0.02 s;
- graph_fig7: config/fig7.yaml recorded by the ROS 2 graph itself (hydro_bringup.running.graph, in
  process, lockstep), 0.004 s: the layout of a real recording (resolved parameters per node,
  the config file as an attachment, the nodes' last diagnostics counters). Needs rclpy; skipped
  with a message if the graph cannot run.

Existing fixture bags of the same names are replaced.
"""

from __future__ import annotations

import argparse
import os
import shutil
from pathlib import Path

from hydro_bringup.analysis.engine_runs import write_engine_bag
from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
GRAPH_DURATION = 0.004
FIXTURES = {
    "fig7_observer": ("config/fig7.yaml", 0.02),
    "fig2_full_state": ("config/fig2.yaml", 0.02),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "tests/bringup/fixtures")
    args = parser.parse_args()
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    os.chdir(ROOT)  # the bags store the config path relative to the repository
    for name, (config, duration) in FIXTURES.items():
        target = out / name
        if target.exists():
            shutil.rmtree(target)
        scenario = Scenario.from_file(config, duration)
        write_engine_bag(target, scenario, simulate(scenario), config, compression="zstd")
        size = sum(p.stat().st_size for p in target.iterdir())
        print(f"{target}: {scenario.samples} samples, {size / 1024:.0f} KiB")
    target = out / "graph_fig7"
    if target.exists():
        shutil.rmtree(target)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        from hydro_bringup.running.graph import run_graph

        result = run_graph("config/fig7.yaml", target, duration=GRAPH_DURATION)
    except Exception as exc:  # noqa: BLE001 - the engine fixtures stand without it
        print(f"{target}: not recorded ({type(exc).__name__}: {exc})")
        return 1
    size = sum(p.stat().st_size for p in target.iterdir())
    print(f"{target}: {result.completed} samples (graph), {size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
