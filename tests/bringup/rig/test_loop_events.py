"""What cut a run's loop off is in its verdict (hydro_bringup.rig.verdict): every watchdog
trip, a hang named with its node, sample and duration, and refused forged stamps make the run
DEGRADED at least, whatever --max-missed allows, with the reason in the status line."""

from __future__ import annotations

from pathlib import Path

import pytest

from hydro_bringup.closed_loop.scenario import PLANT
from hydro_bringup.rig.verdict import RunResult, format_summary, loop_events, watchdog_trips

CONFIG = Path(__file__).resolve().parents[3] / "config" / "fig5.yaml"
TE = 1e-3
C = "/hydro_controller"


def _result(report: dict[str, str], **kw: object) -> RunResult:
    result = RunResult(CONFIG, None, "realtime", True, 2000, 2000, 2.0, 0.1, TE, 0.2,
                       max_missed=1.0, **kw)  # type: ignore[arg-type]
    result.reports = {PLANT: report}
    return result


def _trips(trips: str, fed: str, recovered: str, senders: str, resumed: str) -> dict[str, str]:
    return {"watchdog_trips": str(len(trips.split())), "watchdog_trip_samples": trips,
            "watchdog_fed_samples": fed, "watchdog_recovered_samples": recovered,
            "watchdog_trip_senders": senders, "watchdog_recovery_senders": resumed}


@pytest.mark.parametrize(("report", "events"), [
    ({}, []),
    (_trips("", "", "", "", ""), []),
    # a hang: the same controller answers again
    (_trips("350", "300", "2300", C, C),
     [f"hang or lost link: {C} stopped answering at sample 300 (t = 0.3 s) for 2 s: the "
      "watchdog tripped at sample 350 (t = 0.35 s) and applied the fail-safe current until "
      "sample 2300"]),
    # another controller took over (hydro switch after a kill)
    (_trips("350", "300", "800", C, "/standby"),
     [f"{C} stopped answering at sample 300 (t = 0.3 s): the watchdog tripped at sample 350 "
      "(t = 0.35 s) and applied the fail-safe current until /standby commanded at sample 800, "
      "0.5 s later"]),
    # the watchdog disabled live while tripped
    (_trips("350", "300", "900", C, "(disabled)"),
     [f"{C} stopped answering at sample 300 (t = 0.3 s): the watchdog tripped at sample 350 "
      "(t = 0.35 s) and applied the fail-safe current until the watchdog was disabled at "
      "sample 900"]),
    # never came back
    (_trips("350", "300", "", C, ""),
     [f"{C} stopped answering at sample 300 (t = 0.3 s): the watchdog tripped at sample 350 "
      "(t = 0.35 s) and applied the fail-safe current to the end of the run"]),
    # no command ever fed it
    (_trips("50", "0", "", "none", ""),
     ["no command came: the watchdog tripped at sample 50 (t = 0.05 s) and applied the "
      "fail-safe current to the end of the run"]),
    # two trips, each its own clause
    (_trips("350 1400", "300 1350", "400 1500", f"{C} {C}", f"{C} {C}"),
     [f"hang or lost link: {C} stopped answering at sample 300 (t = 0.3 s) for 0.1 s: the "
      "watchdog tripped at sample 350 (t = 0.35 s) and applied the fail-safe current until "
      "sample 400",
      f"hang or lost link: {C} stopped answering at sample 1350 (t = 1.35 s) for 0.15 s: the "
      "watchdog tripped at sample 1400 (t = 1.4 s) and applied the fail-safe current until "
      "sample 1500"]),
    # the composed rig counts its trips only
    ({"watchdog_trips": "2"}, ["the watchdog tripped 2 times and applied the fail-safe current"]),
    # forged stamps refused
    ({"future_commands": "350", "future_senders": f"{C}:350"},
     [f"refused 350 commands stamped for samples the plant had not measured (a forged stamp): "
      f"350 from {C}"]),
    ({"future_commands": "1", "future_senders": f"{C}:1"},
     [f"refused 1 command stamped for samples the plant had not measured (a forged stamp): "
      f"1 from {C}"]),
    ({"future_commands": "0", "future_senders": "none"}, []),
    # a lifecycle call from outside the rig
    ({"foreign_transition_samples": f"{C}:inactive:1234"},
     [f"{C} was made inactive at sample 1234 by a lifecycle call from outside the rig (not "
      "hydro switch or the runner)"]),
    ({"foreign_transition_samples": "none"}, []),
])
def test_each_trip_and_forgery_is_an_event_of_the_verdict(
    report: dict[str, str], events: list[str]
) -> None:
    result = _result(report)
    assert result.events == events == loop_events(report, TE)
    assert result.timing_held  # --max-missed 100 %: no timing verdict
    if events:
        assert result.status == "DEGRADED" and not result.ok
        assert result.status_line() == "DEGRADED: " + "; ".join(events)
        summary = format_summary(result)
        assert f"  events        {events[0]}" in summary
        assert f"  status        DEGRADED: {events[0]}" in summary
    else:
        assert result.status == "OK" and result.status_line() == "OK"


def test_a_failed_run_stays_failed_and_an_event_joins_the_other_reasons() -> None:
    report = _trips("350", "300", "2300", C, C)
    assert _result(report, error="hydro_plant died").status_line() == "FAILED: hydro_plant died"
    late = _result({**report, "missing_commands": "1000", "overruns": "0"})
    late.max_missed = 0.005
    line = late.status_line()
    assert line.startswith("DEGRADED: realtime timing not held: 1000 missing commands")
    assert line.endswith(f"; hang or lost link: {C} stopped answering at sample 300 (t = 0.3 s) "
                         "for 2 s: the watchdog tripped at sample 350 (t = 0.35 s) and applied the "
                         "fail-safe current until sample 2300")


def test_a_report_with_fewer_feeds_than_trips_still_names_each_trip() -> None:
    trips = watchdog_trips({"watchdog_trip_samples": "10 20", "watchdog_fed_samples": "5"})
    assert [(t.trip, t.fed, t.recovered, t.sender) for t in trips] == [
        (10, 5, None, "?"), (20, None, None, "?")]
    assert trips[1].describe(TE) == ("the commands stopped: the watchdog tripped at sample 20 "
                                     "(t = 0.02 s) and applied the fail-safe current to the end "
                                     "of the run")
