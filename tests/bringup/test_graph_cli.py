"""``hydro run``: the command line around the graph runner.

It is run as the user runs it (``python -m hydro_bringup.cli``, a child process), for the exit
codes, the progress bar on stderr, the summary on stdout, and Ctrl-C / SIGTERM: the run stops,
the bag is closed and kept, nothing is orphaned.
"""

from __future__ import annotations

import fcntl
import os
import re
import signal
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest

from hydro_bringup import cli
from hydro_msgs_py import bag, topics

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config"


def _hydro(*args: str) -> list[str]:
    return [sys.executable, "-m", "hydro_bringup.cli", *args]


def test_hydro_run_records_a_bag_and_prints_a_summary(tmp_path: Path) -> None:
    out = tmp_path / "run"
    done = subprocess.run(_hydro("run", str(CONFIG / "fig7.yaml"), "--out", str(out),
                                 "--duration", "0.004"),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "\r" not in done.stderr  # stderr is a pipe here: no progress bar (test_progress)
    assert "[INFO]" not in done.stderr  # node info is off the terminal (--verbose has it)
    summary = done.stdout
    for line in ("samples       200 / 200", "final error", "settling 2 %", "current       peak",
                 "guards        plant 0", "conditions    all ", "status        OK"):
        assert line in summary
    counts: dict[str, int] = {}
    for m in bag.read_messages(out):
        counts[m.topic] = counts.get(m.topic, 0) + 1
    for topic in (topics.POSITION, topics.TRUTH, topics.ESTIMATE, topics.COMMAND):
        assert counts[topic] == 200


@pytest.mark.parametrize(
    ("config", "fault", "line"),
    [
        ("fig7", ("Te: 2.0e-05", "Te: -1.0"),
         "parameter 'Te' = -1.0 is invalid: allowed a finite number > 0"),
        ("fig2", ("variant: linear_smc", "variant: pid"), "parameter 'variant' = 'pid'"),
        ("fig2", ("    L2: 100.0\n", "    L2: 100.0\n    L2: 5.0\n"), "key given twice"),
    ],
)
def test_a_bad_scenario_exits_2_with_one_line(
    config: str, fault: tuple[str, str], line: str, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    path = tmp_path / "bad.yaml"
    text = (CONFIG / f"{config}.yaml").read_text()
    assert fault[0] in text  # the fault applies to the file as it is
    path.write_text(text.replace(*fault))
    assert cli.main(["run", str(path), "--out", str(tmp_path / "b"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("hydro: ") and line in err
    assert not (tmp_path / "b").exists()  # nothing started


def test_a_bad_p_option_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["run", str(CONFIG / "fig7.yaml"), "-p", "Te=1", "--quiet"]) == 2
    assert "expected NAME:=VALUE" in capsys.readouterr().err
    assert cli.parse_param("Te:=1e-4") == ("Te", 1e-4)  # rcl typing: a double, not a string
    assert cli.parse_param("substeps:=2") == ("substeps", 2)


def _progress(stderr: str) -> float:
    """The simulated time the last progress bar shows, 0 before the first."""
    times = re.findall(r"t=([0-9.]+)/", stderr)
    return float(times[-1]) if times else 0.0


def _children(pid: int) -> list[int]:
    found = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                stat = (proc / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(proc.name))
    return found


@pytest.mark.parametrize(
    ("sig", "processes"), [(signal.SIGINT, False), (signal.SIGTERM, True)]
)
def test_a_signal_stops_the_run_with_the_bag_closed_and_kept(
    sig: signal.Signals, processes: bool, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    args = ["run", str(CONFIG / "fig7.yaml"), "--out", str(out), "--duration", "0.5"]
    # stderr a terminal, where the progress bar shows (a 120-column pseudo-terminal)
    terminal, stderr = os.openpty()
    fcntl.ioctl(stderr, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))
    child = subprocess.Popen(_hydro(*args, *(["--processes"] if processes else [])),
                             stdout=subprocess.PIPE, stderr=stderr, text=True,
                             start_new_session=True)
    os.close(stderr)
    try:
        seen = ""
        deadline = time.monotonic() + 30
        while _progress(seen) < 0.002 and time.monotonic() < deadline:  # 100 samples done
            seen += os.read(terminal, 4096).decode(errors="replace")
        assert _progress(seen) >= 0.002
        grandchildren = _children(child.pid)
        child.send_signal(sig)
        while True:  # drain the terminal to the end, so that the child never blocks on it
            try:
                if not os.read(terminal, 4096):
                    break
            except OSError:  # EIO: the child closed it
                break
        stdout, _ = child.communicate(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        os.close(terminal)
    assert child.returncode == 0
    assert "INTERRUPTED at sample" in stdout
    recorded = sum(1 for m in bag.read_messages(out, [topics.COMMAND]))
    assert 0 < recorded < 25000
    assert bag.read_metadata(out)["hydro_summary"]["interrupted"] == "true"
    if processes:
        assert len(grandchildren) == 3
    for pid in grandchildren:
        assert not Path(f"/proc/{pid}").exists()
