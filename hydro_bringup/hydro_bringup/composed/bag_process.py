"""The composed rig's bag in a process of its own (realtime): the loop never waits for it.

A spawned child owns the BagWriter and the BlockRecorder; the loop sends it each block's arrays
down a Unix socket and the other records as pickles; an error in the child comes back from
:meth:`BagProcess.close` as a BagError. docs/design.md, "The composed rig".
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import socket
from collections.abc import Mapping
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hydro_bringup.closed_loop.blocks import Block
from hydro_msgs_py.bag import BagError, BagWriter

if TYPE_CHECKING:
    from hydro_bringup.composed.bag_blocks import EventLog

SEND_BUFFER_BYTES = 64 << 20
"""The socket's send buffer: what the child may lag behind before the loop waits."""
SO_SNDBUFFORCE = 32  # Linux: SO_SNDBUF beyond net.core.wmem_max (CAP_NET_ADMIN)
CLOSE_TIMEOUT_S = 120.0
SEND_SAMPLES = 256  # samples per write to the socket (~5 ticks at Te = 20 us)
START_TIMEOUT_S = 60.0
_BLOCK, _CALL = b"B", b"C"
_COLUMNS = 3 + 3 + 1 + 1 + 4 + 1  # x, z_hat, u, u_applied, measured, log time (as bits)


def _rows(block: Block, log_ns: np.ndarray) -> np.ndarray:
    rows = np.empty((block.n, _COLUMNS))
    rows[:, 0:3], rows[:, 3:6] = block.x, block.z_hat
    rows[:, 6], rows[:, 7], rows[:, 8:12] = block.u, block.u_applied, block.measured
    rows[:, 12] = log_ns.astype(np.int64).view(np.float64)
    return rows


def _pack(k0: int, rows: list[np.ndarray]) -> bytes:
    return b"".join([_BLOCK, np.int64(k0).tobytes(), *(r.tobytes() for r in rows)])


def _unpack(data: bytes) -> tuple[Block, np.ndarray]:
    k0 = int(np.frombuffer(data, np.int64, 1, 1)[0])
    rows = np.frombuffer(data, np.float64, offset=9).reshape(-1, _COLUMNS)
    block = Block(k0, rows[:, 0:3], rows[:, 3:6], rows[:, 6], rows[:, 7], rows[:, 8:12])
    return block, rows[:, 12].copy().view(np.int64)


def serve(conn: Connection, directory: str, recorder_args: dict[str, Any],
          flush_interval_s: float, bag_options: dict[str, Any] | None = None) -> None:
    """The child: a bag at ``directory`` fed from ``conn`` until a 'close' call or EOF
    (``bag_options``: BagWriter's compression and split limits; compressing is the child's)."""
    from hydro_bringup.composed.bag_blocks import RECORDER_CALLS, BlockRecorder

    for sig in (signal.SIGINT, signal.SIGTERM):  # the loop's process says when to close
        signal.signal(sig, signal.SIG_IGN)
    writer: BagWriter | None = None
    try:
        writer = BagWriter(directory, flush_interval_s=flush_interval_s, **(bag_options or {}))
        recorder = BlockRecorder(writer, **recorder_args)
        conn.send(("ready", None))
        while True:
            try:
                data = conn.recv_bytes()
            except EOFError:  # the loop's process died: close what we have
                break
            if data[:1] == _BLOCK:
                recorder.record(*_unpack(data))
                continue
            name, args = pickle.loads(data[1:])
            if name == "close":
                break
            getattr(recorder if name in RECORDER_CALLS else writer, name)(*args)
        recorder.flush()
        counts = dict(recorder.counts)
        writer.close()
        writer = None
        _answer(conn, ("ok", counts))
    except Exception as error:  # the parent raises it as a BagError
        _answer(conn, ("error", str(error) if isinstance(error, BagError)
                       else f"{type(error).__name__}: {error}"))
    finally:
        if writer is not None:
            try:
                writer.close()
            except BagError:  # a failed bag is closed at its last complete chunk already
                pass
        conn.close()


def _answer(conn: Connection, reply: tuple[str, Any]) -> None:
    """Send the child's last word, unless the loop's process is gone (the bag is closed)."""
    try:
        conn.send(reply)
    except (BrokenPipeError, ConnectionResetError):
        pass


def enlarge_send_buffer(fd: int, size: int) -> int:
    """Give socket ``fd`` a send buffer of ``size`` bytes (without the privilege, as much as
    net.core.wmem_max allows); the size it has now."""
    sock = socket.socket(fileno=os.dup(fd))
    try:
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_SNDBUFFORCE, size)
        except PermissionError:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, size)
        return sock.getsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF)
    finally:
        sock.close()


