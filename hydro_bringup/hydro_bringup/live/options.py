"""The live view's options (``--live [PORT]``, ``--live-rate``), light to import: ``hydro`` parses
them before anything of the live view is loaded; docs/foxglove/README.md.
"""

from __future__ import annotations

import argparse

from hydro_bringup.cli_support import positive_float
from hydro_bringup.live.decimate import DEFAULT_RATE

DEFAULT_PORT = 8765
"""Foxglove's default WebSocket port (ws://localhost:8765)."""
DEFAULT_HOST = "127.0.0.1"


def port_number(text: str) -> int:
    """A TCP port, 0 (any free one) to 65535; argparse.ArgumentTypeError otherwise."""
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a port number, 0 to 65535")
    return port


def add_rate(parser: argparse.ArgumentParser, option: str = "--live-rate") -> None:
    parser.add_argument(option, type=positive_float, default=DEFAULT_RATE, metavar="HZ",
                        dest="live_rate",
                        help="samples per second of wall time served per topic "
                        f"(default {DEFAULT_RATE:g})")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--live [PORT]`` and ``--live-rate HZ`` of ``hydro run``."""
    parser.add_argument("--live", type=port_number, nargs="?", const=DEFAULT_PORT, default=None,
                        metavar="PORT",
                        help="serve the rig's topics to Foxglove while it runs, on "
                        f"ws://{DEFAULT_HOST}:PORT (default {DEFAULT_PORT}; docs/foxglove)")
    add_rate(parser)


__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "add_arguments", "add_rate", "port_number"]
