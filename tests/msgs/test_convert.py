"""Tests of hydro_msgs_py.convert: exact stamps, bit-exact round trips, strict readers."""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState

from hydro_msgs_py import convert
from hydro_msgs_py.convert import MessageError

TE_NS = 100_000  # Te = 1e-4 s, the paper's sample period


def bits(value: float) -> int:
    """The IEEE-754 bit pattern of a double: equal bits, not just equal values."""
    return int.from_bytes(struct.pack("<d", value), "little")


def random_doubles(count: int, seed: int) -> list[float]:
    """Finite doubles drawn uniformly over bit patterns (all exponents, subnormals, -0.0)."""
    rng = np.random.default_rng(seed)
    values = rng.integers(0, 2**64, size=4 * count, dtype=np.uint64).view(np.float64)
    finite = [float(v) for v in values if math.isfinite(v)][:count]
    return [*finite, -0.0, 0.0, 5e-324, -1.7976931348623157e308, 0.1, 1 / 3]


def over_the_wire(msg: Any) -> Any:
    """Serialize with rclpy (CDR) and deserialize again, as a subscription receives it."""
    return deserialize_message(serialize_message(msg), type(msg))


# --- time -------------------------------------------------------------------------------


def test_period_ns_rounds_once() -> None:
    assert convert.period_ns(1e-4) == 100_000
    assert convert.period_ns(0.001) == 1_000_000
    assert convert.period_ns(1 / 3) == 333_333_333


@pytest.mark.parametrize("te", [0.0, -1e-4, 1e-10, math.nan, math.inf])
def test_period_ns_rejects_non_periods(te: float) -> None:
    with pytest.raises(ValueError, match="Te"):
        convert.period_ns(te)


@pytest.mark.parametrize("k", [0, 1, 7, 10_000, 123_456_789, 21_474_836_470_000])
def test_stamp_of_is_k_times_integer_period(k: int) -> None:
    # t_k = k * round(Te*1e9) ns in integer arithmetic: the exact reference.
    sec, nanosec = divmod(k * 100_000, 1_000_000_000)
    assert convert.stamp_of(k, 1e-4) == (sec, nanosec)


def test_stamps_do_not_drift_where_float_time_does() -> None:
    # Float time is off by whole nanoseconds: accumulated (t += Te) after ~5e5 steps, and
    # truncated (int(k*Te*1e9)) already at k = 1291. Integer stamps are exact for every k.
    t, k, drifted = 0.0, 0, False
    for k in range(1, 600_001):
        t += 1e-4
        drifted = drifted or round(t * 1e9) != k * TE_NS
    assert drifted, "float accumulation should drift (else this test proves nothing)"
    assert int(1291 * 1e-4 * 1e9) != 1291 * TE_NS
    for sample in (1291, k):
        sec, nanosec = convert.stamp_of(sample, 1e-4)
        assert sec * 1_000_000_000 + nanosec == sample * TE_NS


def test_sample_index_inverts_stamps_for_large_k() -> None:
    rng = np.random.default_rng(1)
    for k in [0, 1, *rng.integers(0, 21_474_836_470_000, size=200).tolist()]:
        assert convert.sample_index(convert.clock_msg(k, TE_NS).clock, TE_NS) == k


def test_stamp_outside_int32_seconds_is_refused() -> None:
    last = (2**31 - 1) * 1_000_000_000 // TE_NS + 9_999
    assert convert.stamp_of(last, 1e-4)[0] == 2**31 - 1
    with pytest.raises(ValueError, match="int32"):
        convert.stamp_of(last + 1, 1e-4)
    with pytest.raises(ValueError, match="k must be >= 0"):
        convert.stamp_of(-1, 1e-4)


@pytest.mark.parametrize(
    ("sec", "nanosec", "match"),
    [(0, 50_000, "not a multiple"), (1, 999_999_999, "not a multiple"), (-1, 0, "valid")],
)
def test_sample_index_rejects_stamps_that_are_not_sample_times(
    sec: int, nanosec: int, match: str
) -> None:
    with pytest.raises(MessageError, match=match):
        convert.sample_index(Time(sec=sec, nanosec=nanosec), TE_NS)


