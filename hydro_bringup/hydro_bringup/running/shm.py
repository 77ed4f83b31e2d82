"""Fast DDS shared-memory files in /dev/shm: which exist, which a live process maps, whose owner
is dead (:func:`owner_state`), and the removal of those a killed process left behind (Fast DDS
removes its files on a clean exit only); docs/design.md, "Decisions" (14, 15).
"""

from __future__ import annotations

import fcntl
import os
import time
from pathlib import Path

SHM_DIR = Path("/dev/shm")
# Fast DDS 2.x shared-memory transport: segments fastrtps_<id>, ports fastrtps_port<n>, each
# with a lock file <name>_el and, for ports, a semaphore sem.<name>_mutex.  Data sharing:
# fast_datasharing*.
SHM_PREFIXES = ("fastrtps_", "sem.fastrtps_", "fast_datasharing")
YOUNG_S = 1.0  # a lock file younger than this may be between its creation and its flock


def shm_entries() -> set[str]:
    """Names of the Fast DDS files in /dev/shm now."""
    try:
        names = os.listdir(SHM_DIR)
    except FileNotFoundError:
        return set()
    return {name for name in names if name.startswith(SHM_PREFIXES)}


def shm_base(name: str) -> str:
    """The mapped segment a Fast DDS shm file belongs to: 'sem.X_mutex' and 'X_el' -> 'X'."""
    if name.startswith("sem."):
        name = name[len("sem.") :]
        name = name.removesuffix("_mutex")
    return name.removesuffix("_el")


def mapped_shm_by_pid() -> dict[int, set[str]]:
    """/dev/shm file names mapped by each live process (from /proc/<pid>/maps)."""
    mapped: dict[int, set[str]] = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            maps = (proc / "maps").read_text()
        except OSError:
            continue
        names = {line.rsplit("/dev/shm/", 1)[1] for line in maps.splitlines()
                 if "/dev/shm/" in line}
        if names:
            mapped[int(proc.name)] = names
    return mapped


def process_tree(root: int | None = None) -> set[int]:
    """``root`` (default: this process) and its live descendants."""
    root = os.getpid() if root is None else root
    parents: dict[int, int] = {}
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                parents[int(proc.name)] = int((proc / "stat").read_text().rsplit(")", 1)[1]
                                              .split()[1])
            except (OSError, ValueError, IndexError):
                continue
    tree, grew = {root}, True
    while grew:
        more = {pid for pid, parent in parents.items() if parent in tree} - tree
        tree |= more
        grew = bool(more)
    return tree


def owner_state(base: str) -> str:
    """'alive' (its ``_el`` lock is held), 'dead' (the lock file is there and free), 'young'
    (the lock file is too new to tell) or 'none' (no lock file).

    Fast DDS's shared-memory transport creates, per participant, segments ``fastrtps_<id>``
    and ports ``fastrtps_port<n>``; each has a lock file ``<name>_el`` that its owner holds
    with flock(LOCK_EX) while it lives (the kernel drops the lock when the owner dies, SIGKILL
    included), and each port a semaphore ``sem.<name>_mutex``. Another participant that talks
    to the owner maps the segment too, and keeps it mapped until it notices the death or its
    context is shut down: "mapped by a live process" is no proof that the owner lives; an
    unlocked ``_el`` is.
    """
    lock = SHM_DIR / f"{base}_el"
    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return "none"
    try:
        if time.time() - os.fstat(fd).st_mtime < YOUNG_S:
            return "young"
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return "alive"
        return "dead"  # closing the descriptor below releases the probe's lock at once
    finally:
        os.close(fd)


def orphans(before: set[str], *, anyone: bool = False) -> tuple[set[str], bool]:
    """(bases of the Fast DDS files created since ``before`` that a dead process left, whether
    some were too young to tell). A base is left behind when its owner's lock is free and no
    live process outside this process tree maps it (this process may still map a dead peer's
    segment: its context has not noticed the death yet), or when it has no lock file and no
    live process maps it at all. ``anyone``: files of any process (not only those created
    since ``before``, not only this tree's) that nobody maps: with a free lock, or without a
    lock file and older than YOUNG_S (the ports a node that exited cleanly leaves when its
    peers still mapped them, as when its runner was SIGKILLed)."""
    new = shm_entries() - before
    if not new:
        return set(), False
    by_pid = mapped_shm_by_pid()
    ours = set() if anyone else process_tree()
    mapped_by_others = {shm_base(n) for pid, names in by_pid.items() if pid not in ours
                        for n in names}
    mapped = {shm_base(n) for names in by_pid.values() for n in names}
    left, young = set(), False
    for base in sorted({shm_base(n) for n in new}):
        state = owner_state(base)
        if state == "young":
            young = True
        elif (state == "dead" and base not in mapped_by_others) or (
                state == "none" and base not in mapped and not (anyone and _young(base))):
            left.add(base)
    return left, young


def _young(base: str) -> bool:
    """A file without a lock file may be between its creation and its lock (or its mapping)."""
    try:
        return time.time() - (SHM_DIR / base).stat().st_mtime < YOUNG_S
    except OSError:
        return False


def remove_orphans(before: set[str], *, anyone: bool = False) -> list[str]:
    """Remove the Fast DDS files created since ``before`` that a dead process left (see
    :func:`orphans`; a lock file too young to tell is looked at again once it is old enough,
    but for ``anyone``); return their names. Files of live processes and files that existed
    before are never touched."""
    left, young = orphans(before, anyone=anyone)
    if young and not anyone:
        time.sleep(YOUNG_S)
        left = orphans(before)[0]
    removed = []
    for name in sorted(shm_entries() - before):
        if shm_base(name) in left:
            try:
                (SHM_DIR / name).unlink()
                removed.append(name)
            except OSError:
                pass
    return removed


def sweep() -> list[str]:
    """Remove what dead Fast DDS participants of any process left (mapped by nobody; a free
    lock, or no lock file): a runner killed with SIGKILL leaves its own files (and its nodes,
    stopped by its death, their ports), which only a later run can remove. Return their
    names."""
    return remove_orphans(set(), anyone=True)
