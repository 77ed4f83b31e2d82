"""The ``hydro`` command: ``run`` and ``repair`` here, the other subcommands in their own modules.

Each subcommand module names its :class:`~hydro_bringup.cli_support.Subcommand` ``SUBCOMMAND``
and is listed in :data:`COMMANDS`, imported only when asked for, so a broken one breaks no
other; what they share is hydro_bringup.cli_support (docs/design.md, "The layers").
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import shlex
import signal
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydro_bringup.cli_support import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_USAGE,
    OneLineParser,
    Subcommand,
    base_node_name,
    check_new_directory,
    default_bag,
    describe,
    percent,
    positive_float,
    usage_error,
)
from hydro_bringup.closed_loop.scenario import CONTROLLER
from hydro_bringup.live.options import add_arguments as add_live_arguments
from hydro_bringup.rig.verdict import DEFAULT_MAX_MISSED, format_summary
from hydro_msgs_py.bag.options import add_arguments as add_bag_arguments
from hydro_msgs_py.bag.options import bag_options
from hydro_node_common.keep_awake import KEEP_AWAKE_MODES
from hydro_node_common.sched import DEFAULT_PRIORITY, FIFO_MODES

__all__ = ["BENCH_ENV", "COMMANDS", "EXIT_FAILED", "EXIT_OK", "EXIT_USAGE", "BenchLimits",
           "bench_limits", "build_parser", "format_summary", "main", "parse_param",
           "realtime_warning"]

BENCH_ENV = "HYDRO_BENCH"
"""The environment variable naming a ``hydro bench --json`` file (the default of --bench)."""


@dataclass(frozen=True)
class BenchLimits:
    """What a ``hydro bench --json`` file measured of a machine's topic graph.

    ``lockstep``: lockstep loops/s with recording, by layout ('one process', 'three processes',
    'paired'); ``held_hz``: the highest realtime rate held across processes, by layout
    ('three processes', 'paired'; 0: none held); ``source``: the file.
    """

    source: str
    lockstep: Mapping[str, float]
    held_hz: Mapping[str, float]


def bench_limits(text: str) -> BenchLimits:
    """--bench FILE: the limits of a ``hydro bench --json`` file.

    Raises:
        argparse.ArgumentTypeError: the file cannot be read or is no bench's figures.
    """
    path = Path(text)
    try:
        figures = json.loads(path.read_text(encoding="utf-8"))
        return BenchLimits(
            text,
            {"one process": float(figures["lockstep_one_process"]["loops_per_s"]),
             "three processes": float(figures["lockstep_three_processes"]["loops_per_s"]),
             "paired": float(figures["lockstep_paired"]["loops_per_s"])},
            {"three processes": float(figures["realtime_highest_rate_held_hz"]),
             "paired": float(figures["realtime_paired_highest_rate_held_hz"])})
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"{text}: cannot read: {exc.strerror or exc}") from None
    except (ValueError, TypeError, KeyError) as exc:
        why = f"no {exc.args[0]!r}" if isinstance(exc, KeyError) else describe(exc)
        raise argparse.ArgumentTypeError(
            f"{text}: not the figures of hydro bench --json ({why})") from None


# --- hydro run -----------------------------------------------------------------------------


def _run_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", type=Path, nargs="?", default=None,
                        help="scenario parameter file, or the name of an installed one "
                        "(fig7: share/hydro_bringup/config/fig7.yaml)")
    parser.add_argument("--from-bag", type=Path, default=None, metavar="BAG",
                        help="run again what BAG recorded: its nodes' parameters, duration, "
                        "timing and process layout (options given here override them)")
    parser.add_argument("--out", type=Path, default=None,
                        help="bag directory to create (default: bags/<config>-<time>)")
    parser.add_argument("--duration", type=positive_float, default=None,
                        help="simulated seconds (default: the file's 'duration')")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default=None,
                        help="timing (default: the plant's 'timing' in the file)")
    parser.add_argument("--processes", action="store_true",
                        help="run plant, observer and controller as three OS processes")
    parser.add_argument("--composed", action="store_true",
                        help="run plant, observer and controller laws in one compiled loop in "
                        "this process, every sample recorded (made for realtime at the paper's "
                        "Te = 20 us; docs/design.md, The composed rig)")
    parser.add_argument("--paired", action="store_true",
                        help="with --processes: the observer and the controller in one process "
                        "(one DDS round trip per sample; the plant apart)")
    parser.add_argument("--fifo", choices=FIFO_MODES, default="auto",
                        help="SCHED_FIFO for every rig process, priority HYDRO_RT_PRIORITY "
                        f"(default {DEFAULT_PRIORITY}); auto: realtime runs only (default)")
    parser.add_argument("--keep-awake", choices=KEEP_AWAKE_MODES, default="off",
                        help="keep every CPU out of halt with an idle-priority busy process "
                        "(a halted CPU wakes late; on a VM busy CPUs can come back as stolen "
                        "time: docs/performance.md); auto: realtime runs only; default off")
    parser.add_argument("--bench", type=bench_limits, default=os.environ.get(BENCH_ENV),
                        metavar="FILE",
                        help="realtime topic graph: check Te against the rates a `hydro bench "
                        f"--json FILE` measured on this machine (default: ${BENCH_ENV}); "
                        "without one the run warns that its rate is unmeasured")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                        help="set a parameter of every node that has it, on top of the file "
                        "(rcl's -p syntax and typing: 1.0 is a double, 1 an integer)")
    parser.add_argument("--standby", action="append", default=[], metavar="NODE",
                        type=base_node_name,
                        help="start one more controller node NODE, inactive (tracking the "
                        "state), with the controller's section of the file under NODE's own; "
                        "`hydro switch --to NODE` makes it the active one")
    parser.add_argument("--controller-exe", action="append", default=[], metavar="NAME=COMMAND",
                        type=controller_exe,
                        help="with --processes: start COMMAND (a controller executable that is "
                        "not ours, with its own arguments) as the controller node NAME, given "
                        "the scenario's file, the rig's namespace and -r __node:=NAME "
                        "(docs/controllers.md); a standby unless --active NAME")
    parser.add_argument("--active", default=CONTROLLER, metavar="NAME", type=base_node_name,
                        help="the controller that drives the valve from sample 0: "
                        f"{CONTROLLER} (default) or the NAME of a --controller-exe, which the "
                        f"runner configures and activates before sample 0 ({CONTROLLER} "
                        "then starts inactive)")
    parser.add_argument("--namespace", default="", metavar="NS",
                        help="run the rig's nodes and topics under NS ('/rig1'), so that several "
                        "rigs run side by side on one machine (default: none)")
    parser.add_argument("--max-missed", type=percent, default=100.0 * DEFAULT_MAX_MISSED,
                        metavar="PERCENT",
                        help="realtime: the share of samples that may miss their deadline (late "
                        "or missing command, overrun) with the run still OK; more is DEGRADED "
                        f"(default {100.0 * DEFAULT_MAX_MISSED:g} %%)")
    add_live_arguments(parser)
    add_bag_arguments(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--verbose", action="store_true",
                        help="the nodes' info messages too (default: warnings and errors)")


def controller_exe(text: str) -> tuple[str, list[str]]:
    """'NAME=COMMAND ARGS...' of --controller-exe: the node name and the command line."""
    name, sep, command = text.partition("=")
    words = shlex.split(command)
    if not sep or not words:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=COMMAND [ARGS...]")
    return base_node_name(name), words


def parse_param(text: str) -> tuple[str, Any]:
    """'name:=value' typed exactly as rcl types ``-p name:=value`` (scenario's parser)."""
    import tempfile

    from hydro_msgs_py.scenario import ScenarioError, load_params_file

    name, sep, value = text.partition(":=")
    if not sep or not name:
        raise ValueError(f"-p {text!r}: expected NAME:=VALUE")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "p.yaml"
        path.write_text(f"/**:\n  ros__parameters:\n    {name}: {value}\n", encoding="utf-8")
        try:
            params = load_params_file(path)
        except ScenarioError as exc:
            raise ValueError(f"-p {text!r}: {str(exc).split(': ', 1)[-1]}") from None
    if list(params["/**"]) != [name]:
        raise ValueError(f"-p {text!r}: expected one value, not a mapping "
                         f"(it would set {', '.join(params['/**'])})")
    return name, params["/**"][name]


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def realtime_warning(te: float, processes: bool, paired: bool = False,
                     bench: BenchLimits | None = None) -> str | None:
    """Whether a realtime topic-graph run at ``te`` can hold its timing, by a bench's figures.

    Args:
        te: the sample period [s].
        processes: one process per node (else the whole graph in one process).
        paired: with ``processes``, the observer and the controller in one process.
        bench: what ``hydro bench --json`` measured on this machine; None: nothing measured.

    Returns:
        The warning to print (the rate is above the highest one realtime held in the bench, or
        there is no bench to say), or None (the bench held it).

    Raises:
        ValueError: the bench's lockstep loop ran slower than ``1 / te`` in this layout.
    """
    rate = 1.0 / te
    layout = ("paired" if paired else "three processes") if processes else "one process"
    where = "across processes, paired" if paired else \
        "across processes" if processes else "in one process"
    if bench is None:
        return (f"warning: realtime at {rate:.4g} Hz {where}, on a machine not measured: "
                "`hydro bench --json FILE` measures what each layout holds (docs/performance.md)"
                f" and --bench FILE (or ${BENCH_ENV}) checks Te against it")
    most = bench.lockstep[layout]
    held = bench.held_hz["paired" if paired else "three processes"]
    if rate > most:
        instead = f", Te >= {1.0 / held:g} s (held across processes there)" if held > 0 else ""
        raise ValueError(
            f"realtime at Te = {te:g} s ({rate:.4g} Hz) cannot be held: the loop ran at most "
            f"{most:.0f} samples/s {where} even in lockstep ({bench.source}); use --mode "
            f"lockstep (any Te, deterministic){instead}, or --composed (the laws in one "
            "compiled loop)")
    if rate > held:
        beyond = f"above the {held:g} Hz that realtime held" if held > 0 else \
            "realtime held no rate"
        return (f"warning: realtime at {rate:.4g} Hz {where}: {beyond} across processes in "
                f"{bench.source}; expect missing commands and overruns")
    return None


def run(args: argparse.Namespace) -> int:
    """``hydro run``; with --from-bag, the parameter file written from the bag lives in a
    temporary folder removed when the run ends, however it ends."""
    if args.from_bag is None:
        return _run(args, None)
    with tempfile.TemporaryDirectory(prefix="hydro-rerun-") as tmp:
        return _run(args, Path(tmp))


def _run(args: argparse.Namespace, rerun_dir: Path | None) -> int:
    from hydro_bringup.closed_loop.scenario_files import ScenarioNotFound, resolve_scenario
    from hydro_bringup.live.attach import drive
    from hydro_bringup.running.graph import GraphRunner
    from hydro_msgs_py import topics
    from hydro_msgs_py.bag import BagError
    from hydro_msgs_py.qos import REALTIME
    from hydro_msgs_py.scenario import ScenarioError
    from hydro_plant.params import ParameterError

    if (args.config is None) == (args.from_bag is None):
        return usage_error("run: give either CONFIG or --from-bag BAG")
    if args.from_bag is not None:
        from hydro_bringup.running.rerun import rerun_config

        try:
            assert rerun_dir is not None
            recorded = rerun_config(args.from_bag, rerun_dir / f"{args.from_bag.name}.yaml")
        except OSError as exc:  # a file its metadata.yaml names
            name = Path(exc.filename).name if exc.filename else "a file"
            return usage_error(f"--from-bag {args.from_bag}: cannot read {name}: "
                               f"{exc.strerror or exc}")
        except (BagError, ValueError) as exc:
            return usage_error(f"--from-bag {args.from_bag}: {describe(exc)}")
        args.config = recorded.config
        args.duration = recorded.duration if args.duration is None else args.duration
        args.mode = recorded.timing if args.mode is None else args.mode
        args.processes = args.processes or recorded.processes
        args.composed = args.composed or recorded.composed
        args.paired = args.paired or recorded.paired
    try:
        args.config = resolve_scenario(args.config)
    except ScenarioNotFound as exc:
        return usage_error(str(exc))
    out = args.out if args.out is not None else default_bag(args.config)
    if args.paired and not args.processes:
        return usage_error("--paired needs --processes (in one process every node is paired)")
    try:
        params = dict(parse_param(p) for p in args.param)
        namespace = topics.check_namespace(args.namespace)
    except ValueError as exc:
        return usage_error(str(exc))
    # Until the graph runs, Ctrl-C and SIGTERM abort (KeyboardInterrupt); during the run they
    # ask it to stop, and the bag is closed with what was recorded. Also where a shell started
    # us with SIGINT ignored (a background job).
    previous = {sig: signal.signal(sig, _raise_interrupt)
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        if args.composed:
            from hydro_bringup.composed.command import run_composed

            return run_composed(args, params, out)
        try:
            runner = GraphRunner(args.config, out, duration=args.duration, timing=args.mode,
                                 processes=args.processes, params=params,
                                 log_level=None if args.verbose else "warn",
                                 standby=args.standby, namespace=namespace,
                                 max_missed=args.max_missed / 100.0, fifo=args.fifo,
                                 keep_awake=args.keep_awake, paired=args.paired,
                                 external=args.controller_exe, active=args.active,
                                 bag_options=bag_options(args))
        except ScenarioError as exc:  # names its file already
            return usage_error(str(exc))
        except ParameterError as exc:
            return usage_error(f"{args.config}: {exc}")
        except ValueError as exc:
            return usage_error(str(exc))
        try:
            check_new_directory(out)
            warning = realtime_warning(runner.scenario.te, args.processes, args.paired,
                                       args.bench) if runner.timing == REALTIME else None
        except ValueError as exc:
            return usage_error(str(exc))
        if warning is not None:
            print(f"hydro: {warning}", file=sys.stderr)
        return drive(runner, out, args)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


# --- hydro repair --------------------------------------------------------------------------


def _repair_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="bag directory (metadata.yaml and its .mcap files)")


def repair(args: argparse.Namespace) -> int:
    """Rewrite the bag's MCAP file from its intact records and rebuild metadata.yaml
    (hydro_msgs_py.bag.repair.repair); the chunk a crash cut off, and every chunk that fails
    its CRC, is lost and named."""
    from hydro_msgs_py.bag import BagError
    from hydro_msgs_py.bag.repair import repair as repair_bag

    try:
        repaired = repair_bag(args.bag)
    except BagError as exc:
        return usage_error(f"repair: {exc}")
    except OSError as exc:
        return usage_error(f"repair: {exc.filename or args.bag}: {exc.strerror or exc}")
    print(f"hydro repair: {args.bag} {repaired.describe()}")
    return EXIT_OK


# --- the command ---------------------------------------------------------------------------


RUN = Subcommand("run", "run a scenario as a ROS 2 graph and record it to a bag", _run_arguments,
                 run)
REPAIR = Subcommand("repair", "make a bag torn by a crash or failing a CRC complete again",
                    _repair_arguments, repair)
COMMANDS: dict[str, str] = {
    "replay": "hydro_bringup.analysis.replay",
    "report": "hydro_bringup.analysis.report",
    "figures": "hydro_bringup.analysis.figures",
    "bench": "hydro_bringup.benchmarks.bench",
    "switch": "hydro_bringup.running.switch",
    "record": "hydro_bringup.running.record_command",
    "evaluate": "hydro_bringup.evaluation.evaluate_command",
    "sweep": "hydro_bringup.evaluation.sweep_command",
    "live": "hydro_bringup.live.command",
}
"""Subcommand -> the module whose ``SUBCOMMAND`` it is (imported when asked for)."""


def subcommands(argv: Sequence[str] | None = None) -> list[Subcommand]:
    """``run``, ``repair`` and the module of the subcommand named in ``argv`` (all of them when
    none is, e.g. for ``hydro --help``). A module that fails to import only loses its own."""
    args = list(sys.argv[1:] if argv is None else argv)
    named = next((a for a in args if not a.startswith("-")), None)
    found = [RUN, REPAIR]
    if named in ("run", "repair"):
        return found
    for name, module in COMMANDS.items():
        if named in COMMANDS and name != named:
            continue
        try:
            command = importlib.import_module(module).SUBCOMMAND
        except ImportError as exc:
            print(f"hydro: {module} is unavailable: {exc}", file=sys.stderr)
            continue
        if not isinstance(command, Subcommand) or command.name != name:
            raise TypeError(f"{module}.SUBCOMMAND is not the Subcommand {name!r}")
        found.append(command)
    return found


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The ``hydro`` parser with the subcommands :func:`subcommands` finds for ``argv``."""
    parser = OneLineParser(
        prog="hydro", description="hydro-rig: HIL test rig of an electrohydraulic position servo")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in subcommands(argv):
        p = sub.add_parser(command.name, help=command.help, description=command.help)
        command.configure(p)
        p.set_defaults(_run=command.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``hydro COMMAND ...``; returns the exit code (the console script exits with it)."""
    args = build_parser(argv).parse_args(argv)
    return int(args._run(args))


if __name__ == "__main__":
    sys.exit(main())
