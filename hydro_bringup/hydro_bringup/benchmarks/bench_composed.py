"""The composed rig's figures for `hydro bench`: lockstep loops/s with every sample recorded (and
without a bag, to show what the recording costs), realtime at the paper's Te = 20 us (real-time
factor and overruns, by the run's own verdict)."""

from __future__ import annotations

import dataclasses
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from hydro_bringup.closed_loop.engine import PLANT
from hydro_bringup.composed.runner import ComposedRunner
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
    """``config`` composed in realtime for ``duration`` seconds at its own Te, in a process of
    its own (spawned), as ``hydro run`` runs it: in the bench's process, after the engine's
    batch and the lockstep rows (a large heap, their threads), the same 5 s overran 4.15 % of
    its samples where two 60 s runs of hydro run right after overran 0.056 % and 0.073 %."""
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=1, mp_context=context) as pool:
        return pool.submit(_composed_realtime, config, out, duration).result()


def _composed_realtime(config: Path, out: Path, duration: float) -> ComposedRealtime:
    with ComposedRunner(config, out, duration=duration, timing=REALTIME) as runner:
        result = runner.run()
    if result.error is not None or result.diverged_at >= 0:
        raise RuntimeError(f"composed realtime run failed: {result.status_line()}")
    overruns = result.counter(PLANT, "overruns")
    return ComposedRealtime(1.0 / result.te, result.completed, result.wall_s,
                            result.realtime_factor, overruns,
                            overruns / max(result.samples, 1), result.timing_held)
