"""The stamp window (hydro_plant.stamp_window), pure: which samples a command may be for, and
the refused commands counted by sender for the plant's report."""

from __future__ import annotations

import pytest

from hydro_plant.stamp_window import (
    BEHIND_MIN,
    BEHIND_S,
    FUTURE,
    IN_WINDOW,
    STALE,
    OutsideWindow,
    StampWindow,
    describe_senders,
    parse_senders,
)

FORGED = 100_000  # the attack's offset: k + 100000, k + 100001, ...


@pytest.mark.parametrize(("realtime", "k", "published", "verdict"), [
    # lockstep: only the pending sample (the one published last) is in the window
    (False, 7, 7, IN_WINDOW),
    (False, 8, 7, FUTURE),
    (False, 7 + FORGED, 7, FUTURE),
    (False, 6, 7, STALE),
    (False, 0, -1, FUTURE),  # before the first sample: nothing is measured yet
    # realtime (Te = 1 ms: 20 samples behind): the sample published last and those behind it
    (True, 500, 500, IN_WINDOW),
    (True, 480, 500, IN_WINDOW),  # late, within the window: applied from now on
    (True, 479, 500, STALE),
    (True, 0, 500, STALE),
    (True, 501, 500, FUTURE),  # the next sample: not measured yet, however close
    (True, 500 + FORGED, 500, FUTURE),
    (True, 0, -1, FUTURE),
])
def test_a_command_is_in_the_window_only_for_a_measured_recent_sample(
    realtime: bool, k: int, published: int, verdict: str
) -> None:
    assert StampWindow(1e-3, realtime).classify(k, published) == verdict


@pytest.mark.parametrize(("te", "realtime", "behind"), [
    (1e-3, False, 0),  # lockstep: anything but the pending sample is stale
    (2e-5, False, 0),
    (1e-3, True, 20),  # BEHIND_S of sample time
    (2e-5, True, 1000),
    (1e-2, True, BEHIND_MIN),  # a slow rig: at least BEHIND_MIN samples
])
def test_the_realtime_window_reaches_behind_s_or_behind_min_samples(
    te: float, realtime: bool, behind: int
) -> None:
    assert BEHIND_S == 0.02 and BEHIND_MIN == 4
    assert StampWindow(te, realtime).behind == behind


def test_the_refused_are_counted_by_sender_and_verdict_and_named_in_the_report() -> None:
    refused = OutsideWindow()
    firsts = [refused.refuse(sender, verdict) for sender, verdict in [
        ("/hydro_controller", FUTURE), ("/hydro_controller", FUTURE), ("/rogue", FUTURE),
        ("/hydro_controller", STALE), ("", FUTURE)]]
    assert firsts == [True, False, True, True, True]  # each sender's first: logged once
    assert refused.report() == {
        "future_senders": "(unnamed):1 /hydro_controller:2 /rogue:1",
        "stale_senders": "/hydro_controller:1"}
    assert OutsideWindow().report() == {"future_senders": "none", "stale_senders": "none"}


@pytest.mark.parametrize("senders", [{}, {"/a": 1}, {"/rig1/hydro_controller": 350, "/b": 2}])
def test_a_report_s_senders_read_back(senders: dict[str, int]) -> None:
    assert parse_senders(describe_senders(senders)) == senders


def test_the_window_imports_no_ros() -> None:
    """A pure core: the composed rig's intake shares it."""
    import subprocess
    import sys

    code = ("import sys, hydro_plant.stamp_window; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rmw')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.strip() == "[]"
