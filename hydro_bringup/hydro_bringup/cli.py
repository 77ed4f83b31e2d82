"""The ``hydro`` command: ``hydro run`` now; replay, report, switch and bench register beside it.

Each subcommand is one :class:`Subcommand` in ``SUBCOMMANDS``: a name, a help line, a function
that adds its arguments to its argparse parser and a function that runs it and returns the exit
code. A module adds one with the :func:`subcommand` decorator::

    def _replay_arguments(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag")

    @subcommand("replay", "play a recorded run back through the graph", _replay_arguments)
    def replay(args: argparse.Namespace) -> int:
        ...

and is listed in ``PLUGINS`` (name -> module, imported only when that subcommand or the overall
help is asked for, so a slow or broken subcommand neither slows nor breaks the others).

Exit codes: 0 done (also after Ctrl-C / SIGTERM, with the bag closed and kept), 1 the run failed
(diverged, stalled, a node died) or is DEGRADED (samples missing from the bag), 2 bad usage,
configuration or parameter (one line on stderr).
"""

from __future__ import annotations

import argparse
import importlib
import math
import re
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
NODE_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
"""rcl's rule for a node's name (and each token of a namespace)."""
LOCKSTEP_LOOPS_PER_S = {False: 2855, True: 1089}
"""Lockstep loops/s with recording, one process / three processes (docs/performance.md)."""
REALTIME_HELD_HZ = 200.0
"""The highest realtime rate held across processes, 0 % late (docs/performance.md)."""


@dataclass(frozen=True)
class Subcommand:
    """One ``hydro <name>`` subcommand."""

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


SUBCOMMANDS: dict[str, Subcommand] = {}

PLUGINS: dict[str, str] = {
    "replay": "hydro_bringup.replay",
    "report": "hydro_bringup.report",
    "figures": "hydro_bringup.figures",
    "bench": "hydro_bringup.bench",
    "switch": "hydro_bringup.switch",
    "record": "hydro_bringup.record",
}
"""Subcommand -> the module that registers it when imported."""


def subcommand(
    name: str, help: str, configure: Callable[[argparse.ArgumentParser], None]
) -> Callable[[Callable[[argparse.Namespace], int]], Callable[[argparse.Namespace], int]]:
    """Register the decorated function as ``hydro <name>``."""

    def register(run: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
        if name in SUBCOMMANDS:
            raise ValueError(f"hydro subcommand {name!r} is registered twice")
        SUBCOMMANDS[name] = Subcommand(name, help, configure, run)
        return run

    return register


def describe(exc: BaseException) -> str:
    """An exception as one line: an OSError as 'file: reason', anything else as its text."""
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.filename}: {exc.strerror}" if exc.filename else exc.strerror
    return " ".join(str(exc).split())


def usage_error(message: str) -> int:
    """Print ``hydro: message`` (one line) on stderr; return the usage exit code."""
    print(f"hydro: {' '.join(str(message).split())}", file=sys.stderr)
    return EXIT_USAGE


