"""The plant as the rig's safety layer: command watchdog, lockstep no-answer policy, arbitration.

Real nodes in an isolated context; every wait is on a condition (support.ros.wait_for). The
current the plant applies is observed by wrapping PlantNode._advance (the one place it
integrates); lockstep states are compared bit for bit with the core, as in test_node.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from hydro_msgs_py import convert, topics
from hydro_msgs_py.qos import LOCKSTEP, REALTIME, qos_for
from hydro_msgs_py.scenario import load_params_file, params_for
from hydro_node_common import (
    CONTROLLER_STATE_QOS,
    DIAGNOSTICS,
    DIAGNOSTICS_QOS,
    status_values,
)
from hydro_plant.model import initial_state, plant_from_params
from hydro_plant.node import PlantNode

from support.ros import announce_controller, lifecycle_controller, wait_for, wait_for_matched

ROOT = Path(__file__).resolve().parents[2]
FIG2 = ROOT / "config" / "fig2.yaml"
TE = 2e-5  # fig2's
RT_TE = 1e-3  # realtime tests: a period the test machine keeps up with


def _plant(ros_context: Any, **params: Any) -> PlantNode:
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return PlantNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(FIG2)],
                     parameter_overrides=overrides)


def _record_applied(plant: PlantNode) -> list[float]:
    """The currents the plant integrates under, in order (before the saturation)."""
    applied: list[float] = []
    advance = plant._advance  # noqa: SLF001 - the one place the plant integrates

    def recording(u: float) -> None:
        applied.append(u)
        advance(u)

    plant._advance = recording  # type: ignore[method-assign]  # noqa: SLF001
    return applied


def _lockstep_commander(probe: Any, te_ns: int) -> tuple[Any, list[int]]:
    """A lockstep command publisher on ``probe`` and the samples k of the positions it has
    received (what a controller answers)."""
    pub = probe.create_publisher(JointState, topics.COMMAND, qos_for(topics.COMMAND, LOCKSTEP))
    got: list[int] = []
    probe.create_subscription(JointState, topics.POSITION,
                              lambda m: got.append(convert.read_position(m, te_ns)[0]),
                              qos_for(topics.POSITION, LOCKSTEP))
    return pub, got


def _core_states(us: list[float]) -> list[np.ndarray]:
    params = params_for("hydro_plant", load_params_file(FIG2))
    plant, x = plant_from_params(params), initial_state(params)
    states = [x]
    for k, u in enumerate(us):
        x, _ = plant.step(x, plant.saturate(u)[0], k * TE, TE)
        states.append(x)
    return states


class DiagnosticsProbe:
    """The last /diagnostics status of the plant."""

    def __init__(self, make_node: Any) -> None:
        self.node = make_node("diagnostics_probe")
        self.last: DiagnosticStatus | None = None
        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS, self._on, DIAGNOSTICS_QOS)

    def _on(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.hardware_id == "hydro_plant":
                self.last = status

    def value(self, key: str) -> str | None:
        return None if self.last is None else status_values(self.last).get(key)


def test_the_watchdog_applies_the_failsafe_current_and_recovers_on_a_fresh_command(
    ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    failsafe = -0.0025
    plant = _plant(ros_context, timing=REALTIME, Te=RT_TE, duration=60.0,
                   **{"expected_subscribers.position": 0, "watchdog.timeout": 0.05,
                      "watchdog.failsafe_current": failsafe})
    applied = _record_applied(plant)
    ros_executor.add_node(plant)
    try:
        te_ns = convert.period_ns(RT_TE)
        probe = make_node("controller")
        announce_controller(probe)
        pub = probe.create_publisher(JointState, topics.COMMAND, qos_for(topics.COMMAND, REALTIME))
        diagnostics = DiagnosticsProbe(make_node)
        counts = plant.counters.counts

        # no controller at all: the watchdog trips, the fail-safe current is integrated
        assert wait_for(lambda: plant.watchdog.tripped, ros_executor, 5.0)
        assert counts["watchdog_trips"] == 1
        n = len(applied)
        assert wait_for(lambda: len(applied) > n + 3, ros_executor, 2.0)
        assert applied[-1] == failsafe
        assert wait_for(lambda: diagnostics.value("watchdog_tripped") == "True",
                        ros_executor, 3.0)
        assert diagnostics.last is not None and diagnostics.last.level == DiagnosticStatus.WARN

        # a fresh command clears it; the plant applies the command again
        assert wait_for_matched(pub, 1, ros_executor, 5.0)
        pub.publish(convert.command_msg(plant.k, te_ns, 0.001))
        assert wait_for(lambda: not plant.watchdog.tripped, ros_executor, 2.0)
        assert counts["watchdog_recoveries"] == 1
        n = len(applied)
        assert wait_for(lambda: len(applied) > n, ros_executor, 2.0)
        # ... until it trips again (within the timeout, at most a tick later)
        assert wait_for(lambda: plant.watchdog.tripped, ros_executor, 2.0)
        assert counts["watchdog_trips"] == 2
        assert 0.001 in applied[n:]
        n = len(applied)
        assert wait_for(lambda: len(applied) > n, ros_executor, 2.0)
        assert applied[-1] == failsafe
        assert not plant.finished.done()
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_a_zero_timeout_disables_the_watchdog(
    ros_context: Any, ros_executor: Any
) -> None:
    plant = _plant(ros_context, timing=REALTIME, Te=RT_TE, duration=0.2,
                   **{"expected_subscribers.position": 0, "watchdog.timeout": 0.0,
                      "watchdog.failsafe_current": 0.003})
    applied = _record_applied(plant)
    ros_executor.add_node(plant)
    try:
        assert wait_for(lambda: plant.finished.done(), ros_executor, 10.0)
        assert plant.counters.counts["watchdog_trips"] == 0 and not plant.watchdog.tripped
        assert set(applied) == {0.0}  # the held command (none came: 0)
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


class Controller:
    """Answers sample 0 of a lockstep plant with ``u0``, then never again."""

    def __init__(self, make_node: Any, u0: float) -> None:
        self.node = make_node("controller")
        self.announcement = announce_controller(self.node)
        self.te_ns = convert.period_ns(TE)
        self.u0 = u0
        self.pub = self.node.create_publisher(JointState, topics.COMMAND,
                                              qos_for(topics.COMMAND, LOCKSTEP))
        self.node.create_subscription(JointState, topics.POSITION, self._position,
                                      qos_for(topics.POSITION, LOCKSTEP))

    def _position(self, msg: JointState) -> None:
        k, _, _ = convert.read_position(msg, self.te_ns)
        if k == 0:
            self.pub.publish(convert.command_msg(0, self.te_ns, self.u0))


def _lockstep_policy(ros_context: Any, ros_executor: Any, make_node: Any, policy: str,
                     failsafe: float) -> tuple[PlantNode, list[float]]:
    plant = _plant(ros_context, duration=3 * TE,
                   **{"expected_subscribers.position": 1, "lockstep.on_timeout": policy,
                      "lockstep.timeout": 0.05, "watchdog.failsafe_current": failsafe})
    applied = _record_applied(plant)
    ros_executor.add_node(plant)
    Controller(make_node, 0.002)
    assert wait_for(lambda: plant.finished.done(), ros_executor, 10.0)
    return plant, applied


def test_lockstep_hold_integrates_an_unanswered_sample_under_the_last_command(
    ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    plant, applied = _lockstep_policy(ros_context, ros_executor, make_node, "hold", 0.003)
    try:
        assert applied == [0.002, 0.002, 0.002]
        assert plant.counters.counts["lockstep_timeouts"] == 2
        np.testing.assert_array_equal(plant.x, _core_states(applied)[3])
        assert plant.exit_code == 0
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_lockstep_failsafe_integrates_an_unanswered_sample_under_the_failsafe_current(
    ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    plant, applied = _lockstep_policy(ros_context, ros_executor, make_node, "failsafe", 0.003)
    try:
        assert applied == [0.002, 0.003, 0.003]
        assert plant.counters.counts["lockstep_timeouts"] == 2
        np.testing.assert_array_equal(plant.x, _core_states(applied)[3])
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_lockstep_advances_with_no_controller_at_all(
    ros_context: Any, ros_executor: Any
) -> None:
    plant = _plant(ros_context, duration=3 * TE,
                   **{"expected_subscribers.position": 0, "lockstep.on_timeout": "failsafe",
                      "lockstep.timeout": 0.05, "watchdog.failsafe_current": -0.001})
    applied = _record_applied(plant)
    ros_executor.add_node(plant)
    try:
        assert wait_for(lambda: plant.finished.done(), ros_executor, 10.0)
        assert applied == [-0.001] * 3 and plant.counters.counts["lockstep_timeouts"] == 3
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_a_publisher_on_the_command_topic_that_is_no_announced_controller_is_reported(
    ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    plant = _plant(ros_context, duration=3 * TE)  # never starts: nobody subscribes
    ros_executor.add_node(plant)
    try:
        diagnostics = DiagnosticsProbe(make_node)
        qos = qos_for(topics.COMMAND, LOCKSTEP)
        controller = lifecycle_controller(make_node("probe"), "/controller")
        announcement = controller.create_publisher(DiagnosticStatus, topics.CONTROLLER_STATE,
                                                   CONTROLLER_STATE_QOS)
        announcement.publish(DiagnosticStatus(name="/controller", message="active"))
        controller.create_publisher(JointState, topics.COMMAND, qos)
        assert wait_for(lambda: plant.guard.command_publishers == 1
                        and plant.arbitration.arbiter.active() == ("/controller",),
                        ros_executor, 5.0)
        plant.check_command_publishers()
        assert plant.diagnostics.level == DiagnosticStatus.OK, plant.diagnostics.message

        make_node("intruder").create_publisher(JointState, topics.COMMAND, qos)
        assert wait_for(lambda: plant.guard.command_publishers == 2, ros_executor, 5.0)
        assert plant.diagnostics.level == DiagnosticStatus.WARN
        assert "/intruder" in plant.diagnostics.message
        assert plant.guard.rogue_publishers == ("/intruder",)
        assert wait_for(lambda: diagnostics.value("rogue_publishers") == "/intruder",
                        ros_executor, 3.0)
        assert announcement.get_subscription_count() >= 1
        assert diagnostics.last is not None and diagnostics.last.level == DiagnosticStatus.WARN
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_the_safety_parameters_are_declared_with_descriptors(ros_context: Any) -> None:
    plant = _plant(ros_context, duration=3 * TE)
    try:
        timeout = plant.describe_parameter("watchdog.timeout")
        assert not timeout.read_only and timeout.floating_point_range[0].from_value == 0.0
        assert plant.get_parameter("watchdog.timeout").value == 0.05
        assert plant.get_parameter("watchdog.failsafe_current").value == 0.0
        assert plant.get_parameter("lockstep.on_timeout").value == "wait"
        on_timeout = plant.describe_parameter("lockstep.on_timeout")
        assert on_timeout.read_only and "failsafe" in on_timeout.additional_constraints
        assert plant.describe_parameter("lockstep.timeout").read_only

        [ok] = plant.set_parameters([Parameter("watchdog.failsafe_current", value=-0.001)])
        assert ok.successful and plant.safety.failsafe_current == -0.001
        [nan] = plant.set_parameters([Parameter("watchdog.failsafe_current", value=math.nan)])
        assert not nan.successful and plant.safety.failsafe_current == -0.001
        [neg] = plant.set_parameters([Parameter("watchdog.timeout", value=-1.0)])
        assert not neg.successful and plant.safety.watchdog_timeout == 0.05
    finally:
        plant.destroy_node()


def test_a_stalled_realtime_plant_catches_up_with_the_wall_clock(
    ros_context: Any, ros_executor: Any
) -> None:
    """Realtime: after a stall (the process not scheduled: here the executor not spun for
    60 ms) the plant integrates the missed samples unpublished, counts them as overruns, and
    simulated time is the wall clock's again; it never runs slow."""
    duration, stall = 0.3, 0.06
    plant = _plant(ros_context, timing=REALTIME, Te=RT_TE, duration=duration,
                   **{"expected_subscribers.position": 0, "watchdog.timeout": 0.0})
    ros_executor.add_node(plant)
    try:
        assert wait_for(lambda: plant.k >= 20, ros_executor, 5.0)
        start, k0 = plant.clock.start, plant.k
        time.sleep(stall)  # the stall under test: nothing runs meanwhile
        assert wait_for(lambda: plant.k > k0, ros_executor, 1.0)
        lag = (time.monotonic() - start) / RT_TE - plant.k
        assert lag < 5, f"{lag:.1f} samples behind the wall clock after the stall"
        assert plant.counters.counts["overruns"] >= stall / RT_TE - 10
        assert wait_for(lambda: plant.finished.done(), ros_executor, 5.0)
        report = plant._report()  # noqa: SLF001
        assert report["published"] == round(duration / RT_TE) - plant.counters.counts["overruns"]
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_every_watchdog_trip_is_kept_at_the_sample_its_timeout_ran_out(
    ros_context: Any
) -> None:
    """The report lists every trip, not the last few (under load, the trip after a
    controller's death may follow many others), each at the sample where the timeout ran out
    after the last feed, however late the tick that notices it (load)."""
    timeout = 0.0502  # a feed 0.4 ms into sample 0 runs out 0.6 ms into sample 50
    plant = _plant(ros_context, timing=REALTIME, Te=RT_TE, duration=60.0,
                   **{"expected_subscribers.position": 0, "watchdog.timeout": timeout})
    try:
        t0 = plant.clock.start = time.monotonic() - 100.0  # started 100 s ago
        fed, trips = [], []
        for i in range(45):
            plant.watchdog.fed = t0 + 2.0 * i + 4e-4  # a feed at sample 2000 i
            late = 0.02 * (i % 7)  # the tick that notices: 0 to 120 ms late, the plant still
            plant.k = 2000 * i + 49  # at the sample before (it integrates the rest now)
            trip = plant._watchdog(t0 + 2.0 * i + 4e-4 + timeout + late + 1e-4)  # noqa: SLF001
            assert trip == 2000 * i + 50
            plant._fresh_command()  # noqa: SLF001
            fed.append(2000 * i)
            trips.append(trip)
        assert plant.watchdog.trip_samples == trips
        assert plant.watchdog.fed_samples == fed
        report = plant._report()  # noqa: SLF001
        assert report["watchdog_trip_samples"].split() == [str(k) for k in trips]
        assert report["watchdog_fed_samples"].split() == [str(k) for k in fed]
        assert plant.counters.counts["watchdog_trips"] == len(trips)
    finally:
        plant.destroy_node()


