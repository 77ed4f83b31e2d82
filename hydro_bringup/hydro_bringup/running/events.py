"""What cut a run's loop off, from the plant's final report: each watchdog trip (and the hang
behind it), the commands refused by the stamp window as forged, and the controllers changed
by lifecycle calls from outside the rig (docs/safety.md). Pure: reads report values, writes
sentences.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from hydro_plant.stamp_window import parse_senders

DISABLED = "(disabled)"
"""The plant's recovery sender for a trip cleared by disabling the watchdog (timeout 0)."""


def _ints(value: str | None) -> list[int]:
    try:
        return [int(v) for v in (value or "").split()]
    except ValueError:
        return []


@dataclass(frozen=True)
class WatchdogTrip:
    """One trip of the plant's command watchdog."""

    trip: int  # the sample from which the fail-safe current applied
    fed: int | None  # the sample of the last fresh command before it (None: not reported)
    recovered: int | None  # the sample at which a fresh command cleared it (None: never)
    sender: str  # who sent that last fresh command ('none': no command before the trip)
    resumed_by: str  # who sent the command that cleared it ('' when none did)

    def describe(self, te: float) -> str:
        """The trip in one sentence: a hang (the same controller answered again), a handover
        (another one did), or commands that never came back."""
        trip = (f"the watchdog tripped at sample {self.trip} (t = {self.trip * te:.6g} s) and "
                "applied the fail-safe current")
        if self.sender == "none" or self.fed is None:
            who = "no command came" if self.sender == "none" else "the commands stopped"
            until = (f" until sample {self.recovered}" if self.recovered is not None
                     else " to the end of the run")
            return f"{who}: {trip}{until}"
        stopped = (f"{self.sender} stopped answering at sample {self.fed} "
                   f"(t = {self.fed * te:.6g} s)")
        if self.recovered is None:
            return f"{stopped}: {trip} to the end of the run"
        lasted = (self.recovered - self.fed) * te
        if self.resumed_by == DISABLED:
            return f"{stopped}: {trip} until the watchdog was disabled at sample {self.recovered}"
        if self.resumed_by in ("", self.sender):
            return (f"hang or lost link: {stopped} for {lasted:.4g} s: {trip} until sample "
                    f"{self.recovered}")
        return (f"{stopped}: {trip} until {self.resumed_by} commanded at sample "
                f"{self.recovered}, {lasted:.4g} s later")


def watchdog_trips(report: Mapping[str, str]) -> list[WatchdogTrip]:
    """The trips in a plant report (hydro_plant.watchdog.CommandWatchdog.report and the
    plant's ``watchdog_trip_senders``/``watchdog_recovery_senders``); a report that only
    counts them (``watchdog_trips``, the composed rig) gives trips of unknown samples (-1)."""
    trips = _ints(report.get("watchdog_trip_samples"))
    fed = _ints(report.get("watchdog_fed_samples"))
    recovered = _ints(report.get("watchdog_recovered_samples"))
    senders = (report.get("watchdog_trip_senders") or "").split()
    resumed = (report.get("watchdog_recovery_senders") or "").split()
    if not trips:
        count = _ints(report.get("watchdog_trips"))
        return [WatchdogTrip(-1, None, None, "?", "")] * (count[0] if count else 0)
    return [WatchdogTrip(k, fed[i] if i < len(fed) else None,
                         recovered[i] if i < len(recovered) else None,
                         senders[i] if i < len(senders) else "?",
                         resumed[i] if i < len(resumed) else "")
            for i, k in enumerate(trips)]


def foreign_transitions(report: Mapping[str, str]) -> list[str]:
    """The plant's ``foreign_transition_samples`` (``node:state:sample`` each; 'none'), as
    sentences: a controller taken out of 'active' by a lifecycle call from outside the rig."""
    found = []
    for item in (report.get("foreign_transition_samples") or "none").split():
        node, _, rest = item.partition(":")
        state, _, sample = rest.rpartition(":")
        if item != "none" and node and state and sample.isdigit():
            found.append(f"{node} was made {state} at sample {sample} by a lifecycle call "
                         "from outside the rig (not hydro switch or the runner)")
    return found


def loop_events(report: Mapping[str, str], te: float) -> list[str]:
    """The events of a plant report that cut the loop off or forged its commands, each a
    clause of the run's status line: every lifecycle change from outside the rig, every
    watchdog trip (a hang named as one) and the commands refused as stamped for samples not
    yet measured, with their senders."""
    trips = watchdog_trips(report)
    unplaced = sum(trip.trip < 0 for trip in trips)
    events = foreign_transitions(report)
    events += [trip.describe(te) for trip in trips if trip.trip >= 0]
    if unplaced:
        events.append(f"the watchdog tripped {unplaced} time{'s' * (unplaced != 1)} and "
                      "applied the fail-safe current")
    future = parse_senders(report.get("future_senders", ""))
    try:
        count = int(report.get("future_commands", 0))
    except ValueError:
        count = 0
    if count or future:
        named = ", ".join(f"{n} from {s}" for s, n in future.items())
        n = max(count, sum(future.values()))
        events.append(f"refused {n} command{'s' * (n != 1)} stamped for samples the plant "
                      "had not measured (a forged stamp)"
                      + (f": {named}" if named else ""))
    return events