def _number(text: str, kind: type, test: Callable[[Any], bool], allowed: str) -> Any:
    try:
        value = kind(text)
    except ValueError:
        value = None
    if value is None or not math.isfinite(value) or not test(value):
        raise argparse.ArgumentTypeError(f"expected {allowed}; got {text!r}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    return float(_number(text, float, lambda v: v > 0, "a finite number > 0"))


def finite_float(text: str) -> float:
    """argparse type: a finite number."""
    return float(_number(text, float, lambda v: True, "a finite number"))


def nonnegative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    return float(_number(text, float, lambda v: v >= 0, "a finite number >= 0"))


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return int(_number(text, int, lambda v: v >= 1, "an integer >= 1"))


def node_name(text: str) -> str:
    """argparse type: a ROS node name, optionally qualified ('hydro_controller_b', '/rig1/b')."""
    tokens = text.strip("/").split("/")
    if not text.strip("/") or not all(NODE_TOKEN.fullmatch(t) for t in tokens):
        raise argparse.ArgumentTypeError(
            f"{text!r} is no node name (letters, digits and '_', not starting with a digit)")
    return text


def base_node_name(text: str) -> str:
    """argparse type: a node's own name, without a namespace ('hydro_controller_b')."""
    if "/" in text.strip("/"):
        raise argparse.ArgumentTypeError(f"{text!r}: a node name without a namespace "
                                         "(--namespace puts the whole rig in one)")
    return node_name(text)


class OneLineParser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line: ``hydro run: error: ...``."""

    def error(self, message: str) -> Any:  # argparse's is typed NoReturn
        self.exit(EXIT_USAGE, f"{self.prog}: error: {' '.join(message.split())} "
                              f"(see {self.prog} --help)\n")


# --- progress and summary ------------------------------------------------------------------


def _ms(value: float) -> str:
    return f"{value * 1e3:.4g} ms"


def format_summary(result: Any) -> str:
    """The one-screen summary of a graph run (a hydro_bringup.graph.RunResult)."""
    from hydro_bringup.engine import CONTROLLER, OBSERVER, PLANT

    r = result
    where = "three processes" if r.processes else "one process"
    where += f", namespace {r.namespace}" if r.namespace else ""
    lines = [f"hydro run: {r.config} -> {r.bag or '(no bag)'} ({r.timing}, {where})"]
    lines.append(
        f"  samples       {r.completed} / {r.samples} (Te = {r.te:g} s, "
        f"{r.completed * r.te:.4g} s simulated) in {r.wall_s:.3g} s: {r.loops_per_s:.0f} "
        f"loops/s, real-time factor {r.realtime_factor:.3g}; start-up {r.setup_s:.2f} s")
    m = r.metrics
    if m is not None:
        settle = "not settled" if math.isnan(m.settling_time_2pct) \
            else f"{m.settling_time_2pct:.4g} s"
        lines += [
            f"  final error   x3 - x3ref = {m.final_position - r.x3_ref:+.4e} m "
            f"(x3 = {m.final_position:.6g} m, x3ref = {r.x3_ref:g} m)",
            f"  settling 2 %  {settle}; overshoot {m.overshoot_pct:.3g} %; steady-state error "
            f"{m.steady_state_error:+.3e} m",
            f"  current       peak {m.peak_current * 1e3:.4g} mA, rms "
            f"{m.rms_current * 1e3:.4g} mA; saturated {r.counter(PLANT, 'saturated')} samples "
            f"({_ms(m.time_in_saturation)})",
        ]
    lines.append(
        f"  guards        plant {r.counter(PLANT, 'guards')}, observer "
        f"{r.counter(OBSERVER, 'guards')}, controller {r.counter(CONTROLLER, 'guards')}")
    lines.append(
        f"  commands      stale {r.counter(PLANT, 'stale_commands')}, rejected non-finite "
        f"{r.counter(PLANT, 'rejected_commands')}, late {r.counter(PLANT, 'late_commands')}, "
        f"missing {r.counter(PLANT, 'missing_commands')}"
        + (f", plant overruns {r.counter(PLANT, 'overruns')}" if r.timing == "realtime" else "")
        + "; bad messages "
        + ", ".join(f"{n.removeprefix('hydro_')} {r.counter(n, 'bad_messages')}"
                    for n in (PLANT, OBSERVER, CONTROLLER)))
    for node, report in sorted(r.reports.items()):
        if report.get("handover_sample"):
            lines.append(
                f"  handover      {node} active from sample {report['handover_sample']}: jump "
                f"{float(report['handover_jump']) * 1e3:+.4g} mA, its law's own step "
                f"{float(report['handover_law_step']) * 1e3:+.4g} mA")
    foreign = r.counter(PLANT, "foreign_commands")
    rogues = r.reports.get(PLANT, {}).get("rogue_publishers", "none")
    if foreign or rogues != "none":
        lines.append(f"  arbitration   refused {foreign} commands of unannounced senders; rogue "
                     f"publishers: {rogues}")
    if r.faults != "faults: off":
        lines.append(f"  faults        {r.faults.removeprefix('faults: ')}; dropped "
                     f"{r.counter(PLANT, 'dropped_samples')} samples")
    violated = [c for c in r.conditions if not c.holds]
    if violated:
        lines.append(f"  conditions    {len(violated)} of {len(r.conditions)} VIOLATED:")
        lines += [f"                {c.describe()}" for c in violated]
    else:
        lines.append(f"  conditions    all {len(r.conditions)} of the paper's gain conditions hold")
    if r.accounted:
        lost = sum(loss.lost for loss in r.losses)
        lines.append(f"  recorded      {len(r.accounted)} topic{'s' * (len(r.accounted) != 1)} "
                     "checked for every sample: "
                     + (f"{lost} samples missing" if lost else "none missing"))
    lines.append(f"  status        {r.status_line()}")
    if r.log_dir is not None:
        lines.append(f"  node logs     {r.log_dir}")
    return "\n".join(lines)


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
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                        help="set a parameter of every node that has it, on top of the file "
                        "(rcl's -p syntax and typing: 1.0 is a double, 1 an integer)")
    parser.add_argument("--standby", action="append", default=[], metavar="NODE",
                        type=base_node_name,
                        help="start one more controller node NODE, inactive (tracking the "
                        "state), with the controller's section of the file under NODE's own; "
                        "`hydro switch --to NODE` makes it the active one")
    parser.add_argument("--namespace", default="", metavar="NS",
                        help="run the rig's nodes and topics under NS ('/rig1'), so that several "
                        "rigs run side by side on one machine (default: none)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--verbose", action="store_true",
                        help="the nodes' info messages too (default: warnings and errors)")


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


def default_bag(config: Path) -> Path:
    """bags/<config stem>-<local time> (DESIGN.md: runs are recorded to bags/ by default)."""
    return Path("bags") / f"{config.stem}-{time.strftime('%Y%m%d-%H%M%S')}"


def check_new_directory(path: Path, option: str = "--out") -> None:
    """Refuse (ValueError, one line) an output directory that cannot be created or would hide
    what is there: an existing file or non-empty directory, or a place nothing can be created
    (tried with a temporary directory in the nearest existing parent, removed at once)."""
    if path.is_dir():
        if any(path.iterdir()):
            raise ValueError(f"{option} {path}: the directory is not empty (give a new or "
                             "empty one; nothing is overwritten)")
        return
    if path.exists() or path.is_symlink():
        raise ValueError(f"{option} {path}: exists and is not a directory")
    parent = path.absolute().parent
    while not parent.exists() and not parent.is_symlink():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{option} {path}: {parent} is not a directory")
    try:
        Path(tempfile.mkdtemp(prefix=".hydro-probe-", dir=parent)).rmdir()
    except OSError as exc:
        raise ValueError(f"{option} {path}: cannot create a directory in {parent}: "
                         f"{exc.strerror or exc}") from None


def realtime_warning(te: float, processes: bool) -> str | None:
    """Whether a realtime run at ``te`` can be held by the layout, from the rates measured on
    this machine (docs/performance.md): ValueError where the loop cannot run that fast even in
    lockstep; the warning to print where it is beyond what realtime held; else None."""
    rate = 1.0 / te
    layout = "across processes" if processes else "in one process"
    most = LOCKSTEP_LOOPS_PER_S[processes]
    if rate > most:
        raise ValueError(
            f"realtime at Te = {te:g} s ({rate:.4g} Hz) cannot be held: the loop runs at most "
            f"~{most} samples/s {layout}, even in lockstep (docs/performance.md); use --mode "
            f"lockstep (any Te, deterministic) or Te >= {1.0 / REALTIME_HELD_HZ:g} s "
            f"({REALTIME_HELD_HZ:g} Hz, held across processes)")
    if rate > REALTIME_HELD_HZ:
        return (f"warning: realtime at {rate:.4g} Hz {layout}: realtime held {REALTIME_HELD_HZ:g}"
                " Hz across processes, with 2.3 % late at 500 Hz and 57 % at 1 kHz "
                "(docs/performance.md); expect late commands and overruns")
    return None


@subcommand("run", "run a scenario as a ROS 2 graph and record it to a bag", _run_arguments)
def run(args: argparse.Namespace) -> int:
    from hydro_bringup.graph import GraphRunner
    from hydro_bringup.progress import ProgressBar
    from hydro_bringup.rig_lock import RigCollision
    from hydro_bringup.scenarios import ScenarioNotFound, resolve_scenario
    from hydro_msgs_py import topics
    from hydro_msgs_py.bag import BagError
    from hydro_msgs_py.node_params import ParameterValueError
    from hydro_msgs_py.qos import REALTIME
    from hydro_msgs_py.scenario import ScenarioError
    from hydro_plant.params import ParameterError

    if (args.config is None) == (args.from_bag is None):
        return usage_error("run: give either CONFIG or --from-bag BAG")
    if args.from_bag is not None:
        from hydro_bringup.rerun import rerun_config

        try:
            recorded = rerun_config(args.from_bag, Path(tempfile.mkdtemp(prefix="hydro-rerun-"))
                                    / f"{args.from_bag.name}.yaml")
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
    try:
        args.config = resolve_scenario(args.config)
    except ScenarioNotFound as exc:
        return usage_error(str(exc))
    out = args.out if args.out is not None else default_bag(args.config)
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
    bar: ProgressBar | None = None
    try:
        try:
            runner = GraphRunner(args.config, out, duration=args.duration, timing=args.mode,
                                 processes=args.processes, params=params,
                                 log_level=None if args.verbose else "warn",
                                 standby=args.standby, namespace=namespace)
        except ScenarioError as exc:  # names its file already
            return usage_error(str(exc))
        except ParameterError as exc:
            return usage_error(f"{args.config}: {exc}")
        try:
            check_new_directory(out)
            warning = realtime_warning(runner.scenario.te, args.processes) \
                if runner.timing == REALTIME else None
        except ValueError as exc:
            return usage_error(str(exc))
        if warning is not None:
            print(f"hydro: {warning}", file=sys.stderr)
        bar = None if args.quiet else ProgressBar(runner.scenario.te)
        runner.progress = bar
        for sig in previous:
            signal.signal(sig, runner.request_stop)
        try:
            with runner:
                try:
                    runner.start()
                except (ParameterError, ParameterValueError, BagError, RigCollision) as exc:
                    return usage_error(str(exc))
                result = runner.run()
        except KeyboardInterrupt:  # during start-up or shutdown: nothing more to report
            if bar is not None:
                bar.end()
            print(f"hydro run: interrupted; the bag {out} is closed", file=sys.stderr)
            return EXIT_OK
        if bar is not None:
            bar.end()
        print(format_summary(result))
        if result.usage_error:
            return EXIT_USAGE
        return EXIT_FAILED if result.status in ("FAILED", "DEGRADED") else EXIT_OK
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


# --- hydro repair --------------------------------------------------------------------------


def _repair_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="bag directory (metadata.yaml and one .mcap)")


@subcommand("repair", "make a bag torn by a crash (cut inside a chunk) complete again",
            _repair_arguments)
def repair(args: argparse.Namespace) -> int:
    """Rewrite the bag's MCAP file from its whole records and rebuild metadata.yaml
    (hydro_msgs_py.bag.repair_bag); the chunk a crash cut off is lost."""
    from hydro_msgs_py.bag import BagError, repair_bag

    try:
        kept = repair_bag(args.bag)
    except BagError as exc:
        return usage_error(f"repair: {exc}")
    print(f"hydro repair: {args.bag} holds {kept} messages; metadata.yaml counts them")
    return EXIT_OK


# --- the command ---------------------------------------------------------------------------


def _load_plugins(argv: Sequence[str] | None) -> None:
    """Import the module of the subcommand named in ``argv`` (all of them when none is, e.g.
    for ``hydro --help``). A module that fails to import only loses its own subcommand."""
    args = list(sys.argv[1:] if argv is None else argv)
    named = next((a for a in args if not a.startswith("-")), None)
    if named in SUBCOMMANDS:
        return
    wanted = [PLUGINS[named]] if named in PLUGINS else list(PLUGINS.values())
    for module in wanted:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            print(f"hydro: {module} is unavailable: {exc}", file=sys.stderr)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The ``hydro`` parser with the registered subcommands (see :func:`_load_plugins`)."""
    _load_plugins(argv)
    parser = OneLineParser(
        prog="hydro", description="hydro-rig: HIL test rig of an electrohydraulic position servo")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in SUBCOMMANDS.values():
        p = sub.add_parser(command.name, help=command.help, description=command.help)
        command.configure(p)
        p.set_defaults(_run=command.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``hydro COMMAND ...``; returns the exit code (the console script exits with it)."""
    args = build_parser(argv).parse_args(argv)
    return int(args._run(args))


if __name__ == "__main__":
    # `python -m hydro_bringup.cli`: run the canonical module, the one the subcommand modules
    # register into (this file runs as __main__, a second copy with its own SUBCOMMANDS).
    from hydro_bringup.cli import main as _main

    sys.exit(_main())
