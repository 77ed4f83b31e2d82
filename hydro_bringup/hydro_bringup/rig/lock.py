"""One rig per ROS domain and namespace on this machine: the claim a runner holds while it runs
(:class:`RigLock`). Why a lock and not discovery: docs/interfaces.md, "Namespaced rigs".
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from pathlib import Path

LOCK_DIR_ENV = "HYDRO_RIG_LOCK_DIR"
DEFAULT_LOCK_DIR = Path("/tmp/hydro-rigs")
SUGGESTIONS = 9  # free namespaces /rig1 .. /rig9 looked for to suggest one


class RigCollision(RuntimeError):
    """A rig with the same node names runs on the same domain (one line, for `hydro run`)."""


def lock_dir() -> Path:
    return Path(os.environ.get(LOCK_DIR_ENV) or DEFAULT_LOCK_DIR)


def lock_path(domain: int, namespace: str) -> Path:
    """The claim file of (domain, namespace); '' is the root namespace ('/rig1' -> '.rig1')."""
    return lock_dir() / f"domain{domain}{namespace.replace('/', '.')}.lock"


class RigLock:
    """The claim of one runner: an exclusive flock on :func:`lock_path`, taken before it
    creates a node and released by the kernel when its holder dies; ``acquire`` raises
    RigCollision, one line saying how to run beside the holder."""

    def __init__(self, domain: int, namespace: str, nodes: list[str], config: str) -> None:
        self.domain, self.namespace, self.nodes, self.config = domain, namespace, nodes, config
        self.path = lock_path(domain, namespace)
        self._fd: int | None = None

    def acquire(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read(fd)
            os.close(fd)
            raise RigCollision(self._refusal(holder)) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps({"pid": os.getpid(), "config": self.config,
                                  "since": time.strftime("%H:%M:%S")}).encode(), 0)
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # drops the flock; the file stays (unlinking it would race)
            self._fd = None

    def _refusal(self, holder: dict[str, str]) -> str:
        names = ", ".join(f"{self.namespace}/{n}" for n in self.nodes)
        who = (f" (pid {holder.get('pid', '?')}, {holder.get('config', '?')}, since "
               f"{holder.get('since', '?')})") if holder else ""
        free = free_namespace(self.domain)
        return (f"another rig runs with these node names ({names}) on ROS domain {self.domain}"
                f"{who}; run this one beside it under its own namespace (--namespace {free}) "
                "or on another domain (ROS_DOMAIN_ID)")


def _read(fd: int) -> dict[str, str]:
    try:
        value = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
    except (OSError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def held(domain: int, namespace: str) -> bool:
    """Whether a runner holds the claim of (domain, namespace) now (from /proc/locks: a probe
    that took the lock, even for a moment, could make a runner starting then refuse)."""
    try:
        st = os.stat(lock_path(domain, namespace))
        locks = Path("/proc/locks").read_text()
    except OSError:
        return False
    inode = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    return any(f.split()[1:2] == ["FLOCK"] and inode in f.split() for f in locks.splitlines())


def free_namespace(domain: int) -> str:
    """A namespace '/rigN' that no runner of ``domain`` claims now."""
    for n in range(1, SUGGESTIONS + 1):
        if not held(domain, f"/rig{n}"):
            return f"/rig{n}"
    return f"/rig{os.getpid()}"


__all__ = ["RigCollision", "RigLock", "free_namespace", "held", "lock_path"]
