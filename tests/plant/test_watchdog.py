"""hydro_plant.watchdog alone (no rclpy): the realtime command watchdog's trips, records and
recoveries at given wall times, the lockstep no-answer policy, and the settings' checks.

Times are binary fractions (Te = 2^-10 s, timeouts of 2^-4 s = 64 samples), so every sample
index below is exact arithmetic, not a rounding that could go either way.
"""

from __future__ import annotations

import math
from typing import Any

import pytest

from hydro_plant.pacing import SampleClock
from hydro_plant.params import ParameterError
from hydro_plant.watchdog import (
    ON_TIMEOUT_FAILSAFE,
    ON_TIMEOUT_HOLD,
    ON_TIMEOUT_WAIT,
    CommandWatchdog,
    Safety,
    Verdict,
    realtime_current,
    safety_from_params,
)

TE = 2.0**-10
START = 8.0  # wall time of sample 0
TIMEOUT = 64 * TE


def at(sample: float) -> float:
    """The wall time of (fractional) sample ``sample``."""
    return START + sample * TE


def _watchdog() -> CommandWatchdog:
    return CommandWatchdog(SampleClock(TE, START))


# feeds (in samples), the tick (sample of its wall time, sample k published last), the timeout
# in samples -> the verdict
TRIPS: dict[str, tuple[list[float], float, int, float, Verdict]] = {
    "no feed: not yet at the timeout": ([], 64.0, 63, 64, Verdict(None)),
    "no feed: counted from the start": ([], 64.5, 64, 64, Verdict(64, tripped=True)),
    "a feed before the start counts from the start": ([-100.0], 64.5, 64, 64,
                                                      Verdict(64, tripped=True)),
    "fed in time": ([10.25], 74.0, 73, 64, Verdict(None)),
    "the timeout runs out in the feed's sample + 64": ([10.25], 74.5, 74, 64,
                                                       Verdict(74, tripped=True)),
    "the last feed counts": ([0.5, 30.5, 100.5], 164.75, 164, 64, Verdict(164, tripped=True)),
    "a late tick places the trip where it ran out": ([10.25], 200.0, 74, 64,
                                                     Verdict(74, tripped=True)),
    "a late tick with samples already integrated: from k on": ([10.25], 200.0, 120, 64,
                                                               Verdict(120, tripped=True)),
    "never beyond the sample due": ([10.25], 80.0, 90, 64, Verdict(80, tripped=True)),
    "a shorter timeout": ([10.0], 18.5, 18, 8, Verdict(18, tripped=True)),
    "disabled: never trips": ([], 10_000.0, 9999, 0, Verdict(None)),
}


@pytest.mark.parametrize("case", TRIPS, ids=list(TRIPS))
def test_the_watchdog_trips_where_the_timeout_ran_out_on_the_sample_clock(case: str) -> None:
    feeds, tick, k, timeout, expected = TRIPS[case]
    dog = _watchdog()
    for f in feeds:
        assert dog.feed(at(f)) is False  # nothing to recover from
    assert dog.check(at(tick), k, timeout * TE) == expected
    assert dog.tripped == expected.tripped
    assert dog.trip_samples == ([] if expected.failsafe_from is None
                                else [expected.failsafe_from])
    if expected.tripped:
        assert dog.fed_samples == [int(max(feeds[-1], 0.0)) if feeds else 0]


def test_a_trip_is_recorded_once_and_holds_until_a_fresh_command() -> None:
    dog = _watchdog()
    dog.feed(at(0.5))
    assert dog.check(at(65.0), 64, TIMEOUT) == Verdict(64, tripped=True)
    for tick in (66.0, 70.0, 500.0):  # still tripped, the same trip, no new record
        assert dog.check(at(tick), int(tick), TIMEOUT) == Verdict(64)
    assert dog.trip_samples == [64] and dog.fed_samples == [0]
    assert dog.feed(at(500.5)) is True and not dog.tripped
    assert dog.check(at(501.0), 501, TIMEOUT) == Verdict(None)
    assert dog.feed(at(501.5)) is False  # not tripped: nothing recovered


def test_every_trip_is_kept_with_its_feed() -> None:
    """A run has at most duration/timeout trips, and the report lists them all: no cap."""
    dog = _watchdog()
    trips, fed = [], []
    for i in range(200):
        feed = 1000.0 * i + 0.25
        dog.feed(at(feed))
        late = 7.0 * (i % 5)  # the tick that notices it comes 0 to 28 samples late
        verdict = dog.check(at(feed + 64.5 + late), int(feed) + 63, TIMEOUT)
        assert verdict == Verdict(1000 * i + 64, tripped=True)
        trips.append(1000 * i + 64)
        fed.append(1000 * i)
    assert dog.trip_samples == trips and dog.fed_samples == fed


def test_disabling_the_watchdog_while_tripped_recovers_it() -> None:
    dog = _watchdog()
    assert dog.check(at(70.0), 70, TIMEOUT).tripped
    assert dog.check(at(71.0), 71, 0.0) == Verdict(None, recovered=True)
    assert not dog.tripped
    assert dog.check(at(72.0), 72, 0.0) == Verdict(None)  # recovered once
    # re-enabled: the disabling counted as a feed, so the timeout runs from sample 71
    assert dog.check(at(135.0), 135, TIMEOUT) == Verdict(None)
    assert dog.check(at(135.5), 135, TIMEOUT) == Verdict(135, tripped=True)
    assert dog.fed_samples == [0, 71]


