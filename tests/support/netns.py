"""Two hosts on this machine: two network namespaces joined by a veth pair, each with its own
loopback, nothing else; the processes started in them, stopped before the namespaces go.
Needs root (``ip netns``); :func:`unavailable` says why not. docs/deployment.md.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

ROOT = Path(__file__).resolve().parents[2]
PROFILE_TEMPLATE = ROOT / "config" / "fastdds_two_hosts.xml"
PREFIX = "hydro-host"  # the namespaces' names: hydro-host<a|b>-<pid>
SUBNET = "10.213.77"  # the link's /30: .1 (host a) and .2 (host b), inside the namespaces
CARRIER_S = 5.0  # longest wait for the link's carrier
STOP_S = 10.0  # grace of a process after SIGINT (then SIGTERM, then SIGKILL)


class NetnsError(RuntimeError):
    """An ``ip`` command failed: its command line and what it said."""


def _ip(*args: str, ns: str | None = None) -> str:
    cmd = ["ip", *(["-n", ns] if ns else []), *args]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise NetnsError(f"{' '.join(cmd)}: {exc}") from exc
    if done.returncode != 0:
        raise NetnsError(f"{' '.join(cmd)}: {(done.stderr or done.stdout).strip()}")
    return done.stdout


def unavailable() -> str | None:
    """Why two namespaces cannot be made here (None: they can): tried with a probe namespace,
    made and removed at once."""
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add)"
    probe = f"{PREFIX}probe-{os.getpid()}"
    try:
        _ip("netns", "add", probe)
    except NetnsError as exc:
        return f"cannot make a network namespace: {exc}"
    try:
        _ip("link", "set", "lo", "up", ns=probe)
    except NetnsError as exc:
        return f"cannot bring up a namespace's loopback: {exc}"
    finally:
        try:
            _ip("netns", "del", probe)
        except NetnsError:
            pass
    return None


@dataclass(frozen=True)
class Host:
    """One end of the link: its namespace, its veth device and its address."""

    ns: str
    device: str
    address: str

    def command(self, argv: Sequence[str]) -> list[str]:
        """``argv`` run in this host's namespace."""
        return ["ip", "netns", "exec", self.ns, *argv]

    def interfaces(self) -> list[str]:
        """The names of the network interfaces in the namespace."""
        links = json.loads(_ip("-j", "link", "show", ns=self.ns))
        return sorted(str(link["ifname"]) for link in links)

    def routes(self) -> list[str]:
        """The namespace's IPv4 routes, one line each."""
        return [line for line in _ip("-4", "route", "show", ns=self.ns).splitlines() if line]

    def operstate(self) -> str:
        """The veth device's operational state ('UP', 'DOWN', ...)."""
        link = json.loads(_ip("-j", "link", "show", "dev", self.device, ns=self.ns))[0]
        return str(link.get("operstate", ""))

    def counters(self) -> dict[str, int]:
        """The veth device's byte and packet counters (rx_bytes, tx_bytes, rx_packets, ...)."""
        link = json.loads(_ip("-j", "-s", "link", "show", "dev", self.device, ns=self.ns))[0]
        stats = link["stats64"]
        return {f"{way}_{key}": int(stats[way][key]) for way in ("rx", "tx")
                for key in ("bytes", "packets")}


