"""A forged stamp and a hung controller on the live graph, in realtime (docs/safety.md, "The
stamp window" and "Hangs and watchdog trips in the verdict").

A bare node answers each measured sample k under the active controller's name, stamped
k + 100000: the plant applies none of it (the rod never leaves its reference towards the end
of the stroke), counts it, names the sender, and the run's verdict, the bag's analysis and
its length say so. A controller
process SIGSTOPped then continued: the watchdog trips and recovers, and the status line names
the hang with its node, sample and duration, however much --max-missed allows.
"""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hydro_bringup.analysis import bagdata
from hydro_bringup.closed_loop.scenario import CONTROLLER, PLANT
from hydro_bringup.composed.runner import ComposedRunner
from hydro_bringup.rig.verdict import format_summary, watchdog_trips
from hydro_bringup.running.graph import GraphRunner
from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.qos import LOCKSTEP, REALTIME, qos_for

from support.ros import poll_until

ROOT = Path(__file__).resolve().parents[3]
FIG5 = ROOT / "config" / "fig5.yaml"
FIG7 = ROOT / "config" / "fig7.yaml"
TE = 1e-3  # fig5 at 1 kHz: a period the test machine keeps up with
FORGED_U = 1e6  # [A]: applied, the plant would count it over the valve's rating
AHEAD = 100_000
C = f"/{CONTROLLER}"


class Forger:
    """A bare rclpy node: each measured sample k answered under ``C``, stamped k + AHEAD."""

    def __init__(self, node: Node) -> None:
        self.te_ns = convert.period_ns(TE)
        self.sent = 0
        self.command = node.create_publisher(JointState, topics.COMMAND,
                                             qos_for(topics.COMMAND, REALTIME))
        node.create_subscription(JointState, topics.POSITION, self._on_position,
                                 qos_for(topics.POSITION, REALTIME), raw=True)

    def _on_position(self, data: bytes) -> None:
        got = cdr.read_position(data, self.te_ns)
        if got is not None:
            self.command.publish(convert.command_msg(got[0] + AHEAD, self.te_ns, FORGED_U, C))
            self.sent += 1


@pytest.mark.parametrize("processes", [False, True], ids=["one_process", "processes"])
def test_future_stamped_commands_are_never_applied_and_named_everywhere(
    processes: bool, tmp_path: Path, own_domain_context: Any
) -> None:
    out = tmp_path / "bag"
    with GraphRunner(FIG5, out, duration=0.35, timing=REALTIME, processes=processes,
                     params={"Te": TE}, context=own_domain_context,
                     log_dir=tmp_path / "logs") as runner:
        runner.start()
        node = Node("forger", context=runner.context)
        forger = Forger(node)
        runner.add_node(node)
        result = runner.run()
        node.destroy_node()
    assert result.error is None, result.error
    assert forger.sent > 0
    report = result.reports[PLANT]
    refused = result.counter(PLANT, "future_commands")
    assert refused > 0 and report["future_senders"] == f"{C}:{refused}"
    # the forged current is never integrated (over the rating: counted if it were); the flood
    # may starve
    # the real controller out of the plant's one-message reader (docs/safety.md), which the
    # watchdog then covers, but no forged command feeds it
    assert result.counter(PLANT, "over_rated_commands") == 0
    assert result.counter(PLANT, "repeated_commands") == 0  # no stamp repeats
    # the verdict, the summary and the bag name it
    assert result.status == "DEGRADED"
    line = result.status_line()
    assert (f"refused {refused} commands stamped for samples the plant had not measured "
            f"(a forged stamp): {refused} from {C}") in line
    assert f"  status        {line}" in format_summary(result)
    run = bagdata.load_bag(out)
    assert run.status == line
    assert run.guards["plant_future_commands"] == refused
    # the rod never went beyond its reference towards the end of the stroke (+0.1 m), where
    # the held forged current would take it
    x3 = run.x[:, 2]
    assert np.max(x3[np.isfinite(x3)]) < run.x3_ref + 0.01
    # the bag's run is the plant's samples long (not the largest stamp's), and none of the
    # forged commands is taken as applied
    assert run.samples <= result.samples + 1 and run.samples * run.te < 1.0
    assert run.u is not None and not np.any(run.u == FORGED_U)
    assert any("stamped for a sample the plant had not measured" in n and repr(C) in n
               for n in run.notes), run.notes