# --- round trips ------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_position_round_trip_is_bit_exact(seed: int) -> None:
    values = random_doubles(60, seed)
    for k, (x3, x2) in enumerate(zip(values, reversed(values), strict=True)):
        got_k, got_x3, got_x2 = convert.read_position(
            over_the_wire(convert.position_msg(k, TE_NS, x3, x2)), TE_NS
        )
        assert got_x2 is not None
        assert (got_k, bits(got_x3), bits(got_x2)) == (k, bits(x3), bits(x2))


def test_position_without_velocity_reads_none() -> None:
    msg = over_the_wire(convert.position_msg(3, TE_NS, 0.25))
    assert list(msg.velocity) == []
    assert convert.read_position(msg, TE_NS) == (3, 0.25, None)


@pytest.mark.parametrize("seed", [3, 4])
def test_pressure_round_trip_is_bit_exact(seed: int) -> None:
    for k, x1 in enumerate(random_doubles(60, seed)):
        got_k, got_x1 = convert.read_pressure(
            over_the_wire(convert.pressure_msg(k, TE_NS, x1)), TE_NS
        )
        assert (got_k, bits(got_x1)) == (k, bits(x1))


@pytest.mark.parametrize("seed", [5, 6])
def test_estimate_round_trip_is_bit_exact(seed: int) -> None:
    values = random_doubles(90, seed)
    for k in range(len(values) // 3):
        zhat = np.array(values[3 * k : 3 * k + 3])
        got_k, got = convert.read_estimate(
            over_the_wire(convert.estimate_msg(k, TE_NS, zhat)), TE_NS
        )
        assert got_k == k
        assert got.shape == (3,) and got.dtype == np.float64
        assert got.view(np.uint64).tolist() == zhat.view(np.uint64).tolist()


def test_estimate_layout_follows_the_interface_table() -> None:
    msg = convert.estimate_msg(2, TE_NS, [1.5e6, -0.02, 0.1])  # [z1 Pa, z2 m/s, z3 m]
    assert list(msg.name) == ["rod", "pressure_difference"]
    assert list(msg.position) == [0.1, 1.5e6]
    assert list(msg.velocity) == [-0.02, 0.0]
    assert list(msg.effort) == []


@pytest.mark.parametrize("seed", [7, 8])
def test_command_round_trip_is_bit_exact(seed: int) -> None:
    for k, u in enumerate(random_doubles(60, seed)):
        got_k, got_u = convert.read_command(over_the_wire(convert.command_msg(k, TE_NS, u)), TE_NS)
        assert (got_k, bits(got_u)) == (k, bits(u))


def test_truth_carries_force_s_times_x1() -> None:
    x, S = np.array([2.345678e6, -0.0123, 0.0456]), 1.1309733552923255e-3
    k, x3, x2, force = convert.read_truth(over_the_wire(convert.truth_msg(9, TE_NS, x, S)), TE_NS)
    assert (k, bits(x3), bits(x2)) == (9, bits(0.0456), bits(-0.0123))
    assert bits(force) == bits(S * 2.345678e6)  # docs/interfaces.md: effort [S*x1, N]


def test_clock_is_the_sample_time() -> None:
    msg = over_the_wire(convert.clock_msg(12_345, TE_NS))
    assert isinstance(msg, Clock)
    assert (msg.clock.sec, msg.clock.nanosec) == (1, 234_500_000)


def test_headers_carry_stamp_and_frame() -> None:
    for msg in [
        convert.position_msg(5, TE_NS, 0.0),
        convert.pressure_msg(5, TE_NS, 0.0),
        convert.truth_msg(5, TE_NS, [0.0, 0.0, 0.0], 1.0),
        convert.estimate_msg(5, TE_NS, [0.0, 0.0, 0.0]),
        convert.command_msg(5, TE_NS, 0.0),
    ]:
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 500_000)
        assert msg.header.frame_id


# --- readers refuse what breaks the contract --------------------------------------------


def _position() -> JointState:
    return convert.position_msg(1, TE_NS, 0.1, 0.2)


def _estimate() -> JointState:
    return convert.estimate_msg(1, TE_NS, [1.0, 2.0, 3.0])


