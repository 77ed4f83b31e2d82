"""The rclpy floor benchmark (hydro_bringup.benchmarks.bench_floor): each topology closes its
loop."""

from __future__ import annotations

import time
from typing import Any

import pytest

from hydro_bringup.benchmarks.bench_floor import TOPOLOGIES, measure_floor


@pytest.mark.parametrize("topology", TOPOLOGIES)
def test_every_topology_runs_its_samples(topology: str, ros_context: Any) -> None:
    figures = measure_floor(topology, samples=300, context=ros_context)
    assert figures.topology == topology and figures.samples == 300
    assert figures.loops_per_s > 0
    assert 0 < figures.latency_us["p50"] <= figures.latency_us["p99"] <= figures.latency_us["max"]
    assert figures.deliveries_per_sample >= figures.publishes_per_sample == (
        3 if topology in ("ring", "rig_no_recorder") else 5)


def test_an_unknown_topology_is_refused() -> None:
    with pytest.raises(ValueError, match="topology must be one of"):
        measure_floor("star")


def test_the_processes_layout_closes_the_loop_across_processes(own_domain_context: Any) -> None:
    figures = measure_floor("rig", samples=200, context=own_domain_context, processes=True)
    assert figures.processes and figures.samples == 200 and figures.loops_per_s > 0


def test_sample_0_is_sent_again_until_it_is_answered() -> None:
    """A sample 0 lost before the children's endpoints matched (reliable but volatile) would
    stall the loop for good: _start publishes it again every RESEND_S until command 0 comes."""
    from hydro_bringup.benchmarks import bench_floor

    class Plant:  # answers the third sample 0 only
        def __init__(self) -> None:
            self.k, self.done, self.sent = 0, False, 0

        def publish(self, k: int) -> None:
            assert k == 0
            self.sent += 1
            self.k = 1 if self.sent == 3 else 0

    class Executor:
        def spin_once(self, timeout_sec: float | None = None) -> None:
            time.sleep(timeout_sec or 0.0)

    plant = Plant()
    bench_floor._start(Executor(), plant)  # type: ignore[arg-type]  # noqa: SLF001
    assert plant.sent == 3 and plant.k == 1
