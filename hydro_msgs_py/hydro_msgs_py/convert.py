"""Pure conversions between core values and the graph's messages, stamped with sample time.

Builders stamp sample k at t_k = k*Te_ns in integer nanoseconds; readers check what they receive
and raise :class:`MessageError` with one line (docs/interfaces.md, "Topics").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Final

import numpy as np
from builtin_interfaces.msg import Time
from numpy.typing import ArrayLike, NDArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Header

from hydro_msgs_py.topics import (
    CYLINDER_FRAME,
    DEFAULT_CONTROLLER,
    PRESSURE_JOINT,
    ROD_JOINT,
    VALVE_JOINT,
)

NS_PER_S: Final = 1_000_000_000
INT32_MAX: Final = 2**31 - 1

POSITION_NAMES: Final = (ROD_JOINT,)
TRUTH_NAMES: Final = (ROD_JOINT,)
ESTIMATE_NAMES: Final = (ROD_JOINT, PRESSURE_JOINT)
COMMAND_NAMES: Final = (VALVE_JOINT,)


class MessageError(ValueError):
    """A received message does not follow the interface contract.

    The message is one line saying what is wrong: the joint names, an array's length, a
    non-finite value, or a stamp that is not a sample time. A node counts and reports these and
    never crashes on them. Readers only read attributes, so they accept the messages rclpy
    delivers and those that the mcap_ros2 and rosbags decoders return.
    """


def period_ns(Te: float) -> int:
    """The sample period as an integer number of nanoseconds, round(Te*1e9).

    Every stamp is the exact integer product k*Te_ns, so stamps never drift and a stamp gives
    back its k exactly. Builders take Te_ns; only :func:`stamp_of` takes Te in seconds.

    Args:
        Te: the sample period [s].

    Returns:
        Te_ns, at least 1.

    Raises:
        ValueError: Te is not finite or rounds to less than one nanosecond.
    """
    if not math.isfinite(Te) or round(Te * 1e9) < 1:
        raise ValueError(f"sample period Te must be a finite number >= 1 ns; got {Te!r} s")
    return round(Te * 1e9)


def _time(k: int, Te_ns: int) -> Time:
    if k < 0:
        raise ValueError(f"sample index k must be >= 0; got {k}")
    sec, nanosec = divmod(k * Te_ns, NS_PER_S)
    if sec > INT32_MAX:
        raise ValueError(f"sample {k} at Te = {Te_ns} ns is past the int32 range of stamp.sec")
    return Time(sec=sec, nanosec=nanosec)


def stamp_of(k: int, Te: float) -> tuple[int, int]:
    """The stamp of sample k, computed as k*round(Te*1e9) in integer nanoseconds.

    Args:
        k: the sample index, >= 0.
        Te: the sample period [s].

    Returns:
        (sec, nanosec) of t_k.

    Raises:
        ValueError: Te is invalid (:func:`period_ns`), k < 0, or t_k is past stamp.sec's int32.
    """
    stamp = _time(k, period_ns(Te))
    return stamp.sec, stamp.nanosec


def sample_index(stamp: Any, Te_ns: int) -> int:
    """The sample index of a stamp that is t_k = k*Te_ns.

    Args:
        stamp: anything with ``sec`` and ``nanosec``.
        Te_ns: the sample period [ns].

    Returns:
        k.

    Raises:
        MessageError: the stamp is negative, its nanosec is outside [0, 1e9), or it is not a
            multiple of Te_ns (a node with another Te, or a stamp that is not a sample time).
    """
    sec, nanosec = int(stamp.sec), int(stamp.nanosec)
    if sec < 0 or not 0 <= nanosec < NS_PER_S:
        raise MessageError(f"stamp {sec} s + {nanosec} ns is not a valid non-negative sample time")
    k, rest = divmod(sec * NS_PER_S + nanosec, Te_ns)
    if rest:
        raise MessageError(
            f"stamp {sec} s + {nanosec} ns is not a multiple of Te = {Te_ns} ns (off by {rest} ns)"
        )
    return k


def _header(k: int, Te_ns: int, frame_id: str) -> Header:
    return Header(stamp=_time(k, Te_ns), frame_id=frame_id)


def _joint_state(
    k: int,
    Te_ns: int,
    names: Sequence[str],
    frame_id: str,
    position: Sequence[float] = (),
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
) -> JointState:
    return JointState(
        header=_header(k, Te_ns, frame_id),
        name=list(names),
        position=[float(v) for v in position],
        velocity=[float(v) for v in velocity],
        effort=[float(v) for v in effort],
    )


def _floats(kind: str, field: str, values: Any, lengths: tuple[int, ...]) -> list[float]:
    """Return ``values`` as floats after checking its length is one of ``lengths`` and finite."""
    try:
        out = [float(v) for v in values]
    except (TypeError, ValueError):
        raise MessageError(f"{kind} message: {field} is not a sequence of numbers") from None
    if len(out) not in lengths:
        expected = " or ".join(str(n) for n in lengths)
        raise MessageError(f"{kind} message: {field} has {len(out)} values, expected {expected}")
    for i, v in enumerate(out):
        if not math.isfinite(v):
            raise MessageError(f"{kind} message: {field}[{i}] is {v}, not finite")
    return out


def _stamped_index(kind: str, msg: Any, Te_ns: int) -> int:
    try:
        return sample_index(msg.header.stamp, Te_ns)
    except MessageError as exc:
        raise MessageError(f"{kind} message: {exc}") from None


def _read_joint_state(
    kind: str, msg: Any, Te_ns: int, names: tuple[str, ...], lengths: dict[str, tuple[int, ...]]
) -> tuple[int, dict[str, list[float]]]:
    got = tuple(str(n) for n in msg.name)
    if got != names:
        raise MessageError(f"{kind} message: joint names {list(got)}, expected {list(names)}")
    k = _stamped_index(kind, msg, Te_ns)
    return k, {f: _floats(kind, f, getattr(msg, f), n) for f, n in lengths.items()}


def position_msg(k: int, Te_ns: int, x3: float, x2: float | None = None) -> JointState:
    """The measurement y_k on the position topic.

    Args:
        k: the sample index.
        Te_ns: the sample period [ns].
        x3: the rod position [m].
        x2: the rod velocity [m/s], only for an ideal state sensor; None leaves velocity empty.

    Returns:
        A JointState named ['rod'] stamped t_k.
    """
    velocity = () if x2 is None else (x2,)
    return _joint_state(k, Te_ns, POSITION_NAMES, CYLINDER_FRAME, (x3,), velocity)


def read_position(msg: Any, Te_ns: int) -> tuple[int, float, float | None]:
    """Read a position message.

    Args:
        msg: the message (rclpy's, or a bag decoder's).
        Te_ns: the sample period [ns].

    Returns:
        (k, x3 [m], x2 [m/s] or None when the message has no velocity).

    Raises:
        MessageError: the message breaks the contract.
    """
    k, v = _read_joint_state(
        "position",
        msg,
        Te_ns,
        POSITION_NAMES,
        {"position": (1,), "velocity": (0, 1), "effort": (0,)},
    )
    return k, v["position"][0], v["velocity"][0] if v["velocity"] else None


def pressure_msg(k: int, Te_ns: int, x1: float) -> FluidPressure:
    """The measured pressure difference on its topic.

    Args:
        k: the sample index.
        Te_ns: the sample period [ns].
        x1: the pressure difference [Pa].

    Returns:
        A FluidPressure stamped t_k, variance 0 (unknown, by the message's convention).
    """
    return FluidPressure(
        header=_header(k, Te_ns, CYLINDER_FRAME), fluid_pressure=float(x1), variance=0.0
    )


def read_pressure(msg: Any, Te_ns: int) -> tuple[int, float]:
    """Read a pressure-difference message.

    Args:
        msg: the message.
        Te_ns: the sample period [ns].

    Returns:
        (k, x1 [Pa]).

    Raises:
        MessageError: the message breaks the contract.
    """
    k = _stamped_index("pressure", msg, Te_ns)
    return k, _floats("pressure", "fluid_pressure", (msg.fluid_pressure,), (1,))[0]


def truth_msg(k: int, Te_ns: int, x: ArrayLike, S: float) -> JointState:
    """The ground truth of sample k.

    Args:
        k: the sample index.
        Te_ns: the sample period [ns].
        x: the state [x1 Pa, x2 m/s, x3 m].
        S: the piston area [m^2], for effort = S*x1 [N].

    Returns:
        A JointState named ['rod']: position x3, velocity x2, effort S*x1.
    """
    x1, x2, x3 = (float(v) for v in np.asarray(x, dtype=np.float64).reshape(3))
    return _joint_state(k, Te_ns, TRUTH_NAMES, CYLINDER_FRAME, (x3,), (x2,), (S * x1,))


def read_truth(msg: Any, Te_ns: int) -> tuple[int, float, float, float]:
    """Read a truth message.

    Args:
        msg: the message.
        Te_ns: the sample period [ns].

    Returns:
        (k, x3 [m], x2 [m/s], S*x1 [N]).

    Raises:
        MessageError: the message breaks the contract.
    """
    k, v = _read_joint_state(
        "truth", msg, Te_ns, TRUTH_NAMES, {"position": (1,), "velocity": (1,), "effort": (1,)}
    )
    return k, v["position"][0], v["velocity"][0], v["effort"][0]


def estimate_msg(k: int, Te_ns: int, zhat: ArrayLike) -> JointState:
    """The observer's estimate of sample k.

    Args:
        k: the sample index.
        Te_ns: the sample period [ns].
        zhat: [z1 Pa, z2 m/s, z3 m].

    Returns:
        A JointState named ['rod', 'pressure_difference']: position [z3, z1], velocity [z2, 0.0].
    """
    z1, z2, z3 = (float(v) for v in np.asarray(zhat, dtype=np.float64).reshape(3))
    return _joint_state(k, Te_ns, ESTIMATE_NAMES, CYLINDER_FRAME, (z3, z1), (z2, 0.0))


def read_estimate(msg: Any, Te_ns: int) -> tuple[int, NDArray[np.float64]]:
    """Read an estimate message.

    Args:
        msg: the message.
        Te_ns: the sample period [ns].

    Returns:
        (k, [z1, z2, z3] as a float64 array of shape (3,)).

    Raises:
        MessageError: the message breaks the contract.
    """
    k, v = _read_joint_state(
        "estimate", msg, Te_ns, ESTIMATE_NAMES, {"position": (2,), "velocity": (2,), "effort": (0,)}
    )
    z3, z1 = v["position"]
    return k, np.array([z1, v["velocity"][0], z3], dtype=np.float64)


def command_msg(k: int, Te_ns: int, u: float, sender: str = DEFAULT_CONTROLLER) -> JointState:
    """The servo-valve command u_k.

    Args:
        k: the sample index it answers.
        Te_ns: the sample period [ns].
        u: the valve current [A], carried in effort.
        sender: the controller node's fully qualified name, put in header.frame_id (what the
            plant arbitrates by).

    Returns:
        A JointState named ['servo_valve'] stamped t_k.
    """
    return _joint_state(k, Te_ns, COMMAND_NAMES, sender, effort=(u,))


def read_command(msg: Any, Te_ns: int) -> tuple[int, float]:
    """Read a command message.

    Args:
        msg: the message.
        Te_ns: the sample period [ns].

    Returns:
        (k, u [A]).

    Raises:
        MessageError: the message breaks the contract (a non-finite current included).
    """
    k, v = _read_joint_state(
        "command", msg, Te_ns, COMMAND_NAMES, {"position": (0,), "velocity": (0,), "effort": (1,)}
    )
    return k, v["effort"][0]


def nonfinite_command_index(msg: Any, Te_ns: int) -> int | None:
    """The sample of a well-formed command whose only fault is a non-finite current.

    read_command rejects such a message like any other; the plant and the observer tell it apart
    to hold the last good command at that sample.

    Args:
        msg: the message.
        Te_ns: the sample period [ns].

    Returns:
        k, or None for any other message (a good one included).
    """
    try:
        if tuple(msg.name) != COMMAND_NAMES or len(msg.effort) != 1 or msg.position \
                or msg.velocity or math.isfinite(float(msg.effort[0])):
            return None
        return sample_index(msg.header.stamp, Te_ns)
    except (MessageError, TypeError, ValueError):
        return None


def read_command_or_nonfinite(msg: Any, Te_ns: int) -> tuple[int, float]:
    """Read a command message, letting a non-finite current through as nan.

    Args:
        msg: the message.
        Te_ns: the sample period [ns].

    Returns:
        (k, u [A]) as read_command gives them, or (k, nan) for a command whose only fault is a
        non-finite current (the plant and the observer hold the last good one at that sample).

    Raises:
        MessageError: any other fault.
    """
    try:
        return read_command(msg, Te_ns)
    except MessageError:
        k = nonfinite_command_index(msg, Te_ns)
        if k is None:
            raise
        return k, math.nan


def clock_msg(k: int, Te_ns: int) -> Clock:
    """The simulated time t_k for /clock.

    Args:
        k: the sample index.
        Te_ns: the sample period [ns].

    Returns:
        A Clock message.
    """
    return Clock(clock=_time(k, Te_ns))
