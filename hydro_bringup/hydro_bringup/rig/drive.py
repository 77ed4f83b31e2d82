"""``hydro run``'s drive of one runner, the topic graph's (running.graph.GraphRunner) or the
composed rig's (composed.runner.ComposedRunner): the progress bar, Ctrl-C and SIGTERM as a stop
that keeps the bag, the summary and the exit code."""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import Any, Protocol

from hydro_bringup.cli_support import EXIT_FAILED, EXIT_OK, EXIT_USAGE, usage_error
from hydro_bringup.rig.lock import RigCollision
from hydro_bringup.rig.progress import ProgressBar
from hydro_bringup.rig.verdict import RunResult, format_summary
from hydro_msgs_py.bag import BagError
from hydro_plant.params import ParameterError


class Runner(Protocol):
    """What both runners offer: a context manager that stops what it started."""

    scenario: Any
    progress: Any

    def __enter__(self) -> Any: ...
    def __exit__(self, *_: object) -> None: ...
    def start(self) -> None: ...
    def run(self) -> RunResult: ...
    def request_stop(self, signum: int = ..., frame: Any = None) -> None: ...


def drive(runner: Runner, out: Path, quiet: bool) -> int:
    """Start and run ``runner`` into the bag ``out``, print its summary; hydro run's exit
    code. SIGINT and SIGTERM ask the run to stop (the caller gives the previous handlers
    back); a KeyboardInterrupt during start-up or shutdown ends it with nothing to report."""
    bar = None if quiet else ProgressBar(runner.scenario.te)
    runner.progress = bar
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, runner.request_stop)
    result: RunResult | None = None
    try:
        with runner:
            try:
                runner.start()
            except (ParameterError, BagError, RigCollision) as exc:
                return usage_error(str(exc))
            result = runner.run()
    except KeyboardInterrupt:
        print(f"hydro run: interrupted; the bag {out} is closed", file=sys.stderr)
        return EXIT_OK
    except BagError as exc:  # the bag's last writes, at its close, failed (a full disk)
        if result is None:
            print(f"hydro run: FAILED: {exc}", file=sys.stderr)
            return EXIT_FAILED
        result.error = result.error or f"the bag could not be closed: {exc}"
    finally:
        if bar is not None:
            bar.end()
    print(format_summary(result))
    if result.usage_error:
        return EXIT_USAGE
    return EXIT_FAILED if result.status in ("FAILED", "DEGRADED") else EXIT_OK


__all__ = ["Runner", "drive"]
