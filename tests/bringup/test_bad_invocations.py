"""Every bad invocation we know of (and its kind): exit code 2, one line on stderr that names
the problem, no traceback, and nothing on disk touched.

One table: each row is an argv (``{tmp}`` is the test's directory, ``{config}`` the repository's
config/), the files the row needs, and a piece of the line it must print. Rows run in-process
through ``cli.main`` where nothing but Python runs before the refusal (faithful: the console
script is ``sys.exit(main())``); rows marked ``subprocess`` run as a child (the console script,
a node started by hand, a command that starts DDS).
"""

from __future__ import annotations

import hashlib
import json
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from hydro_bringup import cli
from hydro_msgs_py.bag import BagWriter

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config"
FIXTURES = Path(__file__).resolve().parent / "fixtures"
BAG = FIXTURES / "graph_fig7"
FIG7 = (CONFIG / "fig7.yaml").read_text()
UNWRITABLE = Path("/sys")  # mkdir fails there for root too (chmod cannot refuse root)


def _config(tmp: Path, old: str = "", new: str = "") -> None:
    assert old in FIG7
    (tmp / "f.yaml").write_text(FIG7.replace(old, new, 1) if old else FIG7)


def _without_plant(tmp: Path) -> None:
    start, end = FIG7.index("hydro_plant:"), FIG7.index("hydro_observer:")
    (tmp / "f.yaml").write_text(FIG7[:start] + FIG7[end:])


def _latin1(tmp: Path) -> None:
    (tmp / "f.yaml").write_bytes(FIG7.replace("# Figure 7", "# Figure \xa77").encode("latin-1"))


def _bag_missing_file(tmp: Path) -> None:
    shutil.copytree(BAG, tmp / "bag")
    meta = tmp / "bag" / "metadata.yaml"
    meta.write_text(meta.read_text().replace("graph_fig7_0.mcap", "gone_0.mcap"))


def _chatter_bag(tmp: Path) -> None:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    with BagWriter(tmp / "chatter") as writer:
        writer.add_topic("/chatter", "std_msgs/msg/String")
        writer.write("/chatter", serialize_message(String(data="hello")), 0)


# what a `hydro bench --json` measured (the figures --bench reads; the rest left out)
BENCH = {"lockstep_one_process": {"loops_per_s": 2855.0},
         "lockstep_three_processes": {"loops_per_s": 1089.0},
         "lockstep_paired": {"loops_per_s": 1500.0},
         "realtime_highest_rate_held_hz": 1000.0,
         "realtime_paired_highest_rate_held_hz": 500.0}


def _bench(tmp: Path, figures: dict[str, Any] = BENCH) -> None:
    (tmp / "bench.json").write_text(json.dumps(figures))


def _figures(tmp: Path) -> None:
    (tmp / "figs").mkdir()
    (tmp / "figs" / "fig2.png").write_bytes(b"a committed figure\n")


def _files(tmp: Path) -> None:
    _config(tmp)
    (tmp / "existing").write_text("mine\n")
    (tmp / "full").mkdir()
    (tmp / "full" / "report.md").write_text("my own notes\n")


@dataclass(frozen=True)
class Bad:
    """One bad invocation: ``argv``, extra ``setup`` of its files, a piece of its line."""

    argv: str
    says: str
    setup: Callable[[Path], None] | None = None
    subprocess: bool = False
    cwd: Path | None = None  # default: the test's directory


