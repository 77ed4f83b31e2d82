"""The live view's server: a Foxglove WebSocket server (foxglove-sdk) with one channel per rig
topic (the CDR bytes as recorded, ros2msg schemas), fed without waiting (:meth:`offer`) and
served from a thread of its own; docs/foxglove/README.md.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Mapping

import foxglove
from foxglove import Channel, Schema

from hydro_bringup.live.decimate import DEFAULT_RATE, Decimator
from hydro_bringup.live.options import DEFAULT_HOST, DEFAULT_PORT
from hydro_msgs_py import convert
from hydro_msgs_py.bag import message_definition

QUEUE = 8192  # kept messages waiting for the server's thread; beyond it the oldest are dropped
DRAIN_S = 0.01  # the server's thread hands the waiting messages to the clients this often


class LiveError(Exception):
    """The live view cannot start (its port taken, a bad address): one line."""


class LiveServer:
    """The rig's topics ``topic_types`` (topic -> ROS type name, served under these names) on
    ws://``host``:``port`` (0: any free port, :attr:`port` says which), every sample of which
    :attr:`decimator` keeps about ``rate`` per second of wall time."""

    def __init__(self, topic_types: Mapping[str, str], te: float, *, port: int = DEFAULT_PORT,
                 host: str = DEFAULT_HOST, rate: float = DEFAULT_RATE,
                 name: str = "hydro-rig") -> None:
        self.decimator = Decimator(convert.period_ns(te), rate)
        self.context = foxglove.Context()
        self.channels = {
            topic: Channel(topic, message_encoding="cdr", context=self.context,
                           schema=Schema(name=type_name, encoding="ros2msg",
                                         data=message_definition(type_name).encode()))
            for topic, type_name in topic_types.items()}
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port,
                                                 context=self.context)
        except Exception as exc:  # noqa: BLE001 - the SDK's own error types: one line
            raise LiveError(f"the live view cannot listen on {host}:{port}: {exc}") from None
        self.host = host
        self.sent: dict[str, int] = dict.fromkeys(topic_types, 0)
        """Messages handed to the server per topic (it drops them where no client listens)."""
        self.dropped = 0  # kept messages the queue had no room for
        self._pending: deque[tuple[str, bytes, int]] = deque()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="hydro-live", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        """The port it listens on."""
        return int(self._server.port)

    @property
    def url(self) -> str:
        """What Foxglove opens: ws://host:port."""
        return f"ws://{self.host}:{self.port}"

    def offer(self, topic: str, data: bytes, stamp_ns: int) -> None:
        """A message of the rig (its CDR bytes and header stamp): queued if the decimator
        keeps its sample, else nothing. Never waits: the caller is the rig's recorder."""
        if self.decimator.keep(stamp_ns):
            self.send(topic, data, stamp_ns)

    def send(self, topic: str, data: bytes, stamp_ns: int) -> None:
        """Queue a message for the clients as it is (no decimation); never waits."""
        pending = self._pending
        if len(pending) >= QUEUE:
            pending.popleft()
            self.dropped += 1
        pending.append((topic, data, stamp_ns))

    def subscribed(self, topic: str) -> bool:
        """Whether a client subscribes to ``topic`` now."""
        channel = self.channels.get(topic)
        return channel is not None and channel.has_sinks()

    def _serve(self) -> None:
        while not self._stop.wait(DRAIN_S):
            self._drain()
        self._drain()

    def _drain(self) -> None:
        pending, channels, sent = self._pending, self.channels, self.sent
        while pending:
            topic, data, stamp_ns = pending.popleft()
            channel = channels.get(topic)
            if channel is not None:
                channel.log(data, log_time=max(stamp_ns, 0))
                sent[topic] += 1

    def close(self) -> None:
        """Serve what waits, then stop the server."""
        self._stop.set()
        self._thread.join()
        for channel in self.channels.values():
            channel.close()
        self._server.stop()


__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "LiveError", "LiveServer"]
