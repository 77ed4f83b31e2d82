"""Hand-rolled CDR (XCDR1, little endian) for the control path's JointState messages.

A :class:`Layout` precomputes the constant bytes of one message layout and packs or reads only
the stamp and the doubles; anything else falls back to rclpy and hydro_msgs_py.convert
(docs/design.md, "Control path on raw subscriptions").
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Sequence
from typing import Any

from hydro_msgs_py.convert import (
    COMMAND_NAMES,
    ESTIMATE_NAMES,
    INT32_MAX,
    NS_PER_S,
    POSITION_NAMES,
    TRUTH_NAMES,
)
from hydro_msgs_py.topics import CYLINDER_FRAME, DEFAULT_CONTROLLER

_HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation, options 0


class Layout:
    """The CDR layout of a JointState with fixed frame_id, names and array lengths.

    Everything but the stamp and the doubles is constant for a layout, so its bytes are computed
    once. Padding is zero, so the bytes are deterministic; the values are the same float64 bits
    as rclpy's serialization gives.

    Args:
        frame_id: header.frame_id.
        names: the joint names.
        lengths: the lengths of position, velocity and effort.
    """

    def __init__(self, frame_id: str, names: Sequence[str], lengths: tuple[int, int, int]
                 ) -> None:
        self.frame_id, self.names, self.lengths = frame_id, tuple(names), lengths
        buf = bytearray(_HEADER)
        buf += b"\x00" * 8  # stamp: sec int32, nanosec uint32 at offset 4
        fixed: list[tuple[int, int]] = [(0, 4)]  # constant, non-padding byte ranges
        doubles: list[int] = []  # offsets of the doubles, in order

        def align(n: int) -> None:
            buf.extend(b"\x00" * ((-(len(buf) - 4)) % n))

        def u32(value: int) -> None:
            align(4)
            start = len(buf)
            buf.extend(struct.pack("<I", value))
            fixed.append((start, len(buf)))

        def string(text: str) -> None:
            raw = text.encode() + b"\x00"
            u32(len(raw))
            start = len(buf)
            buf.extend(raw)
            fixed.append((start, len(buf)))

        string(frame_id)
        u32(len(self.names))
        for name in self.names:
            string(name)
        for n in lengths:
            u32(n)
            if n:
                align(8)
                for _ in range(n):
                    doubles.append(len(buf))
                    buf.extend(b"\x00" * 8)
        self.size = len(buf)
        self.template = bytes(buf)
        # merge contiguous constant ranges (after the stamp) into few slice comparisons
        merged: list[list[int]] = []
        for a, b in sorted(fixed):
            if merged and merged[-1][1] == a:
                merged[-1][1] = b
            else:
                merged.append([a, b])
        self.checks = tuple((a, b, self.template[a:b]) for a, b in merged)
        # one struct for encode (constant chunks as 's') and one for decode (skipped as 'x')
        enc: list[str] = ["<"]
        dec: list[str] = ["<"]
        plan: list[bytes | None] = []
        pos = 0
        points = [(4, "iI", 8)] + [(o, "d", 8) for o in doubles]
        for offset, code, width in points:
            if offset > pos:
                enc.append(f"{offset - pos}s")
                dec.append(f"{offset - pos}x")
                plan.append(self.template[pos:offset])
            enc.append(code)
            dec.append(code)
            plan += [None] * len(code)
            pos = offset + width
        if self.size > pos:
            enc.append(f"{self.size - pos}s")
            dec.append(f"{self.size - pos}x")
            plan.append(self.template[pos:self.size])
        self._enc = struct.Struct("".join(enc))
        self._dec = struct.Struct("".join(dec))
        self._plan = plan
        slots = [i for i, item in enumerate(plan) if item is None]
        self._stamp_slots = (slots[0], slots[1])
        self._double_slots = tuple(slots[2:])
        self.count = len(doubles)

    def encode(self, k: int, te_ns: int, values: Sequence[float]) -> bytes:
        """The CDR bytes of the message stamped t_k, for ``Publisher.publish(bytes)``.

        Args:
            k: the sample index, >= 0.
            te_ns: the sample period [ns].
            values: the doubles: position, then velocity, then effort.

        Returns:
            The serialized message, encapsulation header included.

        Raises:
            ValueError: k < 0, t_k past stamp.sec's int32, or the wrong number of values.
        """
        if k < 0:
            raise ValueError(f"sample index k must be >= 0; got {k}")
        sec, nanosec = divmod(k * te_ns, NS_PER_S)
        if sec > INT32_MAX:
            raise ValueError(f"sample {k} at Te = {te_ns} ns is past the int32 range of "
                             "stamp.sec")
        if len(values) != self.count:
            raise ValueError(f"{self.count} values expected, got {len(values)}")
        args: list[Any] = list(self._plan)
        i, j = self._stamp_slots
        args[i], args[j] = sec, nanosec
        for slot, v in zip(self._double_slots, values, strict=True):
            args[slot] = float(v)
        return self._enc.pack(*args)

    def decode(self, data: bytes, te_ns: int) -> tuple[int, tuple[float, ...]] | None:
        """Read CDR bytes of exactly this layout.

        Args:
            data: the bytes of a ``raw=True`` subscription.
            te_ns: the sample period [ns].

        Returns:
            (k, values), or None for bytes of another layout, a stamp that is not a sample time or a
            non-finite value: the caller then falls back to ``deserialize_message`` and the
            contract's reader (hydro_msgs_py.convert), which judges and counts the message.
        """
        if len(data) < self.size:
            return None
        for a, b, expected in self.checks:
            if data[a:b] != expected:
                return None
        sec, nanosec, *values = self._dec.unpack_from(data)
        if sec < 0 or nanosec >= NS_PER_S:
            return None
        k, rest = divmod(sec * NS_PER_S + nanosec, te_ns)
        if rest:
            return None
        for v in values:
            if not math.isfinite(v):
                return None
        return k, tuple(values)



# --- the graph's messages (the layouts convert's builders produce) --------------------------

POSITION = Layout(CYLINDER_FRAME, POSITION_NAMES, (1, 0, 0))
POSITION_VELOCITY = Layout(CYLINDER_FRAME, POSITION_NAMES, (1, 1, 0))
TRUTH = Layout(CYLINDER_FRAME, TRUTH_NAMES, (1, 1, 1))
ESTIMATE = Layout(CYLINDER_FRAME, ESTIMATE_NAMES, (2, 2, 0))
_CLOCK = struct.Struct("<4siI")
_U32 = struct.Struct("<I")


def position_cdr(k: int, te_ns: int, x3: float, x2: float | None = None) -> bytes:
    """convert.position_msg as CDR bytes.

    Args:
        k: the sample index.
        te_ns: the sample period [ns].
        x3: the rod position [m].
        x2: the rod velocity [m/s], or None for none.

    Returns:
        The serialized message.

    Raises:
        ValueError: as :meth:`Layout.encode`.
    """
    if x2 is None:
        return POSITION.encode(k, te_ns, (x3,))
    return POSITION_VELOCITY.encode(k, te_ns, (x3, x2))


def truth_cdr(k: int, te_ns: int, x1: float, x2: float, x3: float, S: float) -> bytes:
    """convert.truth_msg as CDR bytes: position x3, velocity x2, effort S*x1.

    Args:
        k: the sample index.
        te_ns: the sample period [ns].
        x1: the pressure difference [Pa].
        x2: the rod velocity [m/s].
        x3: the rod position [m].
        S: the piston area [m^2].

    Returns:
        The serialized message.

    Raises:
        ValueError: as :meth:`Layout.encode`.
    """
    return TRUTH.encode(k, te_ns, (x3, x2, S * x1))


def estimate_cdr(k: int, te_ns: int, z1: float, z2: float, z3: float) -> bytes:
    """convert.estimate_msg as CDR bytes: position [z3, z1], velocity [z2, 0.0].

    Args:
        k: the sample index.
        te_ns: the sample period [ns].
        z1: the estimated pressure difference [Pa].
        z2: the estimated rod velocity [m/s].
        z3: the estimated rod position [m].

    Returns:
        The serialized message.

    Raises:
        ValueError: as :meth:`Layout.encode`.
    """
    return ESTIMATE.encode(k, te_ns, (z3, z1, z2, 0.0))


MAX_SENDER_BYTES = 256  # longer frame_ids are not a node name: left to the contract's reader


@functools.lru_cache(maxsize=64)
def command_layout(sender: str) -> Layout:
    """The command's layout for one sender (cached).

    Args:
        sender: header.frame_id, the controller's fully qualified node name.

    Returns:
        The layout.
    """
    return Layout(sender, COMMAND_NAMES, (0, 0, 1))


def command_cdr(k: int, te_ns: int, u: float, sender: str = DEFAULT_CONTROLLER) -> bytes:
    """convert.command_msg as CDR bytes.

    Args:
        k: the sample index it answers.
        te_ns: the sample period [ns].
        u: the valve current [A].
        sender: the controller's fully qualified node name.

    Returns:
        The serialized message.

    Raises:
        ValueError: as :meth:`Layout.encode`.
    """
    return command_layout(sender).encode(k, te_ns, (u,))


def frame_id(data: bytes) -> str | None:
    """header.frame_id of the little-endian CDR bytes of a message that starts with a Header.

    Args:
        data: the bytes.

    Returns:
        The frame id, or None if the bytes are not that or the text is longer than
        MAX_SENDER_BYTES.
    """
    if len(data) < 16 or data[:4] != _HEADER:
        return None
    (n,) = _U32.unpack_from(data, 12)
    if not 0 < n <= MAX_SENDER_BYTES or len(data) < 16 + n or data[15 + n] != 0:
        return None
    try:
        return data[16:15 + n].decode()
    except UnicodeDecodeError:
        return None


def clock_cdr(sec: int, nanosec: int) -> bytes:
    """rosgraph_msgs/Clock as CDR bytes.

    Args:
        sec: the stamp's seconds.
        nanosec: the stamp's nanoseconds.

    Returns:
        The serialized message.
    """
    return _CLOCK.pack(_HEADER, sec, nanosec)


# The readers below keep their last few answers: in one process the same bytes reach several
# readers (a command: the plant, the observer and the recorder; a position: the observer and
# the controller), and a cached answer is cheaper than a read. Pure functions of immutable
# bytes: the cache changes no answer.
READ_CACHE = 8


@functools.lru_cache(maxsize=READ_CACHE)
def read_position(data: bytes, te_ns: int) -> tuple[int, float, float | None] | None:
    """convert.read_position of CDR bytes of our layouts.

    Args:
        data: the bytes.
        te_ns: the sample period [ns].

    Returns:
        (k, x3, x2 or None), or None: use the contract's reader.
    """
    got = POSITION.decode(data, te_ns)
    if got is not None:
        return got[0], got[1][0], None
    got = POSITION_VELOCITY.decode(data, te_ns)
    if got is not None:
        return got[0], got[1][0], got[1][1]
    return None


@functools.lru_cache(maxsize=READ_CACHE)
def read_command(data: bytes, te_ns: int) -> tuple[str, int, float] | None:
    """convert.read_command of CDR bytes of our layout, with the sender.

    Args:
        data: the bytes.
        te_ns: the sample period [ns].

    Returns:
        (sender, k, u), or None: use the contract's reader.
    """
    sender = frame_id(data)
    if sender is None:
        return None
    got = command_layout(sender).decode(data, te_ns)
    return None if got is None else (sender, got[0], got[1][0])


@functools.lru_cache(maxsize=READ_CACHE)
def read_estimate(data: bytes, te_ns: int) -> tuple[int, tuple[float, float, float]] | None:
    """convert.read_estimate of CDR bytes of our layout.

    velocity[1] may be any finite value, as the reader accepts.

    Args:
        data: the bytes.
        te_ns: the sample period [ns].

    Returns:
        (k, (z1, z2, z3)), or None: use the contract's reader.
    """
    got = ESTIMATE.decode(data, te_ns)
    if got is None:
        return None
    z3, z1, z2, _ = got[1]
    return got[0], (z1, z2, z3)


def stamp(k: int, te_ns: int) -> tuple[int, int]:
    """The stamp of sample k, checked as convert's builders check it.

    Args:
        k: the sample index, >= 0.
        te_ns: the sample period [ns].

    Returns:
        (sec, nanosec) of t_k = k*te_ns.

    Raises:
        ValueError: k < 0, or t_k past stamp.sec's int32.
    """
    if k < 0:
        raise ValueError(f"sample index k must be >= 0; got {k}")
    sec, nanosec = divmod(k * te_ns, NS_PER_S)
    if sec > INT32_MAX:
        raise ValueError(f"sample {k} at Te = {te_ns} ns is past the int32 range of stamp.sec")
    return sec, nanosec


# Any JointState, whatever its layout (the recorder's fallback for what the layouts above
# do not decode): a cursor over the CDR, still without building a message.

_STAMP = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")


class _Cdr:
    """A cursor over CDR (XCDR1) data: alignment counts from the end of the 4-byte header."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.little = bool(data[1])
        self.pos = 4

    def _align(self, n: int) -> None:
        self.pos += (-(self.pos - 4)) % n

    def u32(self) -> int:
        self._align(4)
        (value,) = struct.unpack_from("<I" if self.little else ">I", self.data, self.pos)
        self.pos += 4
        return int(value)

    def string(self) -> str:
        n = self.u32()
        text = self.data[self.pos:self.pos + n - 1].decode()
        self.pos += n
        return text

    def doubles(self) -> tuple[float, ...]:
        n = self.u32()
        if not n:
            return ()
        self._align(8)
        values = struct.unpack_from(("<" if self.little else ">") + "d" * n, self.data, self.pos)
        self.pos += 8 * n
        return tuple(values)


def joint_state_cdr(
    cdr: bytes,
) -> tuple[int, tuple[str, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """Read any CDR sensor_msgs/JointState without building a message.

    Args:
        cdr: the bytes.

    Returns:
        (stamp [ns], name, position, velocity, effort).

    Raises:
        struct.error: bytes too short for what they announce.
        UnicodeDecodeError: a frame id or name that is not UTF-8.
    """
    c = _Cdr(cdr)
    stamp = stamp_ns(cdr)
    c.pos = 12
    c.string()  # frame_id
    names = tuple(c.string() for _ in range(c.u32()))
    return stamp, names, c.doubles(), c.doubles(), c.doubles()


def stamp_ns(cdr: bytes) -> int:
    """The first builtin_interfaces/Time of a CDR message (header.stamp, Clock.clock).

    Every recorded type starts with one; bytes 0-3 are the CDR encapsulation header (byte 1:
    1 = little endian, 0 = big endian).

    Args:
        cdr: the bytes.

    Returns:
        The time [ns].
    """
    sec, nanosec = (_STAMP if cdr[1] else _STAMP_BE).unpack_from(cdr, 4)
    return int(sec) * NS_PER_S + int(nanosec)