RUN = "run {tmp}/f.yaml --duration 0.001 --quiet"
CASES: dict[str, Bad] = {
    # --- hydro run: where the bag goes
    "out-existing-file": Bad(RUN + " --out {tmp}/existing", "exists and is not a directory"),
    "out-non-empty-dir": Bad(RUN + " --out {tmp}/full", "the directory is not empty"),
    "out-read-only-dir": Bad(RUN + f" --out {UNWRITABLE}/hydro-bag",
                             f"cannot create a directory in {UNWRITABLE}"),
    "out-proc": Bad(RUN + " --out /proc/x", "cannot create a directory in /proc"),
    "out-dev-null": Bad(RUN + " --out /dev/null/x", "/dev/null is not a directory"),
    "default-bags-read-only-cwd": Bad(RUN, f"cannot create a directory in {UNWRITABLE}",
                                      cwd=UNWRITABLE),
    # --- hydro run: the parameter file
    "config-missing": Bad("run {tmp}/nothing.yaml", "nothing.yaml: cannot read"),
    "config-not-utf8": Bad(RUN, "not UTF-8 text", _latin1, subprocess=True),
    "x3_ref-array": Bad(RUN, "parameter 'x3_ref' = [0.1, 0.2]",
                        lambda t: _config(t, "x3_ref: 0.2", "x3_ref: [0.1, 0.2]")),
    "x3_ref-below-stroke": Bad(RUN, "parameter 'x3_ref' = -5.0 is invalid: allowed a position "
                               "within the stroke", lambda t: _config(t, "x3_ref: 0.2",
                                                                      "x3_ref: -5.0")),
    "x3_ref-1e300": Bad(RUN, "within the stroke", lambda t: _config(t, "x3_ref: 0.2",
                                                                     "x3_ref: 1e300")),
    "initial_state-1e300": Bad(RUN, "hydro_plant.initial_state",
                               lambda t: _config(t, "initial_state: [0.0, 0.0, 0.0]",
                                                 "initial_state: [0.0, 0.0, 1.0e300]")),
    "observer-initial-beyond-stroke": Bad(RUN, "hydro_observer.initial_state",
                                          lambda t: _config(t, "initial_state: [0.0, 0.0, -0.1]",
                                                            "initial_state: [0.0, 0.0, -0.4]")),
    "initial-pressure-beyond-supply": Bad(RUN, "beyond +-P_s",
                                          lambda t: _config(t, "initial_state: [0.0, 0.0, 0.0]",
                                                            "initial_state: [4.0e7, 0.0, 0.0]")),
    "section-typo": Bad(RUN, "/hydro_observr: no node of the rig has this name; did you mean "
                        "hydro_observer?", lambda t: _config(t, "hydro_observer:",
                                                             "hydro_observr:")),
    "unknown-key": Bad(RUN, "/hydro_plant foo: unknown parameter",
                       lambda t: _config(t, "    dk_l: 25000.0\n",
                                         "    dk_l: 25000.0\n    foo: 1.0\n")),
    "key-typo-in-section": Bad(RUN, "watchdog.timout: unknown parameter; did you mean "
                               "watchdog.timeout?",
                               lambda t: _config(t, "    dk_l: 25000.0\n", "    dk_l: 25000.0\n"
                                                 "    watchdog: {timout: 0.2}\n")),
    "controller-key-in-plant": Bad(RUN, "/hydro_plant x3_ref: unknown parameter",
                                   lambda t: _config(t, "    dk_l: 25000.0\n",
                                                     "    dk_l: 25000.0\n    x3_ref: 0.1\n")),
    "plant-section-deleted": Bad(RUN, "no section for hydro_plant", _without_plant),
    "int-for-double": Bad(RUN, "parameter 'u_max' = 1 is invalid: allowed a floating-point",
                          lambda t: _config(t, "u_max: 0.01", "u_max: 1")),
    # --- hydro run: -p and other options
    "p-typo": Bad(RUN + " -p watchdog.timout:=0.2",
                  "-p watchdog.timout: unknown parameter; did you mean watchdog.timeout?"),
    "p-unknown": Bad(RUN + " -p no_such:=1.0", "-p no_such: unknown parameter"),
    "p-Te-1e6": Bad(RUN.replace(" --duration 0.001", "") + " -p Te:=1.0e6",
                    "at least one sample"),
    "duration-1e-9": Bad(RUN.replace("0.001", "1e-9"), "at least one sample"),
    "duration-nan": Bad(RUN.replace("0.001", "nan"), "argument --duration"),
    "p-Te-1e-15": Bad(RUN + " -p Te:=1.0e-15", "parameter 'Te' = 1e-15"),
    "p-mapping": Bad(RUN + " -p 'x3_ref:={{a: 1.0}}'", "expected one value, not a mapping"),
    "p-nan": Bad(RUN + " -p u_max:=nan", "-p parameter 'u_max' = nan"),
    "standby-bad-name": Bad(RUN + " --standby 'bad name'", "'bad name' is no node name"),
    "realtime-20us": Bad("run {config}/fig5.yaml --mode realtime --out {tmp}/rt "
                         "--bench {tmp}/bench.json",
                         "realtime at Te = 2e-05 s (5e+04 Hz) cannot be held: the loop ran at "
                         "most 2855 samples/s in one process even in lockstep", _bench),
    "bench-missing": Bad(RUN + " --bench {tmp}/nothing.json",
                         "nothing.json: cannot read: No such file"),
    "bench-not-figures": Bad(RUN + " --bench {tmp}/bench.json",
                             "bench.json: not the figures of hydro bench --json (no "
                             "'lockstep_paired')",
                             lambda t: _bench(t, {k: v for k, v in BENCH.items()
                                                  if k != "lockstep_paired"})),
    "from-bag-missing-file": Bad("run --from-bag {tmp}/bag --out {tmp}/rerun",
                                 "cannot read gone_0.mcap: No such file", _bag_missing_file),
    # --- the other subcommands
    "bench-negative-runs": Bad("bench --batch-runs -1", "argument --batch-runs"),
    "bench-missing-config": Bad("bench --config /missing", "/missing: cannot read"),
    "report-x3-ref-nan": Bad(f"report {BAG} --x3-ref nan", "argument --x3-ref"),
    "report-into-a-report": Bad(f"report {BAG} --out {{tmp}}/full --no-plots",
                                "the directory is not empty"),
    "report-into-a-file": Bad(f"report {BAG} --out {{tmp}}/existing --force --no-plots",
                              "exists and is not a directory"),
    "report-engine-typo": Bad("report --engine {tmp}/f.yaml --out {tmp}/r --no-plots",
                              "did you mean watchdog.timeout?",
                              lambda t: _config(t, "    dk_l: 25000.0\n", "    dk_l: 25000.0\n"
                                                "    watchdog: {timout: 0.2}\n")),
    "redrive-typo": Bad(f"replay {BAG} --redrive {{tmp}}/f.yaml --out {{tmp}}/r",
                        "did you mean hydro_observer?",
                        lambda t: _config(t, "hydro_observer:", "hydro_observr:")),
    "replay-no-rig-bag": Bad("replay {tmp}/chatter", "not a rig bag", _chatter_bag),
    "replay-rate-nan": Bad(f"replay {BAG} --rate nan", "argument --rate"),
    "switch-bad-name": Bad("switch --to 'bad name'", "'bad name' is no node name"),
    "switch-no-rig": Bad("switch --to ghost --timeout 0.5", "within 0.5 s", subprocess=True),
    "figures-into-a-file": Bad("figures --from-engine {config} --only 2 --duration 0.001 "
                               "--out {tmp}/existing", "existing: not a directory"),
    "figures-over-existing": Bad("figures --from-engine {config} --only 2 --duration 0.001 "
                                 "--out {tmp}/figs", "figs/fig2.png exist: pass --force",
                                 _figures),
    # --- nodes started by hand
    "node-p-unknown": Bad("hydro_plant.node --ros-args --params-file {tmp}/f.yaml -p foo:=1",
                          "hydro_plant: -p foo: unknown parameter", subprocess=True),
    "node-section-typo": Bad("hydro_plant.node --ros-args --params-file {tmp}/f.yaml",
                             "watchdog.timout: unknown parameter; did you mean "
                             "watchdog.timeout?",
                             lambda t: _config(t, "    dk_l: 25000.0\n", "    dk_l: 25000.0\n"
                                               "    watchdog: {timout: 0.2}\n"),
                             subprocess=True),
}