# sample, held, fail-safe, trip sample, conflict -> the current applied
CURRENTS = [
    (10, 0.002, -0.001, None, False, 0.002),
    (10, 0.002, -0.001, 11, False, 0.002),
    (11, 0.002, -0.001, 11, False, -0.001),
    (50, 0.002, -0.001, 11, False, -0.001),
    (10, 0.002, -0.001, None, True, -0.001),
    (10, 0.002, -0.001, 11, True, -0.001),
]


@pytest.mark.parametrize(("k", "held", "failsafe", "trip", "conflict", "expected"), CURRENTS)
def test_the_realtime_current_is_the_failsafe_from_the_trip_on_or_in_a_conflict(
    k: int, held: float, failsafe: float, trip: int | None, conflict: bool, expected: float
) -> None:
    assert realtime_current(k, held, failsafe, trip, conflict) == expected


# on_timeout -> the current an expired sample gets (held 0.003 A, fail-safe -0.002 A)
@pytest.mark.parametrize(("on_timeout", "expected"), [(ON_TIMEOUT_HOLD, 0.003),
                                                      (ON_TIMEOUT_FAILSAFE, -0.002)])
def test_an_unanswered_sample_gets_the_policys_current(on_timeout: str, expected: float) -> None:
    safety = Safety(failsafe_current=-0.002, on_timeout=on_timeout)
    assert safety.unanswered_current(0.003) == expected
    assert not safety.lockstep_waits


# lockstep.timeout, published at, now -> expired
EXPIRY = [(1.0, 5.0, 5.5, False), (1.0, 5.0, 5.999, False), (1.0, 5.0, 6.0, True),
          (1.0, 5.0, 7.0, True), (0.25, 5.0, 5.25, True), (0.25, 5.0, 5.125, False)]


@pytest.mark.parametrize(("timeout", "published", "now", "expired"), EXPIRY)
def test_a_sample_expires_after_the_lockstep_timeout(
    timeout: float, published: float, now: float, expired: bool
) -> None:
    safety = Safety(on_timeout=ON_TIMEOUT_HOLD, lockstep_timeout=timeout)
    assert safety.lockstep_expired(published, now) is expired


@pytest.mark.parametrize(("timeout", "period"), [(1e-3, 1e-3), (4e-3, 1e-3), (0.2, 0.05),
                                                 (0.4, 0.1), (1.0, 0.1), (60.0, 0.1)])
def test_the_lockstep_poll_period_is_a_quarter_of_the_timeout_within_1_to_100_ms(
    timeout: float, period: float
) -> None:
    assert Safety(lockstep_timeout=timeout).lockstep_poll_period == pytest.approx(period)


def test_wait_is_the_default_and_waits() -> None:
    assert Safety().on_timeout == ON_TIMEOUT_WAIT and Safety().lockstep_waits


GOOD: list[tuple[dict[str, Any], Safety]] = [
    ({}, Safety()),
    ({"watchdog.timeout": 0.0, "watchdog.failsafe_current": -0.01}, Safety(0.0, -0.01)),
    ({"lockstep.on_timeout": "failsafe", "lockstep.timeout": 0.25},
     Safety(on_timeout="failsafe", lockstep_timeout=0.25)),
]


@pytest.mark.parametrize(("values", "expected"), GOOD)
def test_the_settings_from_parameters(values: dict[str, Any], expected: Safety) -> None:
    assert safety_from_params(values) == expected


_WITHIN_RATED = "a finite number in [-1, 1] (within the valve's rated_current)"
BAD = [
    ("watchdog.timeout", -1.0, "a finite number >= 0"),
    ("watchdog.timeout", math.inf, "a finite number >= 0"),
    ("watchdog.failsafe_current", math.nan, _WITHIN_RATED),
    ("watchdog.failsafe_current", 1e6, _WITHIN_RATED),
    ("watchdog.failsafe_current", -1.5, _WITHIN_RATED),
    ("lockstep.on_timeout", "later", "one of ['wait', 'hold', 'failsafe']"),
    ("lockstep.timeout", 0.0, "a finite number > 0"),
    ("lockstep.timeout", math.nan, "a finite number > 0"),
]


@pytest.mark.parametrize(("name", "value", "allowed"), BAD)
def test_a_bad_setting_is_one_line_naming_it(name: str, value: Any, allowed: str) -> None:
    with pytest.raises(ParameterError) as err:
        safety_from_params({name: value})
    assert err.value.name == name and err.value.allowed == allowed
    assert "\n" not in str(err.value)


def test_the_watchdog_and_the_pacing_import_no_ros() -> None:
    """Pure cores: a composed rig's loop runs them without DDS (nothing of rclpy loaded)."""
    import subprocess
    import sys

    code = ("import sys, hydro_plant.watchdog, hydro_plant.pacing; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('rclpy', 'rmw', 'hydro_node_common')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.strip() == "[]"


def test_the_report_lists_the_state_and_every_trip_with_its_feed() -> None:
    dog = _watchdog()
    assert dog.report() == {"watchdog_tripped": False, "watchdog_trip_samples": "",
                            "watchdog_fed_samples": "", "watchdog_recovered_samples": ""}
    dog.check(at(70.0), 70, TIMEOUT)
    dog.feed(at(100.25))
    dog.check(at(200.0), 180, TIMEOUT)
    # the first trip cleared at sample 100, the second lasts (no recovery yet)
    assert dog.report() == {"watchdog_tripped": True, "watchdog_trip_samples": "70 180",
                            "watchdog_fed_samples": "0 100", "watchdog_recovered_samples": "100"}
