"""Messages fuzzed onto every rig topic of a live graph (hypothesis).

Values (NaN, inf, 1e300, beyond the stroke or P_s), sizes (array lengths, joint names),
stamps (any sec/nanosec, samples past the run), senders (frame_id) and announcements are
published by a bare node onto a graph that stays up across examples (tests/support/fuzz_graph).
For every message: no node crashes or stops, nothing non-finite or beyond the rated current
reaches the plant's integrator, the state stays physical, and each bad message shows up in
exactly the counter the contract says (the expectation is computed from the contract's own
readers and the limits, then compared with the nodes' counters). scripts/fuzz_messages_soak.py
runs the same for longer.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from typing import Any

import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Header

from hydro_msgs_py import convert, topics
from hydro_msgs_py.arbitration import ADMITTED, FOREIGN
from hydro_msgs_py.convert import MessageError, nonfinite_command_index
from hydro_plant.limits import RATED_CURRENT, MeasurementRanges
from hydro_plant.stamp_window import FUTURE

from support.fuzz_graph import DRIVER, STANDBY, TE_NS, FuzzGraph, fuzz_graph

SOAK = os.environ.get("HYDRO_FUZZ_SOAK") is not None  # scripts/fuzz_messages_soak.py: new seeds
FUZZ = settings(max_examples=40, deadline=None, derandomize=not SOAK, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

# --- strategies ----------------------------------------------------------------------------

SPECIAL = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e6, 0.30000001, -0.31, 3.0000001e7,
           -5e7, 0.0, -0.0, 5e-324, 0.002, 0.2]
floats = st.one_of(st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True))
small_floats = st.one_of(st.sampled_from([0.0, 0.001, -0.002, 0.2, -0.1]),
                         st.floats(-0.3, 0.3))
text = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
               max_size=30)
senders = st.one_of(st.sampled_from([DRIVER, *(f"/{n}" for n in STANDBY), "/hydro_plant",
                                     "/fuzzer", "", "/nobody", "/" + "x" * 300]), text)


def arrays(values: Any = floats) -> Any:
    return st.lists(values, max_size=4)


def stamps(graph_k: int) -> Any:
    """Sample times near the plant's sample, past the run, or any valid sec/nanosec."""
    near = st.integers(-2, 2).map(lambda o: max(graph_k + o, 0))  # same draws, any k
    ks = st.one_of(near, st.integers(0, 2**40),
                   st.sampled_from([49999, 50000, 10**9]))
    on_grid = ks.map(lambda k: divmod(k * TE_NS, 10**9)).filter(lambda s: s[0] < 2**31)
    anywhere = st.tuples(st.integers(-(2**31), 2**31 - 1), st.integers(0, 2**32 - 1))
    return st.one_of(on_grid, on_grid, anywhere).map(lambda s: Time(sec=s[0], nanosec=s[1]))


def joint_states(data: Any, graph_k: int, names: list[str], values: Any = floats) -> JointState:
    """Mostly the right layout with fuzzed values; sometimes any names and sizes."""
    name = data.draw(st.one_of(st.just(names), st.just(names), st.lists(text, max_size=3)))
    return JointState(
        header=Header(stamp=data.draw(stamps(graph_k)), frame_id=data.draw(senders)),
        name=name,
        position=data.draw(st.one_of(arrays(values), st.just([]))),
        velocity=data.draw(st.one_of(arrays(values), st.just([]))),
        effort=data.draw(st.one_of(arrays(values), st.just([]))))


# --- the graph -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def graph(ros_test_env: Any) -> Iterator[FuzzGraph]:
    with fuzz_graph(ros_test_env.domain_id) as g:
        g.integrated = []  # type: ignore[attr-defined]
        step = g.plant._step  # noqa: SLF001 - the one place the plant integrates

        def recording(u: float) -> bool:
            g.integrated.append(u)  # type: ignore[attr-defined]
            return bool(step(u))

        g.plant._step = recording  # type: ignore[method-assign]  # noqa: SLF001
        yield g


