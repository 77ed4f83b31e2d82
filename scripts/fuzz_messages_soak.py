#!/usr/bin/env python3
"""Soak of the message fuzzing (tests/bringup/running/test_fuzz_messages.py): ROUNDS runs of it,
each on a fresh graph with new random seeds (hypothesis derandomize off), so that a long soak
explores far more than the bounded examples CI runs. Exit 0 only if every round passed.

    .venv/bin/python scripts/fuzz_messages_soak.py --rounds 50
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TEST = ROOT / "tests" / "bringup" / "test_fuzz_messages.py"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=20, help="fresh-graph runs (default 20)")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error("--rounds must be >= 1")
    env = {**os.environ, "HYDRO_FUZZ_SOAK": "1"}
    failed = 0
    t0 = time.monotonic()
    for i in range(args.rounds):
        done = subprocess.run([sys.executable, "-m", "pytest", str(TEST), "-q", "-x",
                               "-p", "no:cacheprovider"], cwd=ROOT, env=env,
                              capture_output=True, text=True)
        last = (done.stdout.strip().splitlines() or ["(no output)"])[-1]
        print(f"round {i + 1}/{args.rounds}: {last}", flush=True)
        if done.returncode != 0:
            failed += 1
            print(done.stdout[-4000:], file=sys.stderr)
    print(f"{args.rounds - failed}/{args.rounds} rounds passed in {time.monotonic() - t0:.0f} s")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
