"""A Foxglove WebSocket protocol client for the live view's tests, in a thread of its own:
advertise -> subscribe -> message data (the protocol's order), every message kept."""

from __future__ import annotations

import asyncio
import json
import struct
import threading
import time
from typing import Any

import websockets

SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk's server accepts
MESSAGE_DATA = 0x01  # the binary opcode of a message on a subscription


class FoxgloveClient:
    """Connects to ws://127.0.0.1:``port`` and subscribes to ``topics`` once advertised;
    :attr:`messages` gets (topic, log time ns, payload) of each message data frame."""

    def __init__(self, port: int, topics: list[str]) -> None:
        self.url, self.topics = f"ws://127.0.0.1:{port}", list(topics)
        self.advertised: dict[str, dict[str, Any]] = {}
        self.messages: list[tuple[str, int, bytes]] = []
        self.server_info: dict[str, Any] = {}
        self.subscribed = threading.Event()
        self.error: BaseException | None = None
        self._task: asyncio.Task[None] | None = None
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        self._task = self._loop.create_task(self._main())
        try:
            self._loop.run_until_complete(self._task)
        except asyncio.CancelledError:
            pass  # close()
        except BaseException as exc:  # noqa: BLE001 - the test reads it
            self.error = exc
            self.subscribed.set()

    async def _main(self) -> None:
        by_id: dict[int, str] = {}
        async with websockets.connect(self.url, subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
                                      close_timeout=1.0) as ws:
            async for frame in ws:
                if isinstance(frame, str):
                    op = json.loads(frame)
                    if op["op"] == "serverInfo":
                        self.server_info = op
                    elif op["op"] == "advertise":
                        for channel in op["channels"]:
                            self.advertised[channel["topic"]] = channel
                        await self._subscribe(ws, by_id)
                elif frame[0] == MESSAGE_DATA:
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    self.messages.append((by_id[sub], log_time, bytes(frame[13:])))

    async def _subscribe(self, ws: Any, by_id: dict[int, str]) -> None:
        wanted = [t for t in self.topics if t in self.advertised and t not in by_id.values()]
        subs = []
        for topic in wanted:
            sub = len(by_id) + 1
            by_id[sub] = topic
            subs.append({"id": sub, "channelId": self.advertised[topic]["id"]})
        if subs:
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        if set(self.topics) <= set(by_id.values()):
            self.subscribed.set()

    def of(self, topic: str) -> list[tuple[int, bytes]]:
        """(log time, payload) of the messages received on ``topic``."""
        return [(t, data) for name, t, data in list(self.messages) if name == topic]

    def wait_for(self, condition: Any, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    def close(self) -> None:
        task = self._task
        if task is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(task.cancel)
        self._thread.join(10.0)
