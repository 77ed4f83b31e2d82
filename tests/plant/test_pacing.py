"""hydro_plant.pacing alone (no rclpy): the realtime sample clock, the catch-up of a late tick,
and the zero-order hold's fresh/late/missing accounting.

Te = 2^-10 s and tick times on binary fractions of it: every sample index is exact.
"""

from __future__ import annotations

import math

import pytest

from hydro_plant.pacing import CommandHold, Receipt, SampleClock

TE = 2.0**-10
START = 16.0


def at(sample: float) -> float:
    return START + sample * TE


@pytest.mark.parametrize(("sample", "due"), [(0.0, 0), (0.5, 0), (1.0, 1), (63.75, 63),
                                             (4096.0, 4096)])
def test_the_sample_the_wall_clock_is_in(sample: float, due: int) -> None:
    clock = SampleClock(TE, START)
    assert clock.sample_at(at(sample)) == due
    assert clock.deadline(due) <= at(sample) < clock.deadline(due + 1)


# the tick's time (in samples), sample k published last -> samples integrated unpublished
BEHIND = [(1.25, 0, 0), (0.75, 0, 0), (2.25, 0, 1), (5.0, 1, 3), (64.5, 3, 60), (10.0, 12, 0)]


@pytest.mark.parametrize(("tick", "k", "behind"), BEHIND)
def test_a_late_tick_integrates_the_samples_it_missed(tick: float, k: int, behind: int) -> None:
    assert SampleClock(TE, START).behind(at(tick), k) == behind


@pytest.mark.parametrize(("tick", "k", "samples", "behind"), [
    (64.5, 3, 100, 60),  # far from the end: all of them
    (64.5, 3, 20, 16),  # the run ends at sample 19: samples 4..19 skipped, none past it
    (64.5, 19, 20, 0),  # the last sample published: nothing left to skip
])
def test_a_late_tick_near_the_end_skips_no_sample_past_the_run(
        tick: float, k: int, samples: int, behind: int) -> None:
    """The overruns count samples of the run only (the truth in the bag is the samples less
    the overruns)."""
    assert SampleClock(TE, START).behind(at(tick), k, samples) == behind


# tick times (in samples) of one run -> (the samples published, overruns): a stall between
# 3.25 and 63.5 is caught up at once, and simulated time is the wall clock's again
CATCH_UP: dict[str, tuple[list[float], list[int], int]] = {
    "on time": ([1.25, 2.25, 3.25, 4.25], [0, 1, 2, 3, 4], 0),
    "one stall": ([1.25, 2.25, 3.25, 63.5, 64.25], [0, 1, 2, 3, 63, 64], 59),
    "two stalls": ([1.25, 10.5, 11.25, 30.0, 31.5], [0, 1, 10, 11, 30, 31], 8 + 18),
    "an early tick publishes the next sample": ([1.25, 1.75, 3.25], [0, 1, 2, 3], 0),
}


@pytest.mark.parametrize("case", CATCH_UP, ids=list(CATCH_UP))
def test_catch_up_counts_at_given_tick_times(case: str) -> None:
    """The plant node's tick: integrate ``behind`` samples unpublished, then the current
    one, then publish the next; published + overruns are all the samples."""
    ticks, published, overruns = CATCH_UP[case]
    clock = SampleClock(TE, START)
    k, sent, missed = 0, [0], 0  # sample 0 goes out at the start
    for tick in ticks:
        behind = clock.behind(at(tick), k)
        missed += behind
        k += behind + 1
        sent.append(k)
    assert sent == published and missed == overruns
    assert len(sent) + missed == k + 1


def test_the_clock_anchored_on_the_timer_gives_each_tick_a_whole_period() -> None:
    """The node anchors the clock on its timer (created 0.375 Te after the run's start, while
    sample 0 went out): tick n, due at the timer's n-th call, counts as behind only when it is
    a whole period late. Anchored on the run's start, ticks 0.75 Te late would be overruns."""
    created = at(0.375)  # the timer's start; its first call one period later
    clock = SampleClock(TE, START)
    clock.anchor(created, TE)
    assert clock.start == created and clock.deadline(1) == created + TE
    for n in range(1, 200):  # every tick 0.75 Te after its call: on time, every time
        assert clock.behind(created + (n + 0.75) * TE, n - 1) == 0
    assert clock.behind(created + 5.0 * TE, 3) == 1  # tick 4 a period late: 4 skipped, 5 out
    unanchored = SampleClock(TE, START)
    assert unanchored.behind(created + (1 + 0.75) * TE, 0) == 1


