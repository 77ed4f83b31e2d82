"""``hydro run CONFIG --composed``: the composed rig from the command line (cli.run hands over)."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

from hydro_bringup.usage import EXIT_FAILED, EXIT_OK, check_new_directory, usage_error


def run_composed(args: argparse.Namespace, params: dict[str, Any], out: Path) -> int:
    """Run ``args.config`` composed into ``out``; the exit code (hydro run's)."""
    from hydro_bringup.composed.runner import ComposedRunner
    from hydro_bringup.running.progress import ProgressBar
    from hydro_bringup.running.rig_lock import RigCollision
    from hydro_bringup.running.summary import format_summary
    from hydro_msgs_py.bag import BagError
    from hydro_msgs_py.scenario import ScenarioError
    from hydro_plant.params import ParameterError

    refused = [option for option, given in (("--processes", args.processes),
                                            ("--namespace", bool(args.namespace.strip("/"))))
               if given]
    if refused:
        return usage_error(f"--composed runs the rig in one compiled loop: {', '.join(refused)} "
                           "is for the topic graph")
    try:
        runner = ComposedRunner(args.config, out, duration=args.duration, timing=args.mode,
                                params=params, max_missed=args.max_missed / 100.0,
                                standby=args.standby)
    except ScenarioError as exc:
        return usage_error(str(exc))
    except (ParameterError, ValueError, RuntimeError) as exc:
        return usage_error(f"{args.config}: {exc}")
    try:
        check_new_directory(out)
    except ValueError as exc:
        return usage_error(str(exc))
    bar = None if args.quiet else ProgressBar(runner.scenario.te)
    runner.progress = bar
    previous = {sig: signal.signal(sig, runner.request_stop)
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with runner:
            try:
                runner.start()
            except (BagError, RigCollision, ParameterError) as exc:
                return usage_error(str(exc))
            result = runner.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if bar is not None:
            bar.end()
    print(format_summary(result))
    if result.interrupted:
        print(f"hydro run: interrupted; the bag {out} is closed", file=sys.stderr)
    return EXIT_FAILED if result.status in ("FAILED", "DEGRADED") else EXIT_OK
