"""The bag's command-line options (``hydro run``, ``hydro record``), as ``ros2 bag record``
names them: chunk compression and split files (bags/README.md, "Compression", "Split bags")."""

from __future__ import annotations

import argparse
from typing import Any

from hydro_msgs_py.bag.layout import COMPRESSIONS, DEFAULT_COMPRESSION


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of bytes") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text} is negative")
    return value


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"{text} is not a duration")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add --compression, --max-bag-size and --max-bag-duration to ``parser``.

    Args:
        parser: The parser to add the options to (modified in place).
    """
    parser.add_argument("--compression", choices=COMPRESSIONS, default=DEFAULT_COMPRESSION,
                        help="the bag's MCAP chunk compression (default: %(default)s)")
    parser.add_argument("--max-bag-size", type=_non_negative_int, default=0, metavar="BYTES",
                        help="start the bag's next file once one holds this many bytes "
                             "(0: one file)")
    parser.add_argument("--max-bag-duration", type=_non_negative_float, default=0.0,
                        metavar="S", help="start the bag's next file once one spans this "
                                          "much log time (0: one file)")


def bag_options(args: argparse.Namespace) -> dict[str, Any]:
    """BagWriter's keyword arguments from parsed :func:`add_arguments` options.

    Args:
        args: The parsed namespace, holding ``compression``, ``max_bag_size`` and
            ``max_bag_duration``.

    Returns:
        ``compression``, ``max_bag_size`` and ``max_bag_duration`` keyword arguments.
    """
    return {"compression": args.compression, "max_bag_size": args.max_bag_size,
            "max_bag_duration": args.max_bag_duration}