def _command() -> JointState:
    return convert.command_msg(1, TE_NS, 0.5)


def _truth() -> JointState:
    return convert.truth_msg(1, TE_NS, [1.0, 2.0, 3.0], 2.0)


def _set(field: str, value: Any) -> Callable[[Any], None]:
    def mutate(msg: Any) -> None:
        setattr(msg, field, value)

    return mutate


def _misaligned(msg: Any) -> None:
    msg.header.stamp.nanosec += 1


READERS = {
    "position": (_position, convert.read_position),
    "estimate": (_estimate, convert.read_estimate),
    "command": (_command, convert.read_command),
    "truth": (_truth, convert.read_truth),
}

BAD = [
    ("position", _set("name", ["piston"]), "joint names"),
    ("position", _set("position", [0.1, 0.2]), "position has 2 values"),
    ("position", _set("position", [math.nan]), "not finite"),
    ("position", _set("velocity", [math.inf]), "not finite"),
    ("position", _set("effort", [1.0]), "effort has 1 values"),
    ("position", _misaligned, "not a multiple"),
    ("estimate", _set("name", ["rod"]), "joint names"),
    ("estimate", _set("name", ["pressure_difference", "rod"]), "joint names"),
    ("estimate", _set("velocity", [1.0]), "velocity has 1 values"),
    ("estimate", _set("position", [-math.inf, 1.0]), "not finite"),
    ("command", _set("name", ["rod"]), "joint names"),
    ("command", _set("effort", []), "effort has 0 values"),
    ("command", _set("effort", [math.nan]), "not finite"),
    ("command", _set("position", [1.0]), "position has 1 values"),
    ("truth", _set("effort", []), "effort has 0 values"),
    ("truth", _misaligned, "not a multiple"),
]


@pytest.mark.parametrize(("kind", "mutate", "match"), BAD)
def test_readers_raise_message_error_with_one_clear_line(
    kind: str, mutate: Callable[[Any], None], match: str
) -> None:
    build, read = READERS[kind]
    msg = build()
    read(msg, TE_NS)  # the unmutated message is fine
    mutate(msg)
    with pytest.raises(MessageError, match=match) as info:
        read(msg, TE_NS)
    assert isinstance(info.value, ValueError)
    assert "\n" not in str(info.value) and str(info.value).startswith(kind)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_pressure_reader_refuses_non_finite(value: float) -> None:
    msg = FluidPressure()
    msg.header.stamp = Time(sec=0, nanosec=TE_NS)
    msg.fluid_pressure = value
    with pytest.raises(MessageError, match="pressure message: fluid_pressure"):
        convert.read_pressure(msg, TE_NS)


def test_reader_with_other_period_refuses_the_stamp() -> None:
    msg = convert.command_msg(3, TE_NS, 0.5)
    with pytest.raises(MessageError, match="not a multiple of Te = 200000 ns"):
        convert.read_command(msg, 2 * TE_NS)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_command_whose_only_fault_is_a_non_finite_current_reads_as_nan(value: float) -> None:
    msg = over_the_wire(convert.command_msg(3, TE_NS, value, sender="/rig/hydro_controller_b"))
    k, u = convert.read_command_or_nonfinite(msg, TE_NS)
    assert k == 3 and math.isnan(u)
    assert convert.read_command_or_nonfinite(convert.command_msg(3, TE_NS, -0.25), TE_NS) == (
        3, -0.25)


@pytest.mark.parametrize("mutate", [_set("name", ["rod"]), _set("position", [1.0]),
                                    _set("effort", [math.nan, 0.5]), _misaligned])
def test_command_with_another_fault_raises_the_readers_error(
    mutate: Callable[[Any], None]
) -> None:
    for u in (0.5, math.nan):  # a non-finite current does not excuse another fault
        msg = convert.command_msg(1, TE_NS, u)
        mutate(msg)
        with pytest.raises(MessageError) as expected:
            convert.read_command(msg, TE_NS)
        with pytest.raises(MessageError) as got:
            convert.read_command_or_nonfinite(msg, TE_NS)
        assert str(got.value) == str(expected.value)
