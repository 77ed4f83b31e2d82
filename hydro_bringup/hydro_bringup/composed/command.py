"""``hydro run CONFIG --composed``: the composed rig from the command line (cli.run hands over)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from hydro_bringup.cli_support import check_new_directory, usage_error
from hydro_msgs_py.bag.options import bag_options


def run_composed(args: argparse.Namespace, params: dict[str, Any], out: Path) -> int:
    """Run ``args.config`` composed into ``out``; the exit code (hydro run's; the caller
    holds and gives back the signal handlers, as for the topic graph)."""
    from hydro_bringup.composed.runner import ComposedRunner
    from hydro_bringup.live.attach import drive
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
                                standby=args.standby, fifo=args.fifo,
                                keep_awake=args.keep_awake, bag_options=bag_options(args))
    except ScenarioError as exc:
        return usage_error(str(exc))
    except (ParameterError, ValueError, RuntimeError) as exc:
        return usage_error(f"{args.config}: {exc}")
    try:
        check_new_directory(out)
    except ValueError as exc:
        return usage_error(str(exc))
    return drive(runner, out, args)
