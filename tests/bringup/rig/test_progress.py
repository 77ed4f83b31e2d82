"""The progress bar: tqdm on a terminal, nothing at all where stderr is a file or a pipe."""

from __future__ import annotations

import fcntl
import io
import os
import struct
import subprocess
import sys
import termios
from pathlib import Path

from hydro_bringup.rig.progress import ProgressBar

ROOT = Path(__file__).resolve().parents[3]


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _feed(bar: ProgressBar) -> None:
    for sample in (0, 50, 100, 200):
        bar(sample, 200, 0.01 * (sample + 1))
    bar.end()


def test_silent_when_not_a_terminal() -> None:
    stream = io.StringIO()
    _feed(ProgressBar(2e-5, stream))
    assert stream.getvalue() == ""


def test_a_bar_on_a_terminal() -> None:
    stream = Terminal()
    _feed(ProgressBar(2e-5, stream))
    text = stream.getvalue()
    assert "\r" in text and "200/200" in text and "t=0.0040/0.0040 s" in text and "RTF" in text


def test_hydro_run_shows_it_on_a_terminal_only(tmp_path: Path) -> None:
    """The command itself: stderr a pseudo-terminal gets the bar, a log file gets none."""
    args = [sys.executable, "-m", "hydro_bringup.cli", "run", str(ROOT / "config" / "fig7.yaml"),
            "--duration", "0.002"]
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # 120 columns
    try:
        with subprocess.Popen([*args, "--out", str(tmp_path / "tty")], stdout=subprocess.PIPE,
                              stderr=slave) as child:
            os.close(slave)
            chunks = []
            while True:
                try:
                    chunk = os.read(master, 4096)
                except OSError:  # EIO: the child closed the terminal
                    break
                if not chunk:
                    break
                chunks.append(chunk)
            assert child.wait(timeout=60) == 0
    finally:
        os.close(master)
    shown = b"".join(chunks).decode(errors="replace")
    assert "100/100" in shown and "RTF" in shown, shown
    log = tmp_path / "stderr.log"
    with log.open("wb") as sink:
        done = subprocess.run([*args, "--out", str(tmp_path / "file")], stdout=subprocess.PIPE,
                              stderr=sink, timeout=60)
    assert done.returncode == 0
    assert log.read_text() == ""
