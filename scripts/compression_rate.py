"""The topic graph's lockstep rate with and without zstd chunks, runs interleaved so that the
machine's drift falls on both (docs/performance.md, "Compression").

    python scripts/compression_rate.py [RUNS_EACH]      # default 4
"""

from __future__ import annotations

import shutil
import statistics
import sys
import tempfile
from pathlib import Path

from hydro_bringup.running.graph import run_graph

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "fig7.yaml"
DURATION = 0.2


def main(argv: list[str]) -> int:
    runs = int(argv[0]) if argv else 4
    rates: dict[str, list[float]] = {"none": [], "zstd": []}
    with tempfile.TemporaryDirectory() as work:
        for rep in range(runs):
            for option in ("none", "zstd") if rep % 2 == 0 else ("zstd", "none"):
                out = Path(work) / f"{option}{rep}"
                result = run_graph(CONFIG, out, duration=DURATION, log_level="warn",
                                   bag_options={"compression": option})
                if not result.ok:
                    print(result.status_line(), file=sys.stderr)
                    return 1
                size = sum(f.stat().st_size for f in out.iterdir())
                rates[option].append(result.loops_per_s)
                print(f"{option}: {result.loops_per_s:.0f} loops/s, bag {size / 1e6:.2f} MB",
                      flush=True)
                shutil.rmtree(out)
    for option, values in rates.items():
        print(f"{option}: median {statistics.median(values):.0f}, min {min(values):.0f}, "
              f"max {max(values):.0f} loops/s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
