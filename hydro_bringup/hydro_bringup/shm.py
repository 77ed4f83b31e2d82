"""Fast DDS shared-memory files in /dev/shm: which exist, which a live process maps, and the
removal of those a killed process left behind (Fast DDS removes its files on a clean exit only).
"""

from __future__ import annotations

import os
from pathlib import Path

SHM_DIR = Path("/dev/shm")
# Fast DDS 2.x shared-memory transport: segments fastrtps_<id>, ports fastrtps_port<n>, each
# with a lock file <name>_el and, for ports, a semaphore sem.<name>_mutex.  Data sharing:
# fast_datasharing*.
SHM_PREFIXES = ("fastrtps_", "sem.fastrtps_", "fast_datasharing")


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


def remove_orphans(before: set[str]) -> list[str]:
    """Remove the Fast DDS files created since `before` whose segment no live process maps
    (left by a process that was killed); return their names. Files of live processes and
    files that existed before are never touched."""
    mapped = {shm_base(n) for names in mapped_shm_by_pid().values() for n in names}
    removed = []
    for name in sorted(shm_entries() - before):
        if shm_base(name) not in mapped:
            try:
                (SHM_DIR / name).unlink()
                removed.append(name)
            except OSError:
                pass
    return removed
