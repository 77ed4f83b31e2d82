"""Soak the composed rig in real time: ``hydro run CONFIG --composed --mode realtime`` for a
chosen duration, sampling the rig's RSS (all its processes), its bag's size and the plant's
overruns (its /diagnostics report, every second), into a JSON and a PNG plot; docs/performance.md,
"Soak". Exit 1 where memory grew beyond start-up, a sample is missing from the bag, or the
overruns exceed --max-missed.

    python scripts/soak.py                       # 10 minutes of config/fig7.yaml
    python scripts/soak.py --duration 120 --out bags/soak
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import psutil  # type: ignore[import-untyped]
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
from ros_domain import free_domain_id  # noqa: E402

STARTUP_S = 20.0  # RSS may grow this long (compiling, the bag's first chunks): the baseline after
PLANT = "hydro_plant"


def rss_bytes(root: psutil.Process) -> tuple[int, dict[str, int]]:
    """The RSS of ``root`` and all its descendants: the sum, and per process (name-pid)."""
    per: dict[str, int] = {}
    for proc in [root, *root.children(recursive=True)]:
        try:
            per[f"{proc.name()}-{proc.pid}"] = proc.memory_info().rss
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return sum(per.values()), per


def bag_bytes(directory: Path) -> int:
    if not directory.is_dir():
        return 0
    return sum(p.stat().st_size for p in directory.iterdir() if p.is_file())


class PlantReports:
    """The plant's latest /diagnostics values (sample, overruns), from a node of our own."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        from hydro_node_common import DIAGNOSTICS, DIAGNOSTICS_QOS, status_values

        self.values: dict[str, str] = {}
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("hydro_soak_probe", context=self.context,
                                      start_parameter_services=False)

        def on_report(msg: Any) -> None:
            for status in msg.status:
                if (status.hardware_id or status.name).strip("/") == PLANT:
                    self.values = status_values(status)

        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS, on_report, DIAGNOSTICS_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: BLE001 - shutting down
                return

    def close(self) -> None:
        import rclpy

        self._stop.set()
        self._thread.join()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def recorded_counts(directory: Path) -> dict[str, int]:
    """Topic -> message count, from the bag's metadata.yaml."""
    meta = yaml.safe_load((directory / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: int(t["message_count"])
            for t in info["topics_with_message_count"]}


def samples_of(config: Path, duration: float) -> int:
    """The samples a run of ``config`` for ``duration`` makes (the scenario's own count)."""
    from hydro_bringup.closed_loop.scenario import Scenario
    from hydro_msgs_py.scenario import load_params_file

    return int(Scenario.from_params(load_params_file(config), duration).samples)


def plot(samples: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [s["t_s"] for s in samples]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    axes[0].plot(t, [s["rss_bytes"] / 2**20 for s in samples])
    axes[0].set_ylabel("RSS, all processes [MiB]")
    axes[1].plot(t, [s["bag_bytes"] / 2**20 for s in samples])
    axes[1].set_ylabel("bag [MiB]")
    axes[2].plot(t, [s["overruns"] for s in samples])
    axes[2].set_ylabel("plant overruns")
    axes[2].set_xlabel("wall time [s]")
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default=str(ROOT / "config" / "fig7.yaml"))
    parser.add_argument("--duration", type=float, default=600.0, help="seconds (default 600)")
    parser.add_argument("--interval", type=float, default=1.0, help="sampling period, seconds")
    parser.add_argument("--max-missed", type=float, default=1.0, metavar="PERCENT",
                        help="overruns allowed, percent of the samples (default 1)")
    parser.add_argument("--max-growth", type=float, default=16.0, metavar="MIB",
                        help=f"RSS growth allowed after the first {STARTUP_S:g} s (default 16)")
    parser.add_argument("--out", type=Path, default=None,
                        help="directory for the bag, soak.json and soak.png "
                        "(default bags/soak-<time>)")
    parser.add_argument("--drop-bag", action="store_true",
                        help="delete the bag at the end (it grows ~30 MB per second)")
    args = parser.parse_args(argv)
    out = args.out or ROOT / "bags" / time.strftime("soak-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    domain = free_domain_id(os.getpid() % 100 + 1)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    command = [sys.executable, "-m", "hydro_bringup.cli", "run", args.config, "--composed",
               "--mode", "realtime", "--duration", f"{args.duration:g}", "--out", str(bag),
               "--max-missed", f"{args.max_missed:g}", "--quiet"]
    reports = PlantReports(domain)
    started = time.monotonic()
    child = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True)
    output: list[str] = []
    reader = threading.Thread(target=lambda: output.extend(child.stdout or []), daemon=True)
    reader.start()
    root = psutil.Process(child.pid)
    samples: list[dict[str, Any]] = []
    try:
        while child.poll() is None:
            try:
                rss, per = rss_bytes(root)
            except psutil.NoSuchProcess:
                break
            values = reports.values
            samples.append({"t_s": round(time.monotonic() - started, 3), "rss_bytes": rss,
                            "rss_by_process": per, "bag_bytes": bag_bytes(bag),
                            "sample": int(values.get("sample", -1)),
                            "overruns": int(values.get("overruns", 0))})
            time.sleep(args.interval)
    except KeyboardInterrupt:
        child.send_signal(signal.SIGINT)
    finally:
        code = child.wait()
        reader.join(10.0)
        reports.close()
    summary = "".join(output)
    expected = samples_of(Path(args.config), args.duration)
    counts = recorded_counts(bag) if (bag / "metadata.yaml").is_file() else {}
    overruns = re.search(r"plant overruns (\d+)", summary)
    final_overruns = int(overruns.group(1)) if overruns else (
        samples[-1]["overruns"] if samples else -1)
    after = [s["rss_bytes"] for s in samples if s["t_s"] >= STARTUP_S]
    baseline = after[0] if after else 0
    growth = (max(after) - baseline) if after else 0
    verdict = {
        "memory_flat": bool(after) and growth <= args.max_growth * 2**20,
        "every_sample_recorded": counts.get("/hydro/plant/truth", 0) == expected,
        "overruns_within_max_missed": 0 <= final_overruns <= args.max_missed / 100 * expected,
        "run_exit_code": code,
    }
    result = {
        "command": command, "duration_s": args.duration, "samples_expected": expected,
        "wall_s": round(time.monotonic() - started, 1), "interval_s": args.interval,
        "rss_start_bytes": samples[0]["rss_bytes"] if samples else 0,
        "rss_after_startup_bytes": baseline, "rss_end_bytes": after[-1] if after else 0,
        "rss_max_bytes": max((s["rss_bytes"] for s in samples), default=0),
        "rss_growth_after_startup_bytes": growth, "startup_s": STARTUP_S,
        "bag_bytes": bag_bytes(bag), "counts": counts, "overruns": final_overruns,
        "overrun_share": final_overruns / expected if expected else 0.0,
        "verdict": verdict, "summary": summary, "samples": samples,
    }
    (out / "soak.json").write_text(json.dumps(result, indent=1) + "\n")
    mib = 2**20
    plot(samples, out / "soak.png",
         f"soak: {Path(args.config).name} composed realtime, {args.duration:g} s")
    print(summary.rstrip())
    print(f"soak: {args.duration:g} s; RSS {result['rss_start_bytes'] / mib:.0f} MiB at start, "
          f"{baseline / mib:.0f} MiB after {STARTUP_S:g} s, {result['rss_end_bytes'] / mib:.0f} "
          f"MiB at the end (growth {growth / mib:.1f} MiB); bag {result['bag_bytes'] / 1e6:.0f} "
          f"MB; overruns {final_overruns} ({100 * result['overrun_share']:.3g} %); "
          f"{out / 'soak.json'}, {out / 'soak.png'}")
    if args.drop_bag:
        shutil.rmtree(bag, ignore_errors=True)
    failed = [name for name, ok in verdict.items() if name != "run_exit_code" and not ok]
    if failed:
        print(f"soak: FAILED: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
