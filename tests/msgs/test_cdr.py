"""hydro_msgs_py.cdr: the hand-rolled CDR of the control path equals rclpy's (de)serialization."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from hydro_msgs_py import cdr, convert, topics

TE_NS = 20_000


def _values(msg: JointState) -> list[float]:
    return [*msg.position, *msg.velocity, *msg.effort]


@pytest.mark.parametrize("k", [0, 1, 12_345, 49_999, 10**9])
def test_encoded_messages_deserialize_to_the_builders_messages(k: int) -> None:
    rng = np.random.default_rng(k % 2**32)
    x1, x2, x3 = (float(v) for v in rng.normal(size=3))
    S = 0.0015
    pairs = [
        (cdr.position_cdr(k, TE_NS, x3), convert.position_msg(k, TE_NS, x3)),
        (cdr.position_cdr(k, TE_NS, x3, x2), convert.position_msg(k, TE_NS, x3, x2)),
        (cdr.truth_cdr(k, TE_NS, x1, x2, x3, S), convert.truth_msg(k, TE_NS, [x1, x2, x3], S)),
        (cdr.estimate_cdr(k, TE_NS, x1, x2, x3), convert.estimate_msg(k, TE_NS, [x1, x2, x3])),
        (cdr.command_cdr(k, TE_NS, x1), convert.command_msg(k, TE_NS, x1)),
    ]
    for data, expected in pairs:
        got = deserialize_message(data, JointState)
        assert got == expected
        assert np.array_equal(np.array(_values(got)).view(np.uint64),
                              np.array(_values(expected)).view(np.uint64))


@pytest.mark.parametrize("k", [0, 7, 49_999])
def test_readers_agree_with_the_contract_on_rclpy_bytes(k: int) -> None:
    y, u, z = 0.123456789, -0.0123, np.array([1.5e5, -0.02, 0.11])
    pos = serialize_message(convert.position_msg(k, TE_NS, y))
    posv = serialize_message(convert.position_msg(k, TE_NS, y, 0.5))
    cmd = serialize_message(convert.command_msg(k, TE_NS, u))
    est = serialize_message(convert.estimate_msg(k, TE_NS, z))
    assert cdr.read_position(pos, TE_NS) == (k, y, None)
    assert cdr.read_position(posv, TE_NS) == (k, y, 0.5)
    assert cdr.read_command(cmd, TE_NS) == (topics.DEFAULT_CONTROLLER, *convert.read_command(
        deserialize_message(cmd, JointState), TE_NS))
    other = serialize_message(convert.command_msg(k, TE_NS, u, "/rig/hydro_controller_b"))
    assert cdr.read_command(other, TE_NS) == ("/rig/hydro_controller_b", k, u)
    ours = deserialize_message(cdr.command_cdr(k, TE_NS, u, "/rig/hydro_controller_b"), JointState)
    assert ours.header.frame_id == "/rig/hydro_controller_b"
    assert convert.read_command(ours, TE_NS) == (k, u)
    k_est, zhat = cdr.read_estimate(est, TE_NS)  # type: ignore[misc]
    k_ref, zref = convert.read_estimate(deserialize_message(est, JointState), TE_NS)
    assert k_est == k_ref and np.array_equal(np.array(zhat), zref)


def test_anything_unusual_is_left_to_the_contract_s_reader() -> None:
    bad = [
        convert.command_msg(3, TE_NS, math.nan),  # non-finite: the plant's hold rule
        convert.command_msg(3, TE_NS + 1, 0.1),  # not a sample time at TE_NS
        convert.position_msg(3, TE_NS, 0.1),  # another layout
        JointState(name=["servo_valve"], effort=[0.1], header=Header(frame_id="x" * 300)),
        JointState(name=["servo_valve", "x"], effort=[0.1, 0.2]),
    ]
    for msg in bad:
        assert cdr.read_command(serialize_message(msg), TE_NS) is None
    assert cdr.read_position(serialize_message(convert.command_msg(3, TE_NS, 0.1)), TE_NS) is None
    assert cdr.read_estimate(serialize_message(convert.position_msg(3, TE_NS, 0.1)),
                             TE_NS) is None
    assert cdr.read_command(b"\x00\x01", TE_NS) is None


def test_encode_checks_the_stamp_as_the_builders_do() -> None:
    with pytest.raises(ValueError):
        cdr.command_cdr(-1, TE_NS, 0.0)
    with pytest.raises(ValueError):
        cdr.command_cdr(2**31 * 10**9 // TE_NS + 10**6, TE_NS, 0.0)
    with pytest.raises(ValueError):
        cdr.stamp(-1, TE_NS)
