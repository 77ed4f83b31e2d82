"""``hydro run --live [PORT]``: the live view of one run, for the run's length: the topic
graph's recorder hands it what it records (Recorder.live), the composed rig's feed takes the
loop's newest sample (feed.py); docs/foxglove/README.md.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from hydro_bringup.cli_support import usage_error
from hydro_bringup.closed_loop.scenario import PLANT
from hydro_bringup.live.decimate import DEFAULT_RATE
from hydro_bringup.live.feed import SampleFeed
from hydro_bringup.live.options import DEFAULT_HOST
from hydro_bringup.live.server import LiveError, LiveServer


@contextmanager
def live_view(runner: Any, port: int | None, rate: float = DEFAULT_RATE,
              host: str = DEFAULT_HOST) -> Iterator[LiveServer | None]:
    """The live view of ``runner`` (a GraphRunner or a ComposedRunner, not started yet) on
    ``port`` while the block runs; None (nothing served) where ``port`` is None. Raises
    live.server.LiveError where it cannot listen."""
    if port is None:
        yield None
        return
    from hydro_bringup.composed.runner import ComposedRunner

    server = LiveServer(runner.topology.recorded, runner.scenario.te, port=port, host=host,
                        rate=rate)
    print(f"hydro: live view on {server.url} (Foxglove: Open connection, Foxglove WebSocket)",
          file=sys.stderr)
    feed = None
    try:
        if isinstance(runner, ComposedRunner):
            s = runner.scenario
            feed = SampleFeed(server, _newest(runner), lambda: runner.sender, s.te,
                              float(s.plant.servo.S),
                              bool(s.params[PLANT].get("ideal_state_sensor", False)),
                              runner.timing, rate)
        else:
            runner.live = server.offer
        yield server
    finally:
        if feed is not None:
            feed.close()
        server.close()


def _newest(runner: Any) -> Callable[[], Any]:
    """The composed loop's newest sample (None: none yet), also once the run has closed its
    faces (the feed's last look, at its close)."""
    seen: list[Any] = []

    def newest() -> Any:
        if runner.ros is not None and not seen:
            seen.append(runner.ros)
        return seen[0].latest if seen else None

    return newest


def drive(runner: Any, out: Path, args: argparse.Namespace) -> int:
    """rig.drive.drive of ``runner`` with the live view ``args.live`` asks for (None: none);
    hydro run's exit code (a port it cannot listen on: a usage error, nothing run)."""
    from hydro_bringup.rig.drive import drive as drive_run

    try:
        with live_view(runner, args.live, args.live_rate):
            return drive_run(runner, out, args.quiet)
    except LiveError as exc:
        return usage_error(str(exc))


__all__ = ["drive", "live_view"]
