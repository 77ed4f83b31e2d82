"""Composed realtime fig7 with and without the live view, a Foxglove client subscribed to the
four rig topics in the runs with it; the plant's overruns of each (docs/performance.md, "Live
view"). Runs alternate without, with, with, without, so that the machine's drift falls on both.

    python scripts/live_timing.py [SECONDS]      # default 30 per run
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from support.foxglove_client import FoxgloveClient  # noqa: E402  (the tests' client)

PORT = 8799
TOPICS = ["/hydro/plant/position", "/hydro/plant/truth", "/hydro/observer/estimate",
          "/hydro/controller/command"]
SERVER_START_S = 3.0  # the live view serves once the run has started


def run(seconds: str, out: Path, live: bool) -> str:
    """One run's line: overruns, status, live messages received."""
    command = [sys.executable, "-m", "hydro_bringup.cli", "run", str(ROOT / "config" /
               "fig7.yaml"), "--composed", "--mode", "realtime", "--duration", seconds,
               "--out", str(out), "--quiet", *(["--live", str(PORT)] if live else [])]
    child = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True)
    client = None
    if live:
        time.sleep(SERVER_START_S)
        client = FoxgloveClient(PORT, TOPICS)
    text = child.communicate()[0]
    received = 0
    if client is not None:
        received = len(client.messages)
        client.close()
    overruns = re.search(r"plant overruns (\d+)", text)
    status = re.search(r"status\s+(.*)", text)
    return (f"live view {'on ' if live else 'off'}: overruns "
            f"{overruns.group(1) if overruns else '?'}, status "
            f"{status.group(1) if status else '?'}, live messages received {received}")


def main(argv: list[str]) -> int:
    seconds = argv[0] if argv else "30"
    with tempfile.TemporaryDirectory() as work:
        for i, live in enumerate((False, True, True, False)):
            print(run(seconds, Path(work) / f"run{i}", live), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