def test_two_active_controllers_are_a_fault_the_plant_follows_neither(
    ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    """Both confirmed active by their lifecycle state: ERROR naming both, and every sample is
    integrated under the fail-safe current, whoever commands it."""
    plant = _plant(ros_context, duration=4 * TE,
                   **{"expected_subscribers.position": 1, "watchdog.failsafe_current": -0.001})
    applied = _record_applied(plant)
    ros_executor.add_node(plant)
    try:
        probe = make_node("probe")
        announcements = [announce_controller(probe, name) for name in ("/ctrl_a", "/ctrl_b")]
        assert wait_for(lambda: plant.arbitration.conflict == ("/ctrl_a", "/ctrl_b"),
                        ros_executor, 5.0)
        te_ns = convert.period_ns(TE)
        pub, got = _lockstep_commander(probe, te_ns)
        for k in range(4):
            assert wait_for(lambda k=k: k in got, ros_executor, 5.0)
            pub.publish(convert.command_msg(k, te_ns, 0.002, "/ctrl_a" if k % 2 else "/ctrl_b"))
        assert wait_for(lambda: plant.finished.done(), ros_executor, 5.0)
        assert applied == [-0.001] * 4
        np.testing.assert_array_equal(plant.x, _core_states(applied)[4])
        assert plant.counters.counts["conflicts"] == 1 and plant.guard.conflict_at == 0
        assert plant.diagnostics.level == DiagnosticStatus.ERROR
        assert "/ctrl_a" in plant.diagnostics.message and "/ctrl_b" in plant.diagnostics.message
        assert all(a.get_subscription_count() >= 1 for a in announcements)
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_a_repeated_command_under_one_name_is_an_impersonation_the_plant_follows_none(
    ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    """Two commands for sample 0 under the confirmed controller's name: the first is applied
    (nothing tells them apart before), then every sample goes under the fail-safe current."""
    plant = _plant(ros_context, duration=3 * TE,
                   **{"expected_subscribers.position": 1, "watchdog.failsafe_current": -0.001})
    applied = _record_applied(plant)
    ros_executor.add_node(plant)
    try:
        probe = make_node("probe")
        announce_controller(probe, "/ctrl")
        assert wait_for(lambda: plant.arbitration.arbiter.active() == ("/ctrl",),
                        ros_executor, 5.0)
        te_ns = convert.period_ns(TE)
        pub, got = _lockstep_commander(probe, te_ns)
        for k in range(3):
            assert wait_for(lambda k=k: k in got, ros_executor, 5.0)
            for u in (0.002, 1e6):
                pub.publish(convert.command_msg(k, te_ns, u, "/ctrl"))
        assert wait_for(lambda: plant.finished.done(), ros_executor, 5.0)
        assert applied == [0.002, -0.001, -0.001]
        np.testing.assert_array_equal(plant.x, _core_states(applied)[3])
        assert plant.guard.impersonated == ("/ctrl",)
        assert plant.counters.counts["repeated_commands"] >= 1
        assert plant.diagnostics.level == DiagnosticStatus.ERROR
        assert "/ctrl" in plant.diagnostics.message
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_future_stamped_commands_under_the_controller_s_name_are_refused_counted_and_named(
    ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    """Realtime: a bare publisher answers each measured sample k under the active controller's
    name, stamped k + 100000 (no stamp repeats). None is applied, none feeds the watchdog (it
    trips as with no controller at all); each is counted as 'future_commands' and the sender is
    named on /diagnostics."""
    forged, failsafe = 0.009, -0.0025
    plant = _plant(ros_context, timing=REALTIME, Te=RT_TE, duration=60.0,
                   **{"expected_subscribers.position": 0, "watchdog.timeout": 0.05,
                      "watchdog.failsafe_current": failsafe})
    applied = _record_applied(plant)
    ros_executor.add_node(plant)
    try:
        te_ns = convert.period_ns(RT_TE)
        probe = make_node("forger")
        announce_controller(probe, "/ctrl")
        pub = probe.create_publisher(JointState, topics.COMMAND, qos_for(topics.COMMAND, REALTIME))
        probe.create_subscription(
            JointState, topics.POSITION,
            lambda m: pub.publish(convert.command_msg(
                convert.read_position(m, te_ns)[0] + 100_000, te_ns, forged, "/ctrl")),
            qos_for(topics.POSITION, REALTIME))
        diagnostics = DiagnosticsProbe(make_node)
        counts = plant.counters.counts
        assert wait_for(lambda: plant.arbitration.arbiter.active() == ("/ctrl",),
                        ros_executor, 5.0)
        assert wait_for(lambda: counts["future_commands"] >= 100, ros_executor, 10.0)
        assert wait_for(lambda: plant.watchdog.tripped, ros_executor, 2.0)
        assert counts["watchdog_recoveries"] == 0  # never fed
        assert forged not in applied and applied[-1] == failsafe
        assert plant.hold.k == -1  # nothing held: no command ever reached the hold
        assert wait_for(lambda: (diagnostics.value("future_senders") or "").startswith("/ctrl:"),
                        ros_executor, 3.0)
        assert diagnostics.value("watchdog_trip_senders") == "none"  # no one had fed it
        assert counts["repeated_commands"] == 0 and plant.guard.impersonated == ()
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()