def _snapshot(*roots: Path) -> dict[str, str]:
    """path -> content hash (or '/' for a directory) of everything under ``roots``."""
    seen: dict[str, str] = {}
    for root in roots:
        for path in [root, *root.rglob("*")]:
            seen[str(path)] = "/" if path.is_dir() else hashlib.sha256(
                path.read_bytes()).hexdigest()
    return seen


def _run(case: Bad, argv: list[str], cwd: Path, capfd: pytest.CaptureFixture[str],
         monkeypatch: pytest.MonkeyPatch) -> tuple[int, str]:
    if case.subprocess:
        command = [sys.executable, "-m", argv[0], *argv[1:]] if argv[0].endswith(".node") \
            else [str(Path(sys.executable).with_name("hydro")), *argv]
        done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=60)
        return done.returncode, done.stderr
    monkeypatch.chdir(cwd)
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse
        code = int(exc.code or 0)
    return code, capfd.readouterr().err


@pytest.mark.parametrize("name", list(CASES))
def test_a_bad_invocation_exits_2_with_one_line_and_touches_nothing(
    name: str, tmp_path: Path, capfd: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    case = CASES[name]
    _files(tmp_path)
    if case.setup is not None:
        case.setup(tmp_path)
    argv = [a.format(tmp=tmp_path, config=CONFIG) for a in shlex.split(case.argv)]
    before = _snapshot(tmp_path, BAG)
    code, err = _run(case, argv, case.cwd or tmp_path, capfd, monkeypatch)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert "Traceback" not in err
    assert len(lines) == 1, err
    assert case.says in lines[0], lines[0]
    for path in {a for a in argv if a.startswith(str(tmp_path))}:
        assert lines[0].count(path) <= 1, lines[0]  # a path once: never 'hydro: f: f: ...'
    assert _snapshot(tmp_path, BAG) == before
    assert not Path(UNWRITABLE / "hydro-bag").exists()


def test_a_realtime_run_is_checked_against_the_rates_a_bench_measured(tmp_path: Path) -> None:
    """A bench that ran the loop at 2 855 loops/s in one process, 1 089 across processes and
    held 1 kHz in realtime there: 2 kHz in one process is a warning, not a refusal; across
    processes a refusal; 1 kHz across processes is held. The figures quoted are the file's."""
    _bench(tmp_path)
    bench = cli.bench_limits(str(tmp_path / "bench.json"))
    warning = cli.realtime_warning(5e-4, processes=False, bench=bench)
    assert warning == (f"warning: realtime at 2000 Hz in one process: above the 1000 Hz that "
                       f"realtime held across processes in {tmp_path}/bench.json; expect "
                       "missing commands and overruns")
    assert cli.realtime_warning(1e-3, processes=True, bench=bench) is None
    with pytest.raises(ValueError, match="cannot be held: the loop ran at most 1089 samples/s "
                       "across processes even in lockstep") as refused:
        cli.realtime_warning(5e-4, processes=True, bench=bench)
    assert "Te >= 0.001 s (held across processes there)" in str(refused.value)
    # paired: its own lockstep rate and its own held rate
    assert cli.realtime_warning(1e-3, processes=True, paired=True, bench=bench) is not None
    assert cli.realtime_warning(2e-3, processes=True, paired=True, bench=bench) is None


def test_a_realtime_run_on_an_unmeasured_machine_is_warned_about() -> None:
    """No bench, no rate to quote: every realtime topic-graph run says so in one line and
    points to the measurement, whatever its rate."""
    for te in (1e-3, 2e-5):
        warning = cli.realtime_warning(te, processes=True)
        assert warning is not None and len(warning.splitlines()) == 1
        assert "not measured" in warning and "hydro bench --json FILE" in warning
        assert "docs/performance.md" in warning and "--bench FILE" in warning


def test_a_switch_to_a_controller_that_is_not_there_fails_fast(own_domain_context: Any) -> None:
    """With a controller announced and no /ghost, ``hydro switch --to ghost`` says so about a
    second after the announcement arrives, not when its 30 s timeout is over."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.node import Node

    from hydro_msgs_py import topics
    from hydro_node_common import CONTROLLER_STATE_QOS

    node = Node("announcer", context=own_domain_context)
    try:
        node.create_publisher(DiagnosticStatus, topics.CONTROLLER_STATE, CONTROLLER_STATE_QOS
                              ).publish(DiagnosticStatus(name="/hydro_controller",
                                                         message="active"))
        start = time.monotonic()
        done = subprocess.run([str(Path(sys.executable).with_name("hydro")), "switch", "--to",
                               "ghost", "--timeout", "30"], capture_output=True, text=True,
                              timeout=60)
        wall = time.monotonic() - start
    finally:
        node.destroy_node()
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip() == ("hydro switch: no controller /ghost: the controllers in "
                                   "the rig are /hydro_controller")
    assert wall < 15.0  # process start, discovery and the 1 s grace; the timeout is 30 s