# held sample, command's sample, plant's sample, fresh -> receipt, held sample after
RECEIPTS = [
    (-1, 0, 0, True, Receipt(fresh=True, late=False), 0),
    (5, 6, 6, True, Receipt(fresh=True, late=False), 6),
    (5, 6, 7, True, Receipt(fresh=True, late=True), 6),
    (5, 5, 6, True, Receipt(fresh=False, late=True), 5),  # a repeat does not feed
    (5, 4, 6, True, Receipt(fresh=False, late=True), 5),  # older than the held: not held
    (5, 7, 7, False, Receipt(fresh=False, late=False), 7),  # a rejected command: holds only
]


@pytest.mark.parametrize(("held_k", "k", "now_k", "fresh", "receipt", "after"), RECEIPTS)
def test_the_hold_keeps_the_newest_sample_and_says_what_feeds_the_watchdog(
    held_k: int, k: int, now_k: int, fresh: bool, receipt: Receipt, after: int
) -> None:
    hold = CommandHold(u=0.125, k=held_k)
    assert hold.receive(k, 0.5, now_k, fresh) == receipt
    assert hold.k == after and hold.u == (0.5 if after == k else 0.125)


@pytest.mark.parametrize(("held_k", "k", "published", "missing"),
                         [(3, 3, True, False), (2, 3, True, True), (-1, 0, True, True),
                          (2, 3, False, False)])  # a dropped sample waits for nobody
def test_a_published_sample_without_its_command_is_missing(
    held_k: int, k: int, published: bool, missing: bool
) -> None:
    assert CommandHold(k=held_k).missing(k, published) is missing


def test_the_hold_starts_at_zero_with_nothing_held() -> None:
    hold = CommandHold()
    assert (hold.u, hold.k) == (0.0, -1)


def test_the_command_latency_is_timed_once_per_sample_from_its_measurement() -> None:
    """Measurement k out at t_k, command k in: the first command of each sample is timed, a
    repeat or a command for a sample never sent (or sent too long ago) is not; percentiles
    are bin edges (10 us), max exact."""
    from hydro_plant.pacing import LATENCY_RING, CommandLatency, reported_latency

    lat = CommandLatency()
    assert lat.report() == {}  # nothing timed: nothing reported
    for k in range(100):  # binary fractions: exact latencies of 2^-12 s (244.140625 us)
        lat.sent(k, at(k))
        lat.received(k, at(k) + (2.0**-12 if k < 99 else 2.0**-9))  # one late answer
        lat.received(k, at(k + 0.5))  # a repeat: not timed again
    lat.received(500, at(600))  # never sent
    lat.sent(1000, at(1000))
    lat.sent(1000 + LATENCY_RING, at(1000 + LATENCY_RING))  # same slot: 1000's time is gone
    lat.received(1000, at(1001))
    assert lat.count == 100
    assert math.isclose(lat.percentile(50), 2.5e-4)  # 244 us lies in the bin [240, 250) us
    assert math.isclose(lat.percentile(99), 2.5e-4)  # 99 of 100 there
    assert lat.max_s == 2.0**-9
    assert lat.report() == {"latency_samples": 100, "latency_p50_us": 250.0,
                            "latency_p99_us": 250.0, "latency_max_us": 1953.1}
    # read back from the report's strings (its /diagnostics values), as the runner reads it
    assert reported_latency({k: str(v) for k, v in lat.report().items()}) == pytest.approx(
        {"p50": 2.5e-4, "p99": 2.5e-4, "max": 1.9531e-3})
    assert reported_latency({}) == {} and reported_latency({"latency_p50_us": "x"}) == {}
    lat.sent(2000, at(2000))
    lat.received(2000, at(2000) + 1.0)  # beyond the binned span: the last bin, the exact max
    assert lat.percentile(100) == lat.max_s == 1.0
