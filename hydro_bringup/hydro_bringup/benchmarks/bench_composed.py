"""The composed rig's figures for `hydro bench`: lockstep loops/s with every sample recorded (and
without a bag, to show what the recording costs), realtime at the paper's Te = 20 us (real-time
factor and overruns, by the run's own verdict)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

from hydro_bringup.closed_loop.scenario import PLANT
from hydro_bringup.composed.runner import ComposedRunner
from hydro_msgs_py.bag.reader import read_metadata
from hydro_msgs_py.bag.run_records import RunRecords, decode_records
from hydro_msgs_py.qos import REALTIME


@dataclasses.dataclass(frozen=True)
class ComposedLockstep:
    """One composed lockstep run with its bag, and the same run without one."""

    samples: int
    loops_per_s: float  # recording every sample of every rig topic
    us_per_sample: float
    no_bag_loops_per_s: float  # the loop and the run's summary alone
    recording_us_per_sample: float  # the difference: building and writing the chunks
    bag_bytes_per_sim_s: float
    lossless: bool  # every rig topic has one message per sample (the run's own count)


@dataclasses.dataclass(frozen=True)
class ComposedRealtime:
    """One composed realtime run."""

    rate_hz: float
    samples: int
    wall_s: float
    realtime_factor: float
    overruns: int
    overrun_fraction: float
    held: bool  # RunResult.timing_held, as hydro run's status


def composed_lockstep(config: Path, out: Path, duration: float) -> ComposedLockstep:
    """fig7-like ``config`` for ``duration`` simulated seconds, composed, lockstep."""
    with ComposedRunner(config, out, duration=duration, timing="lockstep") as runner:
        recorded = runner.run()
    with ComposedRunner(config, None, duration=duration, timing="lockstep") as runner:
        bare = runner.run()
    for result in (recorded, bare):
        if not result.ok:
            raise RuntimeError(f"composed benchmark run failed: {result.status_line()}")
    size = sum(f.stat().st_size for f in out.glob("*.mcap"))
    us = 1e6 / recorded.loops_per_s
    return ComposedLockstep(
        recorded.completed, recorded.loops_per_s, us, bare.loops_per_s,
        us - 1e6 / bare.loops_per_s, size / (recorded.completed * recorded.te),
        all(n == recorded.completed for n in recorded.counts.values()))


def composed_realtime(config: Path, out: Path, duration: float) -> ComposedRealtime:
    """``config`` composed in realtime for ``duration`` seconds at its own Te, run as the
    command a user types (``hydro run CONFIG --composed --mode realtime``) in a process of its
    own, its figures read back from the bag's hydro_summary. In the bench's own process, and
    in a child spawned by it, the same run overran 0.3-4 % of its samples in hours where
    ``hydro run`` overran 0.003-0.06 %."""
    command = [sys.executable, "-m", "hydro_bringup.cli", "run", str(config), "--composed",
               "--mode", REALTIME, "--duration", f"{duration:g}", "--out", str(out), "--quiet"]
    proc = subprocess.run(command, capture_output=True, text=True)
    records = decode_records(read_metadata(out)) if out.exists() else RunRecords()
    summary, report = records.get("summary"), records.get("reports", {}).get(PLANT, {})
    if summary is None or summary["error"] or summary["diverged_at"] >= 0 or not report:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"composed realtime run failed (exit {proc.returncode}): {tail}")
    te = float(records["parameters"][PLANT]["Te"])
    overruns = int(report["overruns"])
    samples = summary["samples"]
    return ComposedRealtime(1.0 / te, summary["completed"], summary["completed"] / (
        summary["loops_per_s"] or 1.0), summary["loops_per_s"] * te, overruns,
        overruns / max(samples, 1), summary["status"] == "OK")
