"""Measure how long two ROS 2 processes on this machine take to discover each other.

Usage (after ``source scripts/env.sh``)::

    python scripts/dds_discovery_check.py [--runs 5] [--no-profile]

Each run starts a child process holding an echo node (subscribes /dds_check/ping, republishes on
/dds_check/pong) and waits until the child's node exists.  Then, timed from this process's
rclpy.init(), it creates a node, a publisher and a subscription here and measures when (1) the
child's node appears in this node's graph, (2) the publisher is matched with the child's
subscription and (3) the first ping comes back as a pong.  It also lists the UDP addresses
that each process's sockets are bound to, which shows whether anything listens beyond the
loopback interface.  Each run uses its own ROS_DOMAIN_ID.  ``--no-profile`` unsets the Fast
DDS profile variables, for comparison.
"""

from __future__ import annotations

import argparse
import os
import random
import select
import socket
import statistics
import struct
import subprocess
import sys
import time
from pathlib import Path

PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
READY = "READY"


def udp_bind_addresses(pid: int) -> list[str]:
    """'ip:port' of every UDP socket held by process ``pid`` (from /proc)."""
    inodes: set[str] = set()
    fd_dir = Path(f"/proc/{pid}/fd")
    for fd in fd_dir.iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[len("socket:[") : -1])
    found: list[str] = []
    for table in ("udp", "udp6"):
        lines = Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        for line in lines:
            fields = line.split()
            if fields[9] not in inodes:
                continue
            hex_ip, hex_port = fields[1].split(":")
            if table == "udp":
                ip = socket.inet_ntoa(struct.pack("<I", int(hex_ip, 16)))
            else:
                ip = "[" + hex_ip + "]"
            found.append(f"{ip}:{int(hex_port, 16)}")
    return sorted(found)


def child_main() -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import String

    # Jazzy's rclpy.init() returns None (no context manager), hence try/finally.
    rclpy.init()
    try:
        node = rclpy.create_node("dds_check_echo")
        pong = node.create_publisher(String, "/dds_check/pong", 10)
        node.create_subscription(String, "/dds_check/ping", pong.publish, 10)
        print(READY, flush=True)
        try:
            rclpy.spin(node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    return 0


def one_run(
    domain_id: int, timeout: float
) -> tuple[float, float, float, list[str], list[str]]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    child = subprocess.Popen(
        [sys.executable, __file__, "--child"], env=env, stdout=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout is not None
        ready, _, _ = select.select([child.stdout], [], [], timeout)
        if not ready or child.stdout.readline().strip() != READY:
            raise RuntimeError("echo child did not start")
        ctx = rclpy.Context()
        t0 = time.monotonic()
        rclpy.init(context=ctx, domain_id=domain_id)
        try:
            executor = SingleThreadedExecutor(context=ctx)
            node = rclpy.create_node("dds_check_probe", context=ctx)
            executor.add_node(node)
            got: list[str] = []
            ping = node.create_publisher(String, "/dds_check/ping", 10)

            def on_pong(msg: String) -> None:
                got.append(msg.data)

            node.create_subscription(String, "/dds_check/pong", on_pong, 10)
            t_node = t_match = t_pong = float("nan")
            deadline = t0 + timeout
            while time.monotonic() < deadline:
                now = time.monotonic() - t0
                if t_node != t_node and "dds_check_echo" in node.get_node_names():
                    t_node = now
                if t_match != t_match and ping.get_subscription_count() >= 1:
                    t_match = now
                if t_match == t_match:
                    ping.publish(String(data="ping"))
                executor.spin_once(timeout_sec=0.002)
                if got and t_pong != t_pong:
                    t_pong = time.monotonic() - t0
                if t_pong == t_pong and t_node == t_node:
                    break
            own = udp_bind_addresses(os.getpid())
            theirs = udp_bind_addresses(child.pid)
            executor.remove_node(node)
            node.destroy_node()
            executor.shutdown()
        finally:
            ctx.try_shutdown()
        return t_node, t_match, t_pong, own, theirs
    finally:
        child.terminate()
        child.wait(timeout=10)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--timeout", type=float, default=10.0)
    parser.add_argument("--no-profile", action="store_true")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        return child_main()
    if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        message = "ROS_AUTOMATIC_DISCOVERY_RANGE is not LOCALHOST: source scripts/env.sh"
        print(message, file=sys.stderr)
        return 2
    if args.no_profile:
        for var in PROFILE_VARS:
            os.environ.pop(var, None)
    profile = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", "(none)")
    print(f"profile: {profile}")
    rows: list[tuple[float, float, float]] = []
    base = random.randint(1, 100 - args.runs)
    for k in range(args.runs):
        t_node, t_match, t_pong, own, theirs = one_run(base + k, args.timeout)
        rows.append((t_node, t_match, t_pong))
        print(
            f"run {k} domain {base + k}: peer node seen {t_node * 1e3:7.1f} ms, "
            f"publisher matched {t_match * 1e3:7.1f} ms, round trip {t_pong * 1e3:7.1f} ms"
        )
        if k == 0:
            print(f"  UDP sockets here:  {' '.join(own)}")
            print(f"  UDP sockets child: {' '.join(theirs)}")
    if any(t != t for row in rows for t in row):
        print("FAILED: some runs did not complete", file=sys.stderr)
        return 1
    for i, label in enumerate(("peer node seen", "publisher matched", "first round trip")):
        ms = [row[i] * 1e3 for row in rows]
        print(
            f"{label}: median {statistics.median(ms):.1f} ms "
            f"(min {min(ms):.1f}, max {max(ms):.1f}) over {len(ms)} runs"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