def test_a_sigstopped_controller_is_a_hang_the_status_line_names(
    tmp_path: Path, own_domain_context: Any
) -> None:
    """Three processes, realtime: the controller is stopped once the recorder has seen sample
    300 and continued once it has seen sample 800. With --max-missed at 100 % the run is
    DEGRADED all the same, naming the hang: the controller, the sample it stopped answering
    at and for how long, and the watchdog's trip."""
    stopped: list[int] = []

    def stop(r: GraphRunner) -> None:
        r.children[CONTROLLER].send_signal(signal.SIGSTOP)
        stopped.append(1)

    def cont(r: GraphRunner) -> None:
        r.children[CONTROLLER].send_signal(signal.SIGCONT)

    out = tmp_path / "bag"
    with GraphRunner(FIG5, out, duration=2.5, timing=REALTIME, processes=True,
                     params={"Te": TE}, max_missed=1.0, context=own_domain_context,
                     log_dir=tmp_path / "logs") as runner:
        runner.at(300, stop)
        runner.at(800, cont)
        try:
            result = runner.run()
        finally:
            if stopped:
                cont(runner)
    assert result.error is None, result.error
    report = result.reports[PLANT]
    trips = watchdog_trips(report)
    assert trips and result.counter(PLANT, "watchdog_recoveries") >= 1
    hang = next(t for t in trips if t.recovered is not None and t.recovered >= 800)
    assert hang.sender == C and hang.resumed_by == C
    assert hang.fed is not None and hang.fed < 800 <= hang.recovered
    assert hang.trip > hang.fed
    assert result.timing_held  # 100 %: the timing alone would have said OK
    assert result.status == "DEGRADED" and not result.ok
    line = result.status_line()
    duration = (hang.recovered - hang.fed) * TE
    assert (f"hang or lost link: {C} stopped answering at sample {hang.fed} "
            f"(t = {hang.fed * TE:.6g} s) for {duration:.4g} s: the watchdog tripped at sample "
            f"{hang.trip}") in line, line
    assert "  events        " in format_summary(result)
    assert bagdata.load_bag(out).status == line


def test_the_composed_intake_applies_the_window(tmp_path: Path, ros_context: Any) -> None:
    """The composed rig, lockstep: with the loop at sample 10, a command stamped 10 + 100000
    under the active controller's name is refused as future-stamped (not as a repeat, which
    it was counted as before), its sender named, and the run DEGRADED saying so."""
    te_ns = 20_000  # fig7's
    rogue = Node("stamp_rogue", context=ros_context)  # a participant of its own
    pub = rogue.create_publisher(JointState, topics.COMMAND, qos_for(topics.COMMAND, LOCKSTEP))
    with ComposedRunner(FIG7, tmp_path / "bag", duration=0.01) as runner:
        runner.start()
        assert runner.ros is not None
        intake = runner.ros.intake
        intake.published = lambda: 10  # the loop at sample 10
        assert poll_until(lambda: pub.get_subscription_count() >= 1)
        pub.publish(cdr.command_cdr(10 + AHEAD, te_ns, 0.05, C))
        pub.publish(cdr.command_cdr(10, te_ns, 0.05, C))  # in the window: a repeat
        assert poll_until(lambda: sum(intake.counters.counts.values()) == 2), \
            intake.counters.counts
        result = runner.run()
    rogue.destroy_node()
    report = result.reports[PLANT]
    assert report["future_commands"] == "1" and report["future_senders"] == f"{C}:1"
    assert report["repeated_commands"] == "1"  # the one in the window, as before
    assert "refused commands stamped for samples not yet measured from " + repr(C) \
        in report["message"]
    assert result.status == "DEGRADED"
    assert result.status_line().endswith(
        "refused 1 command stamped for samples the plant had not measured (a forged stamp): "
        f"1 from {C}")