def _sound(graph: FuzzGraph) -> None:
    """What must hold after any message."""
    plant = graph.plant
    assert not plant.finished.done() and plant.exit_code == 0, plant.diagnostics.message
    assert plant.plant.physical(plant.x), plant.x
    for u in graph.integrated:  # type: ignore[attr-defined]
        applied, _ = plant.plant.saturate(u)
        assert math.isfinite(u) and abs(applied) <= RATED_CURRENT
    assert not graph.observer.failed
    for arbitration in (plant.arbitration, graph.observer.arbitration):
        assert arbitration.arbiter.active() == (DRIVER,) and arbitration.conflict == ()


def _deltas(before: dict[str, dict[str, int]], after: dict[str, dict[str, int]], node: str,
            keys: tuple[str, ...]) -> dict[str, int]:
    return {k: after[node].get(k, 0) - before[node].get(k, 0) for k in keys
            if after[node].get(k, 0) != before[node].get(k, 0)}


def _check_expected(graph: FuzzGraph, topic: str, msg: Any,
                    expected: dict[str, dict[str, int]], keys: tuple[str, ...]) -> None:
    before = graph.counts()
    graph.publish(topic, msg, {n: c.get("bad_messages", 0) for n, c in expected.items()})
    after = graph.counts()
    for node, counts in expected.items():
        counts = {**counts, "bad_messages": counts.get("bad_messages", 0) + 1}  # the sentinel
        assert _deltas(before, after, node, keys) == {k: v for k, v in counts.items() if v}, (
            node, msg)
    _sound(graph)


RANGES = MeasurementRanges(stroke=0.3, pressure=300e5)  # fig7's model (the paper's)
MEASUREMENT_KEYS = ("bad_messages", "out_of_range")


def _past(k: int, graph: FuzzGraph) -> bool:
    return k >= graph.plant.samples


@FUZZ
@given(data=st.data())
def test_fuzzed_positions(graph: FuzzGraph, data: Any) -> None:
    msg = joint_states(data, graph.plant.k, ["rod"])
    try:
        k, x3, x2 = convert.read_position(msg, TE_NS)
    except MessageError:
        expected = {n: {"bad_messages": 1} for n in ("observer", *STANDBY)}
    else:
        wrong = _past(k, graph) or RANGES.position_error(x3) is not None
        verdict = {"out_of_range": 1} if wrong else {}
        expected = {"observer": verdict, STANDBY[0]: verdict,
                    STANDBY[1]: verdict or ({"bad_messages": 1} if x2 is None else {})}
    _check_expected(graph, topics.POSITION, msg, expected, MEASUREMENT_KEYS)


@FUZZ
@given(data=st.data())
def test_fuzzed_estimates(graph: FuzzGraph, data: Any) -> None:
    msg = joint_states(data, graph.plant.k, ["rod", "pressure_difference"])
    try:
        k, _ = convert.read_estimate(msg, TE_NS)
    except MessageError:
        verdict = {"bad_messages": 1}
    else:
        verdict = {"out_of_range": 1} if _past(k, graph) else {}
    _check_expected(graph, topics.ESTIMATE, msg, {STANDBY[0]: verdict}, MEASUREMENT_KEYS)


@FUZZ
@given(data=st.data())
def test_fuzzed_pressures(graph: FuzzGraph, data: Any) -> None:
    msg = FluidPressure(header=Header(stamp=data.draw(stamps(graph.plant.k)),
                                      frame_id=data.draw(senders)),
                        fluid_pressure=data.draw(floats), variance=data.draw(floats))
    try:
        k, x1 = convert.read_pressure(msg, TE_NS)
    except MessageError:
        verdict = {"bad_messages": 1}
    else:
        wrong = _past(k, graph) or RANGES.pressure_error(x1) is not None
        verdict = {"out_of_range": 1} if wrong else {}
    _check_expected(graph, topics.PRESSURE_DIFFERENCE, msg, {STANDBY[1]: verdict},
                    MEASUREMENT_KEYS)