class BagProcess:
    """A composed bag written by a child process (see the module docstring)."""

    def __init__(self, directory: Path, recorder_args: Mapping[str, Any],
                 flush_interval_s: float, events: EventLog | None = None,
                 bag_options: Mapping[str, Any] | None = None) -> None:
        """``events``: the messages no block holds, sent with the blocks and at the end;
        ``bag_options``: BagWriter's compression and split limits, used in the child."""
        self.events = events
        recorder_args = {**recorder_args, "events": events is not None}
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        enlarge_send_buffer(self._conn.fileno(), SEND_BUFFER_BYTES)
        self._process = context.Process(
            target=serve, args=(child, str(directory), dict(recorder_args), flush_interval_s,
                                dict(bag_options or {})),
            name="hydro-composed-bag", daemon=True)
        self._process.start()
        child.close()
        self.counts: dict[str, int] = {}
        self.failure: str | None = None  # the child's error once a send found it gone
        self._rows: list[np.ndarray] = []  # blocks not sent yet, from sample self._k0 on
        self._k0, self._waiting = 0, 0
        # the bag exists (or the reason it does not) before the loop's first tick
        if not self._conn.poll(START_TIMEOUT_S):
            self._process.kill()
            raise BagError(f"the composed bag: no bag process within {START_TIMEOUT_S:g} s")
        try:
            status, value = self._conn.recv()
        except EOFError:
            status, value = "error", "the bag process ended at its start"
        if status != "ready":
            self._conn.close()
            self._process.join(CLOSE_TIMEOUT_S)
            raise BagError(f"{value}")

    def record(self, block: Block, log_ns: np.ndarray | None) -> None:
        """Block ``block``, sent with the next ones once SEND_SAMPLES wait (a write to the socket
        wakes the child: ~0.1 ms of the loop's tick, paid once per few ticks)."""
        if log_ns is None:
            raise ValueError("the bag process takes each block's log times")
        if block.n == 0:
            return
        self._send_events()
        if not self._rows:
            self._k0 = block.k0
        self._rows.append(_rows(block, log_ns))
        self._waiting += block.n
        if self._waiting >= SEND_SAMPLES:
            self._send_rows()

    def _send_events(self) -> None:
        if self.events is not None:
            for topic, data, log_ns in self.events.take():
                self.call("write_event", topic, data, log_ns)

    def _send_rows(self) -> None:
        if self._rows:
            rows, self._rows, self._waiting = self._rows, [], 0
            self._send(_pack(self._k0, rows))

    def call(self, name: str, *args: Any) -> None:
        """BagWriter.<name>(*args) in the child (add_metadata, add_attachment), or the
        recorder's (bag_blocks.RECORDER_CALLS), after the blocks recorded before it."""
        self._send_rows()
        self._send(_CALL + pickle.dumps((name, args)))

    def _send(self, data: bytes) -> None:
        try:
            self._conn.send_bytes(data)
        except (BrokenPipeError, ConnectionResetError):
            self._fail("the bag process ended early")

    def _fail(self, why: str) -> None:
        try:
            if self._conn.poll(1.0):
                status, value = self._conn.recv()
                if status == "error":
                    why = str(value)
        except (EOFError, OSError):
            pass
        self.failure = f"the composed bag: {why}"
        raise BagError(self.failure)

    def close(self) -> None:
        """Have the child close the bag; its counts in :attr:`counts`. BagError if it failed
        or did not answer within CLOSE_TIMEOUT_S."""
        if self._conn.closed:
            return
        if self.failure is not None:  # the child said why and ended: the bag is closed
            self._conn.close()
            self._process.join(CLOSE_TIMEOUT_S)
            return
        try:
            try:
                self._send_events()
                self._send_rows()
                self._conn.send_bytes(_CALL + pickle.dumps(("close", ())))
            except (BrokenPipeError, ConnectionResetError, BagError):
                pass  # it ended: its reply, if any, says why
            if not self._conn.poll(CLOSE_TIMEOUT_S):
                raise BagError("the composed bag: the bag process did not close the bag "
                               f"within {CLOSE_TIMEOUT_S:g} s")
            status, value = self._conn.recv()
            if status != "ok":
                raise BagError(f"the composed bag: {value}")
            self.counts = value
        except EOFError:
            raise BagError("the composed bag: the bag process ended without closing it") \
                from None
        finally:
            self._conn.close()
            self._process.join(CLOSE_TIMEOUT_S)
