"""What every ``hydro`` subcommand shares: exit codes, the :class:`Subcommand` record, one-line
usage errors, argparse value types and output-directory checks.

Both the command (hydro_bringup.cli) and its subcommand modules import it; the subcommands never
import the command (docs/design.md, "The layers").
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
"""0 done (also after Ctrl-C / SIGTERM, with the bag closed and kept); 1 the run failed
(diverged, stalled, a node died) or is DEGRADED (samples missing from the bag); 2 bad usage,
configuration or parameter (one line on stderr)."""
NODE_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
"""rcl's rule for a node's name (and each token of a namespace)."""


@dataclass(frozen=True)
class Subcommand:
    """One ``hydro <name>`` subcommand: its name, its help line, a function that adds its
    arguments to its argparse parser and a function that runs it and returns the exit code."""

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


def describe(exc: BaseException) -> str:
    """An exception as one line: an OSError as 'file: reason', anything else as its text."""
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.filename}: {exc.strerror}" if exc.filename else exc.strerror
    return " ".join(str(exc).split())


def usage_error(message: str) -> int:
    """Print ``hydro: message`` (one line) on stderr; return the usage exit code."""
    print(f"hydro: {' '.join(str(message).split())}", file=sys.stderr)
    return EXIT_USAGE


def _number(text: str, kind: type, test: Callable[[Any], bool], allowed: str) -> Any:
    try:
        value = kind(text)
    except ValueError:
        value = None
    if value is None or not math.isfinite(value) or not test(value):
        raise argparse.ArgumentTypeError(f"expected {allowed}; got {text!r}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    return float(_number(text, float, lambda v: v > 0, "a finite number > 0"))


def finite_float(text: str) -> float:
    """argparse type: a finite number."""
    return float(_number(text, float, lambda v: True, "a finite number"))


def nonnegative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    return float(_number(text, float, lambda v: v >= 0, "a finite number >= 0"))


def percent(text: str) -> float:
    """argparse type: a percentage, a finite number in [0, 100]."""
    return float(_number(text, float, lambda v: 0 <= v <= 100, "a percentage in [0, 100]"))


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return int(_number(text, int, lambda v: v >= 1, "an integer >= 1"))


def node_name(text: str) -> str:
    """argparse type: a ROS node name, optionally qualified ('hydro_controller_b', '/rig1/b')."""
    tokens = text.strip("/").split("/")
    if not text.strip("/") or not all(NODE_TOKEN.fullmatch(t) for t in tokens):
        raise argparse.ArgumentTypeError(
            f"{text!r} is no node name (letters, digits and '_', not starting with a digit)")
    return text


def base_node_name(text: str) -> str:
    """argparse type: a node's own name, without a namespace ('hydro_controller_b')."""
    if "/" in text.strip("/"):
        raise argparse.ArgumentTypeError(f"{text!r}: a node name without a namespace "
                                         "(--namespace puts the whole rig in one)")
    return node_name(text)


class OneLineParser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line: ``hydro run: error: ...``."""

    def error(self, message: str) -> Any:  # argparse's is typed NoReturn
        self.exit(EXIT_USAGE, f"{self.prog}: error: {' '.join(message.split())} "
                              f"(see {self.prog} --help)\n")


def default_bag(config: Path) -> Path:
    """bags/<config stem>-<local time>: where a run is recorded by default."""
    return Path("bags") / f"{config.stem}-{time.strftime('%Y%m%d-%H%M%S')}"


def check_new_directory(path: Path, option: str = "--out") -> None:
    """Refuse (ValueError, one line) an output directory that cannot be created or would hide
    what is there: an existing file or non-empty directory, or a place nothing can be created
    (tried with a temporary directory in the nearest existing parent, removed at once)."""
    if path.is_dir():
        if any(path.iterdir()):
            raise ValueError(f"{option} {path}: the directory is not empty (give a new or "
                             "empty one; nothing is overwritten)")
        return
    if path.exists() or path.is_symlink():
        raise ValueError(f"{option} {path}: exists and is not a directory")
    parent = path.absolute().parent
    while not parent.exists() and not parent.is_symlink():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{option} {path}: {parent} is not a directory")
    try:
        Path(tempfile.mkdtemp(prefix=".hydro-probe-", dir=parent)).rmdir()
    except OSError as exc:
        raise ValueError(f"{option} {path}: cannot create a directory in {parent}: "
                         f"{exc.strerror or exc}") from None