class TwoHosts:
    """Hosts ``a`` and ``b``: namespaces joined by a veth pair (``a.address``/30 and
    ``b.address``/30), loopback up in each, no other interface and no default route. Made on
    ``__enter__`` (NetnsError, everything made so far removed again), removed on ``__exit__``
    after the processes :meth:`spawn` started are stopped: always, failure or not."""

    def __init__(self, tag: str = "") -> None:
        suffix = f"{tag}{os.getpid()}"
        self.a = Host(f"{PREFIX}a-{suffix}", f"hva{suffix}"[:15], f"{SUBNET}.1")
        self.b = Host(f"{PREFIX}b-{suffix}", f"hvb{suffix}"[:15], f"{SUBNET}.2")
        self.procs: list[subprocess.Popen[bytes]] = []

    def __enter__(self) -> TwoHosts:
        try:
            self._make()
        except BaseException:
            self.remove()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.stop()
        finally:
            self.remove()

    def _make(self) -> None:
        for host in (self.a, self.b):
            if host.ns in _ip("netns", "list"):  # left by a run of this pid killed earlier
                _ip("netns", "del", host.ns)
            _ip("netns", "add", host.ns)
        _ip("link", "add", self.a.device, "netns", self.a.ns, "type", "veth", "peer", "name",
            self.b.device, "netns", self.b.ns)
        for host in (self.a, self.b):
            _ip("link", "set", "lo", "up", ns=host.ns)
            _ip("addr", "add", f"{host.address}/30", "dev", host.device, ns=host.ns)
            _ip("link", "set", host.device, "up", ns=host.ns)
        self.wait_carrier()

    def wait_carrier(self, timeout: float = CARRIER_S) -> None:
        """Wait until both ends of the link have their carrier (the kernel sets it a moment
        after the second end comes up; a participant started before would find its address
        on an interface that is down and bind nothing). NetnsError after ``timeout``."""
        deadline = time.monotonic() + timeout
        while not all(host.operstate() == "UP" for host in (self.a, self.b)):
            if time.monotonic() > deadline:
                raise NetnsError(f"the veth pair has no carrier after {timeout:g} s")
            time.sleep(0.02)

    def remove(self) -> None:
        """Remove both namespaces (the veth pair goes with them); quiet where one is gone."""
        for host in (self.a, self.b):
            try:
                _ip("netns", "del", host.ns)
            except NetnsError:
                pass

    def peer(self, host: Host) -> Host:
        """The host at the other end of the link."""
        return self.b if host == self.a else self.a

    def link(self, up: bool) -> None:
        """Plug (``up``) or pull the cable: host a's end of the veth pair up or down (host b's
        end loses its carrier with it)."""
        _ip("link", "set", self.a.device, "up" if up else "down", ns=self.a.ns)

    def spawn(self, host: Host, argv: Sequence[str], env: Mapping[str, str],
              log: Path) -> subprocess.Popen[bytes]:
        """Start ``argv`` in ``host``'s namespace, its output to ``log``; stopped by
        :meth:`stop` (and so on ``__exit__``)."""
        with log.open("ab") as sink:
            child = subprocess.Popen(host.command(argv), env=dict(env), stdin=subprocess.DEVNULL,
                                     stdout=sink, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        self.procs.append(child)
        return child

    def stop(self) -> None:
        """SIGINT to each process still running, then SIGTERM, then SIGKILL."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [p for p in self.procs if p.poll() is None]
            if not alive:
                return
            for child in alive:
                try:
                    child.send_signal(sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + STOP_S
            for child in alive:
                try:
                    child.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass


def fastdds_profile(host: Host, peer: Host, out: Path,
                    template: Path = PROFILE_TEMPLATE) -> Path:
    """The two-host Fast DDS profile for ``host`` (its address and its peer's filled into
    ``template``), written to ``out``."""
    text = template.read_text()
    for name, value in (("HOST_ADDRESS", host.address), ("PEER_ADDRESS", peer.address)):
        if f"@{name}@" not in text:
            raise ValueError(f"{template}: no @{name}@ to fill in")
        text = text.replace(f"@{name}@", value)
    out.write_text(text)
    return out


@contextmanager
def pulled_cable(hosts: TwoHosts) -> Iterator[None]:
    """The cable pulled for the block's duration, plugged back in whatever happens."""
    hosts.link(False)
    try:
        yield
    finally:
        hosts.link(True)


def read_log(log: Path | IO[Any]) -> str:
    """A process's log so far ('' when there is none yet)."""
    try:
        return log.read_text(errors="replace") if isinstance(log, Path) else log.read()
    except OSError:
        return ""


__all__ = ["Host", "NetnsError", "TwoHosts", "fastdds_profile", "pulled_cable", "read_log",
           "unavailable"]
