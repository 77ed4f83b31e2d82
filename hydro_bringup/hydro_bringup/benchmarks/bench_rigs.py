"""The cost curve of namespaced rigs on one machine (``hydro bench --rigs 1,2,4``).

N rigs at once, each a one-process lockstep graph with its recorder in its own OS process,
under /rig1 ... /rigN in one ROS domain (docs/performance.md, "What limits each figure").
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

WORKER = "hydro_bringup.benchmarks.bench_rigs"


@dataclasses.dataclass(frozen=True)
class RigFigures:
    """One rig process of a cost-curve point."""

    namespace: str
    samples: int
    loops_per_s: float
    max_rss_mb: float
    first_sample_at: float  # CLOCK_MONOTONIC [s], as the rig's recorder received sample 0
    last_sample_at: float


@dataclasses.dataclass(frozen=True)
class CostPoint:
    """N rigs at once.

    Sample times are CLOCK_MONOTONIC, the same clock in every process, so the rigs' windows
    compare: the aggregate rate is all the rigs' samples over the window from the first rig's
    sample 0 to the last rig's last sample, and ``overlap`` says how much of that window all N
    rigs were running (start-up skew makes it less than 1).
    """

    rigs: int
    aggregate_loops_per_s: float
    overlap: float  # share of the aggregate window during which all N rigs ran
    mean_loops_per_s: float  # per rig
    min_loops_per_s: float
    max_rss_mb: float  # the largest rig process
    total_rss_mb: float  # the rig processes together (each one's max)
    per_rig: list[RigFigures]


def cost_point(config: Path, work: Path, duration: float, rigs: int) -> CostPoint:
    """Run ``rigs`` rigs at once for ``duration`` simulated seconds each, recording to bags
    under ``work``. Raises RuntimeError if a rig fails."""
    work.mkdir(parents=True, exist_ok=True)
    children: list[tuple[str, Path, Path, subprocess.Popen[bytes]]] = []
    try:
        for i in range(1, rigs + 1):
            namespace, figures, log = f"/rig{i}", work / f"rig{i}.json", work / f"rig{i}.log"
            with log.open("wb") as sink:
                children.append((namespace, figures, log, subprocess.Popen(
                    [sys.executable, "-m", WORKER, str(config), str(work / f"rig{i}"),
                     repr(duration), namespace, str(figures)],
                    stdin=subprocess.DEVNULL, stdout=sink, stderr=subprocess.STDOUT)))
        per_rig = []
        for namespace, figures, log, child in children:
            if child.wait() != 0 or not figures.exists():
                tail = log.read_text(errors="replace")[-500:]
                raise RuntimeError(f"rig {namespace} failed (exit {child.returncode}): {tail}")
            got = json.loads(figures.read_text())
            per_rig.append(RigFigures(namespace, got["samples"], got["loops_per_s"],
                                      got["max_rss_mb"], got["first_sample_at"],
                                      got["last_sample_at"]))
    finally:
        for *_, child in children:
            if child.returncode is None:
                child.kill()
                child.wait()
    return _point(per_rig)


def _point(per_rig: Sequence[RigFigures]) -> CostPoint:
    start = min(r.first_sample_at for r in per_rig)
    end = max(r.last_sample_at for r in per_rig)
    common = min(r.last_sample_at for r in per_rig) - max(r.first_sample_at for r in per_rig)
    window = end - start
    rates = [r.loops_per_s for r in per_rig]
    return CostPoint(
        rigs=len(per_rig),
        aggregate_loops_per_s=sum(r.samples - 1 for r in per_rig) / window if window > 0 else 0.0,
        overlap=max(0.0, common) / window if window > 0 else 0.0,
        mean_loops_per_s=sum(rates) / len(rates),
        min_loops_per_s=min(rates),
        max_rss_mb=max(r.max_rss_mb for r in per_rig),
        total_rss_mb=sum(r.max_rss_mb for r in per_rig),
        per_rig=list(per_rig),
    )


def main(argv: Sequence[str] | None = None) -> int:
    """One rig process of a cost-curve point; runs the rig and writes its figures (JSON).

    ``python -m hydro_bringup.benchmarks.bench_rigs CONFIG OUT DURATION NAMESPACE FIGURES``

    Returns:
        0; 1 if the run failed or its recorder missed its first or last sample.
    """
    from hydro_bringup.running.graph import GraphRunner

    config, out, duration, namespace, figures = sys.argv[1:] if argv is None else argv
    with GraphRunner(config, out, duration=float(duration), namespace=namespace,
                     log_level="warn") as runner:
        result = runner.run()
        assert runner.recorder is not None
        first, last = runner.recorder.first_at, runner.recorder.last_at
    if not result.ok or first is None or last is None:
        print(f"{namespace}: {result.error or 'incomplete'}", file=sys.stderr)
        return 1
    Path(figures).write_text(json.dumps({
        "samples": result.completed, "loops_per_s": result.loops_per_s,
        "max_rss_mb": peak_rss_mb(), "first_sample_at": first, "last_sample_at": last}))
    return 0


def peak_rss_mb() -> float:
    """This process's peak resident set size [MiB] since its exec (VmHWM).

    VmHWM of /proc/self/status, not ``ru_maxrss``, which for a child started from a large
    process counts that process's pages at the fork too.

    Raises:
        RuntimeError: /proc/self/status has no VmHWM line.
    """
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


if __name__ == "__main__":
    sys.exit(main())