COMMAND_KEYS = ("bad_messages", "rejected_commands", "foreign_commands", "inactive_commands",
                "stale_commands", "over_rated_commands", "readmitted_commands",
                "repeated_commands", "future_commands")


def _check_command(graph: FuzzGraph, msg: JointState) -> None:
    """Publish a command; the plant's counters and sample as the contract says."""
    plant = graph.plant
    k_plant = plant.k
    arbiter = plant.arbitration.arbiter
    sender = msg.header.frame_id
    u: float | None
    try:
        k, u = convert.read_command(msg, TE_NS)
    except MessageError:
        bad_k = nonfinite_command_index(msg, TE_NS)
        k, u = (-1, None) if bad_k is None else (bad_k, None)
        if bad_k is None:
            expected_plant, expected_obs, advances = {"bad_messages": 1}, {"bad_messages": 1}, 0
    window = plant.intake.window
    if k >= 0 and window is not None and window.classify(k, k_plant) == FUTURE:
        # a sample the plant has not measured: refused before the arbitration (stamp window)
        expected_plant, expected_obs, advances = {"future_commands": 1}, {}, 0
    elif k >= 0:
        verdict = arbiter.admit(sender, k)
        if verdict != ADMITTED:
            name = "foreign_commands" if verdict == FOREIGN else "inactive_commands"
            expected_plant, expected_obs, advances = {name: 1}, {name: 1}, 0
        else:
            # a sample its sender already commanded: an impersonation (the plant follows no
            # command from then on)
            repeated = k in plant.guard._commanded.get(sender, ((), set()))[1]  # noqa: SLF001
            faulted = bool(plant.guard.impersonated) or repeated
            advances = int(k == k_plant)
            # behind the pending sample: told to the guard, counted stale, never delivered
            expected_plant = {"rejected_commands": int(u is None and bool(advances)),
                              "repeated_commands": int(repeated)}
            expected_obs = {"rejected_commands": int(u is None)}
            over = int(u is not None and abs(u) > RATED_CURRENT)
            expected_obs["over_rated_commands"] = over
            if advances:  # a rejected one: the plant integrates its held command
                held = plant.hold.u if u is None else u
                if faulted:
                    held = plant.safety.failsafe_current
                expected_plant["over_rated_commands"] = int(abs(held) > RATED_CURRENT)
            else:
                expected_plant["stale_commands"] = 1
    _check_expected(graph, topics.COMMAND, msg, {"plant": expected_plant}, COMMAND_KEYS)
    after = graph.counts()["observer"]
    for key, n in expected_obs.items():  # the observer's refusals and limits (its sample
        assert after[key] >= n  # may differ from the plant's)
    assert plant.k == k_plant + advances


@pytest.mark.parametrize("u", [1e6, -1e300, 2.0, math.nan, math.inf, 1e-3])
def test_absurd_currents_of_the_confirmed_controller_reach_the_valve_limited(
    graph: FuzzGraph, u: float
) -> None:
    """The confirmed controller's own sample, with currents beyond the rated one or not
    finite: counted as the contract says, integrated at 1 A at most (or the held command)."""
    k = graph.plant.k
    n = len(graph.integrated)  # type: ignore[attr-defined]
    _check_command(graph, convert.command_msg(k, TE_NS, u, DRIVER))
    assert graph.plant.k == k + 1
    integrated = graph.integrated[n:]  # type: ignore[attr-defined]
    assert len(integrated) == 1 and abs(graph.plant.plant.saturate(integrated[0])[0]) <= 1.0


@settings(FUZZ, max_examples=80)
@given(data=st.data())
def test_fuzzed_commands(graph: FuzzGraph, data: Any) -> None:
    plant = graph.plant
    k_plant = plant.k
    values = st.one_of(floats, small_floats)
    msg = joint_states(data, k_plant, ["servo_valve"], values)
    if data.draw(st.booleans()):  # well formed: one effort, the plant's sample, a sender
        msg.position, msg.velocity = [], []
        msg.effort = [data.draw(st.one_of(st.sampled_from([1e6, -1e300, 2.0, math.nan,
                                                           math.inf]), small_floats))]
        msg.header.frame_id = data.draw(st.sampled_from([DRIVER, DRIVER, "/hydro_controller",
                                                         "/nobody"]))
        msg.header.stamp = Time(**dict(zip(("sec", "nanosec"),
                                           divmod(k_plant * TE_NS, 10**9), strict=True)))
    _check_command(graph, msg)


