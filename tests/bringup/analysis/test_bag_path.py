"""One way through a bag: load_bag opens each storage file once, and its call path goes down
and back (bagdata -> run_config -> bagdata among the analysis modules) instead of bouncing
between small modules; every module it enters is left for good once control is back above it."""

from __future__ import annotations

import builtins
import inspect
import io
import sys
from itertools import groupby
from pathlib import Path
from typing import Any

import pytest

from hydro_bringup.analysis import bagdata

ROOT = Path(__file__).resolve().parents[3]
REFERENCE = sorted((ROOT / "bags" / "reference").iterdir())
GENERATOR = inspect.CO_GENERATOR | inspect.CO_ITERABLE_COROUTINE


def _module(frame: Any) -> str:
    return str(frame.f_globals.get("__name__", ""))


def _traced_load(directory: Path) -> tuple[list[str], list[str]]:
    """One load_bag call: the analysis and bag modules it enters, in order (repeats in a row
    counted once; a generator resumed is no new entry), and its callbacks: each call from a
    hydro module into a module that is already below it on the stack (M -> X -> M)."""
    visits: list[str] = []
    callbacks: list[str] = []
    generators: list[Any] = []  # kept alive: their ids stay theirs

    def profile(frame: Any, event: str, _: Any) -> None:
        if event != "call":
            return
        module = _module(frame)
        if not module.startswith(("hydro_bringup.analysis", "hydro_msgs_py.bag")):
            return
        if frame.f_code.co_flags & GENERATOR:
            if any(f is frame for f in generators):
                return
            generators.append(frame)
        caller = frame.f_back
        if caller is not None and _module(caller).startswith("hydro_") \
                and _module(caller) != module:
            below = caller.f_back
            while below is not None:
                if _module(below) == module:
                    callbacks.append(f"{_module(caller)} -> {module}.{frame.f_code.co_name}")
                    break
                below = below.f_back
        if not visits or visits[-1] != module:
            visits.append(module)

    sys.setprofile(profile)
    try:
        bagdata.load_bag(directory)
    finally:
        sys.setprofile(None)
    return visits, callbacks


@pytest.mark.parametrize("directory", REFERENCE, ids=[d.name for d in REFERENCE])
def test_load_bag_goes_down_and_back_once(directory: Path) -> None:
    visits, callbacks = _traced_load(directory)
    analysis = [m.removeprefix("hydro_bringup.analysis.") for m, _ in groupby(
        m for m in visits if m.startswith("hydro_bringup.analysis"))]
    assert analysis == ["bagdata", "run_config", "bagdata"], " -> ".join(visits)
    assert callbacks == []
    # the bag's one pass: each bag module entered once from the reader
    bag_modules = [m for m in visits if m.startswith("hydro_msgs_py.bag")]
    assert [m for m in bag_modules if m != "hydro_msgs_py.bag.reader"] == [
        "hydro_msgs_py.bag.rosbag2_metadata", "hydro_msgs_py.bag.integrity",
        "hydro_msgs_py.bag.run_records"]


@pytest.mark.parametrize("directory", REFERENCE, ids=[d.name for d in REFERENCE])
def test_load_bag_opens_the_mcap_once(directory: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    opened: list[str] = []
    real_open, real_io_open = builtins.open, io.open

    def counting(real: Any) -> Any:
        def open_(file: Any, *args: Any, **kwargs: Any) -> Any:
            if str(file).endswith(".mcap"):
                opened.append(Path(file).name)
            return real(file, *args, **kwargs)
        return open_

    monkeypatch.setattr(builtins, "open", counting(real_open))
    monkeypatch.setattr(io, "open", counting(real_io_open))
    run = bagdata.load_bag(directory)
    assert opened == [f"{directory.name}_0.mcap"]
    assert run.samples > 0 and run.status == "OK"
