"""``hydro live [--port P] [--namespace NS] [--rate HZ] [--wait S]``: the live view of a rig that
something else started, joined as ``hydro record`` joins one (running.record_command.find_rig),
served until the plant leaves the graph or Ctrl-C / SIGTERM; docs/foxglove/README.md.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from hydro_bringup.cli_support import EXIT_FAILED, EXIT_OK, Subcommand, usage_error
from hydro_bringup.closed_loop.scenario import PLANT
from hydro_bringup.live.node import LiveNode
from hydro_bringup.live.options import DEFAULT_HOST, DEFAULT_PORT, add_rate, port_number
from hydro_bringup.live.server import LiveError, LiveServer
from hydro_bringup.running.record_command import (
    GONE_SCANS,
    SCAN_S,
    WAIT_S,
    RigNotFound,
    find_rig,
    graph_nodes,
)
from hydro_msgs_py import topics
from hydro_node_common import StopRequest


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", type=port_number, default=DEFAULT_PORT,
                        help=f"the WebSocket port (default {DEFAULT_PORT}; 0: any free one)")
    parser.add_argument("--host", default=DEFAULT_HOST,
                        help=f"the address to listen on (default {DEFAULT_HOST}; 0.0.0.0: every "
                        "interface)")
    parser.add_argument("--namespace", default="", metavar="NS",
                        help="the rig's namespace ('/rig1'; default: none)")
    add_rate(parser, "--rate")
    parser.add_argument("--wait", type=float, default=WAIT_S, metavar="S",
                        help=f"longest wait for the rig's nodes, seconds (default {WAIT_S:g}; "
                             "0: no limit)")


def serve(context: Context, server: LiveServer, namespace: str, stop: StopRequest) -> LiveNode:
    """Serve the rig under ``namespace`` until its plant has left the graph or ``stop``; the
    node (its counts), destroyed."""
    node = LiveNode(server, context=context, namespace=namespace)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        missed, scanned = 0, 0.0
        while not stop.requested and missed < GONE_SCANS:
            executor.spin_once(timeout_sec=0.1)
            now = time.monotonic()
            if now - scanned >= SCAN_S:
                scanned = now
                names = {n.name for n in graph_nodes(node, namespace)}
                missed = 0 if f"{namespace}/{PLANT}" in names else missed + 1
    finally:
        executor.shutdown()
        node.destroy_node()
    return node


def main(args: argparse.Namespace) -> int:
    try:
        namespace = topics.check_namespace(args.namespace)
    except ValueError as exc:
        return usage_error(str(exc))
    stop = StopRequest()
    previous = stop.install()
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    rig_name = f"the rig under {namespace}" if namespace else "the rig"
    try:
        try:
            rig = find_rig(context, namespace, stop, args.wait)
        except RigNotFound as exc:
            print(f"hydro live: FAILED: {exc}", file=sys.stderr)
            return EXIT_FAILED
        try:
            server = LiveServer(topics.MESSAGE_TYPES, float(rig.parameters[PLANT]["Te"]),
                                port=args.port, host=args.host, rate=args.live_rate,
                                name=f"hydro-rig {namespace}".strip())
        except LiveError as exc:
            return usage_error(str(exc))
        print(f"hydro live: {rig_name} on {server.url} (Foxglove: Open connection, Foxglove "
              "WebSocket); Ctrl-C ends it", file=sys.stderr)
        try:
            node = serve(context, server, namespace, stop)
        finally:
            server.close()
        served = ", ".join(f"{t} {n}" for t, n in server.sent.items() if n)
        print(f"hydro live: {rig_name}: {sum(node.counts.values())} messages received, "
              f"{sum(server.sent.values())} served ({served or 'none'})")
        return EXIT_OK
    except KeyboardInterrupt:
        print("hydro live: interrupted", file=sys.stderr)
        return EXIT_OK
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        rclpy.try_shutdown(context=context)


SUBCOMMAND = Subcommand(
    "live", "serve a running rig's topics to Foxglove (its WebSocket protocol)", _arguments,
    main)