@settings(FUZZ, max_examples=30)
@given(data=st.data())
def test_fuzzed_announcements(graph: FuzzGraph, data: Any) -> None:
    name = data.draw(senders)
    state = data.draw(st.one_of(st.sampled_from(["active", "inactive", "unconfigured",
                                                 "finalized", "activating"]), text))
    values = data.draw(st.lists(st.builds(KeyValue, key=st.one_of(
        st.just("last_answered"), text), value=st.one_of(
        st.integers(-(2**70), 2**70).map(str), text)), max_size=3))
    msg = DiagnosticStatus(level=data.draw(st.sampled_from([b"\x00", b"\x01", b"\x02",
                                                            b"\x03", b"\xff"])),
                           name=name, message=state, hardware_id=data.draw(text), values=values)
    graph.publish(topics.CONTROLLER_STATE, msg)
    assert graph.settle([name])
    truth = {DRIVER: "active", **{f"/{n}": "inactive" for n in STANDBY}}
    for arbitration in (graph.plant.arbitration, graph.observer.arbitration):
        states = {n: a.state for n, a in arbitration.arbiter.controllers.items()}
        assert states == truth  # a claim never changes what the lifecycle states say
        # the claim is kept (a real controller's own announcement, each second, may follow)
        assert arbitration.claims[name].state in (state, truth.get(name))
    _sound(graph)


@settings(FUZZ, max_examples=20)
@given(data=st.data())
def test_fuzzed_topics_nobody_of_the_rig_reads(graph: FuzzGraph, data: Any) -> None:
    """/hydro/plant/truth, /clock, /diagnostics: no rig node subscribes; nothing changes."""
    before = graph.counts()
    graph.publish(topics.TRUTH, joint_states(data, graph.plant.k, ["rod"]))
    graph.publish(topics.CLOCK, Clock(clock=data.draw(stamps(graph.plant.k))))
    graph.publish(topics.DIAGNOSTICS, DiagnosticArray(status=[DiagnosticStatus(
        name=data.draw(text), message=data.draw(text), hardware_id="hydro_plant")]))
    graph.wait(lambda: False, 0.02)
    assert graph.counts() == before
    _sound(graph)


def test_messages_of_the_wrong_type_never_reach_a_node(
    graph: FuzzGraph, ros_test_env: Any
) -> None:
    """A std_msgs/String on the position and command topics (from a participant of its own:
    Fast DDS refuses two types of one topic in one): DDS does not match it with the rig's
    JointState subscriptions, so nothing is delivered, counted or changed."""
    import rclpy
    from rclpy.context import Context
    from std_msgs.msg import String

    before, k = graph.counts(), graph.plant.k
    context = Context()
    rclpy.init(context=context, domain_id=ros_test_env.domain_id)
    try:
        node = rclpy.create_node("wrong_types", context=context)
        pubs = [node.create_publisher(String, t, 10) for t in (topics.POSITION, topics.COMMAND)]
        for pub in pubs:
            pub.publish(String(data="1e300"))
        graph.wait(lambda: False, 0.1)
        node.destroy_node()
    finally:
        context.try_shutdown()
    assert graph.counts() == before and graph.plant.k == k
    _sound(graph)


def test_the_fuzzer_is_named_as_an_intruder_on_the_plant_s_topics(graph: FuzzGraph) -> None:
    graph.plant.check_command_publishers()
    named = dict(graph.plant.guard.intruders)
    for topic in (topics.POSITION, topics.PRESSURE_DIFFERENCE, topics.TRUTH, topics.CLOCK,
                  topics.CONTROLLER_STATE):
        assert (topic, "/fuzzer") in graph.plant.guard.intruders, named
    assert "/fuzzer" in graph.plant.guard.rogue_publishers
