"""A composed run without an active controller (hydro_bringup.composed.supervision), on
wall times given by the test: the plant's watchdog rules on the compiled loop."""

from __future__ import annotations

from pathlib import Path

from hydro_bringup.closed_loop.blocks import BlockLoop
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_bringup.composed.supervision import NoController

CONFIG = Path(__file__).resolve().parents[3] / "config"


def test_realtime_holds_then_trips_where_the_timeout_ran_out() -> None:
    """Fed at t0 = 0, then no controller: the loop holds at once, the watchdog trips at
    the first check past watchdog.timeout = 50 ms, and the fail-safe current applies from the
    sample the timeout ran out in (2500 = 50 ms / 20 us), not from the late check's; an active
    controller again releases both."""
    scenario = Scenario.from_file(CONFIG / "fig7.yaml", 0.1)
    loop = BlockLoop(scenario, 100)
    watch = NoController({"watchdog.timeout": 0.05, "watchdog.failsafe_current": -0.001},
                         "realtime", scenario.te)
    watch.start(0.0)
    assert watch.watch(loop, True, 0.0) is False
    loop.step(100)
    assert watch.watch(loop, False, 0.01) is False
    assert loop.holding and not loop.in_failsafe and watch.trips == 0
    loop.step(100)
    watch.watch(loop, False, 0.07)
    assert watch.trips == 1 and loop.in_failsafe
    assert loop._pk.failsafe_from == 2500 and loop._pk.failsafe_current == -0.001
    watch.watch(loop, False, 0.08)
    assert watch.trips == 1  # one trip per episode
    watch.watch(loop, True, 0.09)
    assert not loop.holding and not loop.in_failsafe


def test_lockstep_policies() -> None:
    """'wait' asks the caller to wait (and holds meanwhile), 'failsafe' applies the fail-safe
    current from the next sample, 'hold' only holds; no wall-clock watchdog in lockstep."""
    scenario = Scenario.from_file(CONFIG / "fig7.yaml", 0.01)
    for policy, waits, failsafe in (("wait", True, False), ("failsafe", False, True),
                                    ("hold", False, False)):
        loop = BlockLoop(scenario, 100)
        loop.step(100)
        watch = NoController({"lockstep.on_timeout": policy}, "lockstep", scenario.te)
        assert watch.watch(loop, False, 5.0) is waits
        assert loop.holding and loop.in_failsafe is failsafe
        assert not failsafe or loop._pk.failsafe_from == 100
