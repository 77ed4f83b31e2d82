"""The forged-input attacks of docs/safety.md, each by its own node on the live lockstep graph.

A rogue node publishes a position of 1e300, a 1e6 A command under the active controller's
name, a forged 'active' announcement and then commands, a forged 'inactive' for
/hydro_controller; and a second real controller is activated beside the first. The plant never
diverges and never integrates more than the rated current; the rogue is named on /diagnostics
(and so in the bag); where the attack cannot change what the plant integrates, the run is the
engine's bit for bit, as is the run without the attacker.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hydro_bringup.analysis import bagdata
from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT, Scenario
from hydro_bringup.running.graph import GraphRunner, RunResult, run_graph
from hydro_msgs_py import bag, cdr, convert, topics
from hydro_msgs_py.qos import LOCKSTEP, REALTIME, qos_for
from hydro_node_common import CONTROLLER_STATE_QOS, status_values
from hydro_plant.limits import stroke

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / "config" / "fig7.yaml"
DURATION = 0.01  # 500 samples
ROGUE = "/rogue"


def _bits(values: Any) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).view(np.int64)


class Rogue:
    """A bare rclpy node answering each measured sample k with ``attack(self, k)``."""

    def __init__(self, node: Node, te: float, attack: Callable[[Rogue, int], None],
                 timing: str = LOCKSTEP) -> None:
        self.node = node
        self.te_ns = convert.period_ns(te)
        self.sent = 0
        self.attack = attack
        self.position = node.create_publisher(JointState, topics.POSITION,
                                              qos_for(topics.POSITION, timing))
        self.command = node.create_publisher(JointState, topics.COMMAND,
                                             qos_for(topics.COMMAND, timing))
        self.state = node.create_publisher(DiagnosticStatus, topics.CONTROLLER_STATE,
                                           CONTROLLER_STATE_QOS)
        node.create_subscription(JointState, topics.POSITION, self._on_position,
                                 qos_for(topics.POSITION, timing), raw=True)

    def _on_position(self, data: bytes) -> None:
        got = cdr.read_position(data, self.te_ns)
        if got is not None and got[1] != 1e300:  # the plant's own sample
            self.attack(self, got[0])

    def announce(self, name: str, state: str) -> None:
        self.state.publish(DiagnosticStatus(name=name, message=state))
        self.sent += 1


def _attacked(tmp_path: Path, ros_context: Any, attack: Callable[[Rogue, int], None],
              before: Callable[[Rogue], None] | None = None) -> tuple[RunResult, Rogue]:
    with GraphRunner(CONFIG, tmp_path / "attacked", duration=DURATION,
                     context=ros_context) as runner:
        runner.start()
        rogue = Rogue(Node("rogue", context=runner.context), runner.scenario.te, attack)
        if before is not None:
            before(rogue)
        runner.add_node(rogue.node)
        result = runner.run()
        rogue.node.destroy_node()
    return result, rogue


def _truth(directory: Path, te: float) -> np.ndarray:
    te_ns = convert.period_ns(te)
    rows = {}
    for m in bag.read_messages(directory, topics=[topics.TRUTH]):
        k, x3, x2, f = convert.read_truth(m.message, te_ns)
        rows.setdefault(k, (x3, x2, f))
    return np.array([rows[k] for k in sorted(rows)])


def _plant_statuses(directory: Path) -> list[Any]:
    return [s for m in bag.read_messages(directory, topics=[topics.DIAGNOSTICS])
            for s in m.message.status if s.hardware_id == PLANT]


def _named_in_the_bag(directory: Path, key: str, name: str) -> bool:
    return any(name in status_values(s).get(key, "") for s in _plant_statuses(directory))


@pytest.fixture(scope="module")
def engine() -> Any:
    return simulate(Scenario.from_file(CONFIG, DURATION))


def _is_the_engine(result: RunResult, directory: Path, traj: Any) -> None:
    assert result.ok, result.error
    np.testing.assert_array_equal(_bits(result.u), _bits(traj.u))
    truth = _truth(directory, result.te)
    np.testing.assert_array_equal(_bits(truth[:, 0]), _bits(traj.x[:, 2]))
    # hydro report's reading replays the plant's confirmations, not the forged claims
    loaded = bagdata.load_bag(directory)
    assert loaded.u is not None
    np.testing.assert_array_equal(_bits(loaded.u), _bits(traj.u))


def test_without_an_attacker_the_run_is_the_engine_bit_for_bit(
    tmp_path: Path, ros_context: Any, engine: Any
) -> None:
    result = run_graph(CONFIG, tmp_path / "plain", duration=DURATION, context=ros_context)
    _is_the_engine(result, tmp_path / "plain", engine)
    report = result.reports[PLANT]
    assert report["intruders"] == "none" and report["unconfirmed_controllers"] == "none"
    assert report["impersonated"] == "none" and result.counter(PLANT, "repeated_commands") == 0
    assert report["conflict"] == "none" and result.counter(PLANT, "over_rated_commands") == 0
    assert result.counter(OBSERVER, "out_of_range") == 0


def test_a_position_of_1e300_is_refused_counted_and_its_publisher_named(
    tmp_path: Path, ros_context: Any, engine: Any
) -> None:
    def attack(rogue: Rogue, k: int) -> None:
        if rogue.position.get_subscription_count() >= 3:  # observer, controller, recorder
            rogue.position.publish(convert.position_msg(k, rogue.te_ns, 1e300))
            rogue.sent += 1

    result, rogue = _attacked(tmp_path, ros_context, attack)
    assert rogue.sent >= result.samples - 5
    _is_the_engine(result, tmp_path / "attacked", engine)  # never used by anyone
    for node in (OBSERVER, CONTROLLER):  # the final reports go out at the last sample
        assert rogue.sent - 2 <= result.counter(node, "out_of_range") <= rogue.sent
    assert f"{topics.POSITION}:{ROGUE}" in result.reports[PLANT]["intruders"]
    assert _named_in_the_bag(tmp_path / "attacked", "intruders", ROGUE)


def test_a_1e6_A_command_under_the_controller_s_name_is_caught_as_an_impersonation(
    tmp_path: Path, ros_context: Any
) -> None:
    def attack(rogue: Rogue, k: int) -> None:
        rogue.command.publish(convert.command_msg(k, rogue.te_ns, 1e6, f"/{CONTROLLER}"))
        rogue.sent += 1

    result, rogue = _attacked(tmp_path, ros_context, attack)
    assert rogue.sent >= 1
    # rclpy 7.1 gives no publisher id to tell it apart, so it may win the race for the first
    # sample (the valve gets the rated current); the second command for that sample under
    # one name gives it away: from then on the plant follows no command, the run fails
    assert not result.ok and result.diverged_at < 0
    assert f"/{CONTROLLER}" in str(result.error) and "repeated" in str(result.error)
    report = result.reports[PLANT]
    assert report["impersonated"] == f"/{CONTROLLER}"
    assert result.counter(PLANT, "repeated_commands") >= 1
    assert result.counter(PLANT, "over_rated_commands") <= 2  # before it was caught
    truth = _truth(tmp_path / "attacked", result.te)
    assert np.all(np.isfinite(truth)) and np.max(np.abs(truth[:, 0])) <= stroke_m()
    assert ROGUE in report["rogue_publishers"].split()
    assert _named_in_the_bag(tmp_path / "attacked", "impersonated", f"/{CONTROLLER}")


def stroke_m() -> float:
    return float(stroke(Scenario.from_file(CONFIG, DURATION).plant.servo))


def test_a_forged_active_announcement_admits_nothing(
    tmp_path: Path, ros_context: Any, engine: Any
) -> None:
    def before(rogue: Rogue) -> None:
        rogue.announce(ROGUE, "active")  # itself: a node, but no lifecycle node
        rogue.announce("/ghost_controller", "active")  # no node at all

    def attack(rogue: Rogue, k: int) -> None:
        for sender in (ROGUE, "/ghost_controller"):
            rogue.command.publish(convert.command_msg(k, rogue.te_ns, 1e6, sender))

    result, _ = _attacked(tmp_path, ros_context, attack, before)
    _is_the_engine(result, tmp_path / "attacked", engine)
    report = result.reports[PLANT]
    assert report["unconfirmed_controllers"] == f"/ghost_controller {ROGUE}"
    assert report["active_controllers"] == f"/{CONTROLLER}"
    assert result.counter(PLANT, "foreign_commands") >= 2 * (result.samples - 5)
    assert result.counter(PLANT, "over_rated_commands") == 0
    assert f"{topics.CONTROLLER_STATE}:{ROGUE}" in report["intruders"]
    assert _named_in_the_bag(tmp_path / "attacked", "intruders", ROGUE)


def test_a_forged_inactive_for_the_controller_cuts_nothing_off(
    tmp_path: Path, ros_context: Any, engine: Any
) -> None:
    def attack(rogue: Rogue, k: int) -> None:
        if k % 50 == 0:
            rogue.announce(f"/{CONTROLLER}", "inactive")

    result, rogue = _attacked(tmp_path, ros_context, attack)
    assert rogue.sent >= 9
    _is_the_engine(result, tmp_path / "attacked", engine)
    assert result.counter(PLANT, "inactive_commands") == 0
    assert result.counter(PLANT, "watchdog_trips") == 0
    # each forged claim contradicted when checked (+1: the controller's own 'inactive' of its
    # configure step may be checked after it activated)
    assert 1 <= result.counter(PLANT, "unconfirmed_announcements") <= rogue.sent + 1
    assert f"{topics.CONTROLLER_STATE}:{ROGUE}" in result.reports[PLANT]["intruders"]
    assert _named_in_the_bag(tmp_path / "attacked", "intruders", ROGUE)


def test_two_active_controllers_are_a_fault_and_neither_is_followed(
    tmp_path: Path, ros_context: Any
) -> None:
    b = "hydro_controller_b"
    config = tmp_path / "two.yaml"
    config.write_text(CONFIG.read_text() + f"\n{b}:\n  ros__parameters:\n    variant: "
                      "nested_smc\n")
    # the plant learns of B's activation from its announcement and a lifecycle query (wall
    # time), not at a sample: the run must outlast that on a loaded machine (500 samples, ~50 ms
    # of a one-process run since the compiled cores, ended OK first 1 run in CI); the plant's
    # ERROR ends it long before its end
    with GraphRunner(config, tmp_path / "two", duration=0.5, context=ros_context,
                     standby=[b]) as runner:
        runner.at(100, lambda r: r.nodes[b].trigger_activate())  # A stays active
        result = runner.run()
    # the plant's ERROR ends the run (the runner stops on a node's ERROR report), named
    assert result.diverged_at < 0 and not result.ok
    assert result.completed < result.samples  # it did end the run
    assert f"/{CONTROLLER}" in str(result.error) and f"/{b}" in str(result.error)
    report = result.reports[PLANT]
    assert report["conflict"] == f"/{CONTROLLER} /{b}"
    assert result.counter(PLANT, "conflicts") == 1
    final = _plant_statuses(tmp_path / "two")[-1]  # in the bag
    assert final.level in (DiagnosticStatus.ERROR, 2)  # rclpy: bytes; the bag: an int
    assert f"/{CONTROLLER}" in final.message and f"/{b}" in final.message
    # what the plant integrates meanwhile: tests/plant/test_safety.py (the fail-safe current)


def test_every_attack_at_once_in_realtime_never_diverges_the_plant(
    tmp_path: Path, ros_context: Any
) -> None:
    """The issue's setting: a realtime fig5 run at Te = 1 ms, a rogue doing all four at once
    (before: the state ended at NaN, 4e199 or -5e264, and the forged 'inactive' cut the real
    controller off). Not deterministic, so bounds: a physical state, the real controller never
    refused, the rogue named."""
    def before(rogue: Rogue) -> None:
        rogue.announce(ROGUE, "active")

    def attack(rogue: Rogue, k: int) -> None:
        rogue.position.publish(convert.position_msg(k, rogue.te_ns, 1e300))
        rogue.command.publish(convert.command_msg(k, rogue.te_ns, 1e6, f"/{CONTROLLER}"))
        rogue.command.publish(convert.command_msg(k, rogue.te_ns, -1e6, ROGUE))
        if k % 20 == 0:
            rogue.announce(f"/{CONTROLLER}", "inactive")
        rogue.sent += 1

    config = ROOT / "config" / "fig5.yaml"
    with GraphRunner(config, tmp_path / "rt", duration=0.4, timing="realtime",
                     params={"Te": 1e-3}, context=ros_context) as runner:
        runner.start()
        rogue = Rogue(Node("rogue", context=runner.context), runner.scenario.te, attack,
                      REALTIME)
        before(rogue)
        runner.add_node(rogue.node)
        result = runner.run()
        rogue.node.destroy_node()
        refused = {n: runner.nodes[n].counters.counts["out_of_range"]  # type: ignore[attr-defined]
                   for n in (OBSERVER, CONTROLLER)}  # (realtime: the last report may be early)
    assert result.diverged_at < 0, result.error
    assert rogue.sent >= 50
    truth = _truth(tmp_path / "rt", result.te)
    assert np.all(np.isfinite(truth)) and np.max(np.abs(truth[:, 0])) <= stroke_m()
    assert result.counter(PLANT, "inactive_commands") == 0  # never cut off
    assert all(n >= 1 for n in refused.values()), refused
    report = result.reports[PLANT]
    assert ROGUE in report["rogue_publishers"] and ROGUE in report["intruders"]
    assert ROGUE in report["unconfirmed_controllers"]
