"""Managed controllers, arbitration and failure on the live graph (issue: swap the controller at
runtime without a bump, and fail like a real rig fails).

Lockstep is deterministic, so a switch in the middle of a run is checked against the direct
engine driven by the same two laws with the same handover sample: every recorded sample, bit for
bit. A rogue publisher on the command topic must change nothing: the run equals the run without
it. In realtime across processes, killing the active controller's process trips the plant's
watchdog within its timeout, and a new controller process resumes control.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hydro_bringup.analysis import bagdata
from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT, Scenario
from hydro_bringup.running.graph import GraphRunner, controller_params, run_graph
from hydro_controller.laws import Controller, make_controller
from hydro_msgs_py import bag, cdr, convert, topics
from hydro_msgs_py.qos import LOCKSTEP, qos_for
from hydro_msgs_py.scenario import load_params_file

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / "config"
B = "hydro_controller_b"


def _bits(values: Any) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).view(np.int64)


def _with_standby(tmp_path: Path, base: str, section: str) -> Path:
    config = tmp_path / f"{base}_switch.yaml"
    config.write_text((CONFIG / f"{base}.yaml").read_text() + f"\n{B}:\n  ros__parameters:\n"
                      + section)
    return config


@dataclasses.dataclass
class SwitchAt:
    """The engine's controller: law ``a`` before sample ``k0``, ``b`` from it on."""

    a: Controller
    b: Controller
    k0: int
    k: int = 0

    def command(self, xhat: Any, y: Any) -> Any:
        law = self.a if self.k < self.k0 else self.b
        self.k += 1
        return law.command(xhat, y)


def _commands(directory: Path, te: float) -> list[tuple[int, float, str]]:
    """(k, u, sender) of every recorded command, in recording order."""
    te_ns = convert.period_ns(te)
    return [(*convert.read_command(m.message, te_ns), m.message.header.frame_id)
            for m in bag.read_messages(directory, topics=[topics.COMMAND])]  # type: ignore[misc]


def _series(directory: Path, topic: str, te: float, read: Callable[[Any, int], Any]
            ) -> dict[int, Any]:
    te_ns = convert.period_ns(te)
    out: dict[int, Any] = {}
    for m in bag.read_messages(directory, topics=[topic]):
        row = read(m.message, te_ns)
        out.setdefault(int(row[0]), row[1:])
    return out


def _statuses(directory: Path, topic: str = topics.DIAGNOSTICS) -> list[Any]:
    out: list[Any] = []
    for m in bag.read_messages(directory, topics=[topic]):
        out += list(m.message.status) if hasattr(m.message, "status") else [m.message]
    return out


def test_a_switch_mid_run_is_bumpless_and_is_the_engine_with_the_same_handover(
    tmp_path: Path, ros_context: Any, capfd: Any
) -> None:
    """fig7 (observer feedback, tanh law) hands over to the discontinuous nested SMC mid-run.
    A clean handover logs no refusal: the new controller's first commands, ahead of the
    confirmation of its activation, are readmitted, not refused."""
    config = _with_standby(tmp_path, "fig7", "    variant: nested_smc\n")
    duration, out = 0.03, tmp_path / "bag"
    with GraphRunner(config, out, duration=duration, context=ros_context,
                     standby=[B]) as runner:
        runner.at(500, lambda r: r.switch_to(B))
        result = runner.run()
    assert result.ok, result.error
    assert [s.steps for s in runner.switches] == [
        [f"/{CONTROLLER} deactivate", f"/{B} activate"]]
    te = result.te
    commands = _commands(out, te)
    senders = [s for _, _, s in commands]
    k0 = min(k for k, _, s in commands if s == f"/{B}")
    assert 500 <= k0 < result.samples - 1
    # each sample answered once, by A before the handover and by B from it on: no gap, no
    # doubled sample, no fail-safe
    first: dict[int, tuple[float, str]] = {}
    for k, u, s in commands:
        first.setdefault(k, (u, s))
    assert sorted(first) == list(range(result.samples))
    assert all(s == f"/{CONTROLLER}" for k, (_, s) in first.items() if k < k0)
    assert all(s == f"/{B}" for k, (_, s) in first.items() if k >= k0)
    assert set(senders) == {f"/{CONTROLLER}", f"/{B}"}
    # the whole recorded run is the engine with the same handover, bit for bit
    scenario = Scenario.from_file(config, duration)
    law_b = make_controller(controller_params(load_params_file(config), B))
    traj = simulate(dataclasses.replace(
        scenario, controller=SwitchAt(scenario.controller, law_b, k0)))
    u = np.array([first[k][0] for k in range(result.samples)])
    np.testing.assert_array_equal(_bits(u), _bits(traj.u))
    loaded = bagdata.load_bag(out)  # hydro report's reading: the applied currents too
    assert loaded.u is not None
    np.testing.assert_array_equal(_bits(loaded.u), _bits(traj.u))
    assert loaded.controllers == ((f"/{CONTROLLER}", 0, k0 - 1), (f"/{B}", k0, result.samples - 1))
    from hydro_bringup.analysis.report import report_run

    report_run(loaded, tmp_path / "report", with_plots=False)
    text = (tmp_path / "report" / "report.md").read_text()
    assert f"| /{B} | {k0}-{result.samples - 1} |" in text
    truth = _series(out, topics.TRUTH, te, convert.read_truth)
    np.testing.assert_array_equal(_bits([truth[k][0] for k in range(result.samples)]),
                                  _bits(traj.x[:, 2]))
    # bumpless: the jump at the handover is exactly B's law's own step on the tracked state,
    # as B reports it on /diagnostics (and the bag holds that report)
    report = result.reports[B]
    assert int(report["handover_sample"]) == k0 and report["handovers"] == "1"
    jump = float(report["handover_jump"])
    assert jump == u[k0] - u[k0 - 1]
    own = law_b.command(traj.z_hat[k0 - 1], traj.x[k0 - 1, 2])[0]
    assert float(report["handover_law_step"]) == u[k0] - float(own)
    assert result.counter(PLANT, "stale_commands") == 0
    assert result.counter(PLANT, "foreign_commands") == 0
    for node in (PLANT, OBSERVER):
        assert result.counter(node, "inactive_commands") == 0, result.reports[node]
    logged = capfd.readouterr().err
    assert "refus" not in logged, logged
    states = [(s.name, s.message) for s in _statuses(out, topics.CONTROLLER_STATE)]
    assert dict(states) == {f"/{CONTROLLER}": "inactive", f"/{B}": "active"}  # the last of each
    assert states.index((f"/{CONTROLLER}", "inactive")) < states.index((f"/{B}", "active"))


class Rogue:
    """Answers every measured sample with a huge current under its own name, racing the real
    controller; and once a non-finite one."""

    def __init__(self, node: Node, te: float) -> None:
        self.te_ns = convert.period_ns(te)
        self.sent = 0
        self.pub = node.create_publisher(JointState, topics.COMMAND,
                                         qos_for(topics.COMMAND, LOCKSTEP))
        node.create_subscription(JointState, topics.POSITION, self._on_position,
                                 qos_for(topics.POSITION, LOCKSTEP), raw=True)

    def _on_position(self, data: bytes) -> None:
        got = cdr.read_position(data, self.te_ns)
        if got is not None:
            u = float("nan") if got[0] == 10 else 0.05
            self.pub.publish(convert.command_msg(got[0], self.te_ns, u, "/rogue"))
            self.sent += 1


def test_a_rogue_publisher_on_the_command_topic_changes_nothing(
    tmp_path: Path, ros_context: Any
) -> None:
    config, duration = CONFIG / "fig7.yaml", 0.01
    plain = run_graph(config, tmp_path / "plain", duration=duration, context=ros_context)
    assert plain.ok, plain.error
    with GraphRunner(config, tmp_path / "rogue", duration=duration,
                     context=ros_context) as runner:
        runner.start()
        node = Node("rogue", context=runner.context)
        rogue = Rogue(node, runner.scenario.te)
        runner.add_node(node)
        result = runner.run()
        node.destroy_node()
    assert result.ok, result.error
    assert rogue.sent >= result.samples - 5
    te = result.te
    for topic, read in ((topics.TRUTH, convert.read_truth),
                        (topics.ESTIMATE, convert.read_estimate)):
        a, b = _series(tmp_path / "plain", topic, te, read), _series(tmp_path / "rogue", topic,
                                                                      te, read)
        assert sorted(a) == sorted(b) == list(range(result.samples))
        np.testing.assert_array_equal(_bits([np.hstack(a[k]) for k in sorted(a)]),
                                      _bits([np.hstack(b[k]) for k in sorted(b)]))
    np.testing.assert_array_equal(_bits(result.u), _bits(plain.u))
    scenario = Scenario.from_file(config, duration)  # both are the engine's currents
    np.testing.assert_array_equal(_bits(plain.u), _bits(simulate(scenario).u))
    # the analysis of the bag applies the same arbitration: the rogue is not the current
    loaded = bagdata.load_bag(tmp_path / "rogue")
    assert loaded.u is not None
    np.testing.assert_array_equal(_bits(loaded.u), _bits(plain.u))
    assert any("from '/rogue'" in note for note in loaded.notes), loaded.notes
    # refused, counted, reported; the non-finite one never reached the hold rule
    assert result.counter(PLANT, "foreign_commands") == rogue.sent
    assert result.counter(PLANT, "rejected_commands") == 0
    assert result.reports[PLANT]["rogue_publishers"] == "/rogue"
    warned = [s for s in _statuses(tmp_path / "rogue") if s.hardware_id == PLANT
              and s.level in (DiagnosticStatus.WARN, 1)]  # rclpy: bytes; the bag: an int
    assert warned and "'/rogue'" in warned[-1].message


def test_hydro_switch_uses_the_lifecycle_services(tmp_path: Path, ros_context: Any) -> None:
    """`hydro switch --to NODE` from another process, while a lockstep run goes on. The run is
    long (4 s simulated, about a minute of lockstep) and stopped once the switch has returned:
    a short run could end before the new process had discovered the graph (seen once in five
    clean suites after the loop got faster: "no controller announced itself within 20 s")."""
    config = _with_standby(tmp_path, "fig7", "    variant: nested_smc\n")
    started: list[subprocess.Popen[str]] = []

    def switch(_: GraphRunner) -> None:
        started.append(subprocess.Popen(
            [sys.executable, "-m", "hydro_bringup.cli", "switch", "--to", B, "--timeout", "20"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))

    def stop_once_switched(r: GraphRunner) -> None:
        if started and started[0].poll() is not None:
            r.request_stop()

    with GraphRunner(config, tmp_path / "bag", duration=4.0, context=ros_context,
                     standby=[B]) as runner:
        runner.at(100, switch)
        for k in range(200, runner.scenario.samples, 200):
            runner.at(k, stop_once_switched)
        result = runner.run()
    assert started, "not run"
    stdout, stderr = started[0].communicate(timeout=60)
    assert started[0].returncode == 0, stderr
    assert f"/{B} is active" in stdout and "deactivate" in stdout
    assert result.error is None and result.losses == [], result.status_line()
    assert result.status == "INTERRUPTED" and result.completed < result.samples
    # the valve followed the first controller, then B from a sample after the switch began
    # (a stopped run has no final reports: the recorded commands tell)
    commands = _commands(tmp_path / "bag", result.te)
    first_b = min(k for k, _, sender in commands if sender == f"/{B}")
    assert first_b > 100
    assert all(sender == f"/{CONTROLLER}" for k, _, sender in commands if k < first_b)
    assert all(sender == f"/{B}" for k, _, sender in commands if k > first_b)


def test_killing_the_controller_trips_the_watchdog_and_a_new_one_resumes(
    tmp_path: Path, own_domain_context: Any
) -> None:
    """Realtime, four processes: SIGKILL the active controller (once it commands the plant);
    the plant applies the fail-safe current within watchdog.timeout; a standby controller
    process, started with the rig (inactive, tracking the state), is activated once the plant
    has reported the trip, and takes over. Each step waits on the one before, none on a
    discovery or a guessed time: a controller process spawned after the kill took 1.5-3.5 s
    under load to be discovered and active and missed the end of the run about 1 time in 12;
    the standby's services answered before sample 0 (the runner releases the plant once every
    child's parameters are in), so the handover is two service round trips. A kill at a fixed
    sample could also come before the controller's start gate had opened under load (no
    command at all before it, 1 run in 12)."""
    te, timeout = 0.001, 0.05  # fig5 is full-state: the observer only runs beside (and its
    # Euler step diverges after a few seconds at 2 ms: the run cannot be longer than ~5 s)
    # x3_ref = 0, mid-stroke: under the fail-safe current the rod drifts at about 0.1 m/s
    # (measured), and the plant's trip WARN comes with its next periodic report
    # (DIAGNOSTICS_PERIOD_S = 1 s): the rod is ~0.1 m off then, a third of the way to the end
    # of the stroke
    params = {"Te": te, "u_max": 0.01, "watchdog.timeout": timeout,
              "watchdog.failsafe_current": 0.0, "x3_ref": 0.0}
    out = tmp_path / "bag"
    c = "hydro_controller_c"
    killed: list[int] = []  # the sample the kill came at
    switching: list[Any] = []

    def step(r: GraphRunner) -> None:
        """Kill the controller once it has commanded 200 samples (its start gate is open: the
        plant has matched it); activate the standby once the plant has reported (WARN) that
        its watchdog tripped after the kill, and 0.3 s of drift after the trip (the rod ~20 mm
        off)."""
        rec = r.recorder
        assert rec is not None
        if not killed:
            if rec.counts[topics.COMMAND] >= 200:
                killed.append(rec.newest_sample)
                r.kill(CONTROLLER)  # the trip 50 samples after its last command
            return
        report = rec.last_reports().get(PLANT, {})
        trips = [int(k) for k in report.get("watchdog_trip_samples", "").split()]
        if (not switching and trips and trips[-1] > killed[0] and "watchdog" in report["message"]
                and rec.newest_sample >= trips[-1] + 300):
            switching.append(r.switch_to(c))

    with GraphRunner(CONFIG / "fig5.yaml", out, duration=4.8, timing="realtime",
                     processes=True, params=params, context=own_domain_context,
                     log_dir=tmp_path / "logs", standby=[c]) as runner:
        for k in range(500, runner.scenario.samples, 20):
            runner.at(k, step)
        result = runner.run()
    assert result.error is None, result.error
    assert runner.exited.get(CONTROLLER) == -9
    # the dead controller is not asked (it would never answer): the standby is activated
    assert [(w.error, w.steps) for w in runner.switches] == [(None, [f"/{c} activate"])]
    plant = result.reports[PLANT]
    assert int(plant["watchdog_trips"]) >= 1 and int(plant["watchdog_recoveries"]) >= 1
    # the dead controller never said it stopped; the plant drops it once its node has left
    # the graph (its participant's lease, 4 s in config/fastdds_localhost.xml: about when this
    # run ends), and meanwhile it sends nothing
    assert f"/{c}" in plant["active_controllers"].split()
    commands = _commands(out, te)
    last_a = max(k for k, _, s in commands if s == f"/{CONTROLLER}")
    first_c = min(k for k, _, s in commands if s == f"/{c}")
    assert first_c > last_a
    # the trip: the first WARN of the plant that names the watchdog, after the last command
    trips = [s for s in _statuses(out) if s.hardware_id == PLANT and "watchdog" in s.message]
    assert trips, "the trip is not on /diagnostics"
    # every trip is kept, each at the sample the timeout ran out after the plant's last feed
    # (the sample due when the last fresh command arrived: last_a's however late under load,
    # or one of the few before it: the control path is best effort in realtime and a SIGKILL
    # can cut a message's delivery between its subscribers, so the recorder may hold a last
    # command or two the plant never got; one per period, in flight for up to the ~4 ms p99
    # command latency at 1 kHz of docs/performance.md). Seen once in 5 suites: 1004 < 1005.
    trip_samples = list(map(int, plant["watchdog_trip_samples"].split()))
    fed_samples = list(map(int, plant["watchdog_fed_samples"].split()))
    assert len(trip_samples) == len(fed_samples) == int(plant["watchdog_trips"])
    trip = next(i for i, k in enumerate(trip_samples) if k > last_a)
    trip_sample, fed = trip_samples[trip], fed_samples[trip]
    assert fed >= last_a - round(4e-3 / te), (fed, last_a)
    assert trip_sample - fed in (round(timeout / te), round(timeout / te) + 1)  # the timeout
    # the rod drifted off under the fail-safe current, and the new controller brings it back
    # within the tanh law's chattering band at Te = 1 ms (~2 mm; in ~0.2 s). Samples the
    # plant integrates unpublished under load widen the band for a while (6-9 mm at the end of
    # one run): the closest approach after the handover
    off = np.abs(result.x3 - result.x3_ref)
    assert off[(result.k > trip_sample) & (result.k < first_c)].max() > 0.01
    assert off[result.k > first_c].min() < 5e-3


def test_the_run_summary_shows_the_handover_and_the_refused_commands(tmp_path: Path) -> None:
    from hydro_bringup.cli import format_summary
    from hydro_bringup.running.graph import RunResult

    result = RunResult(CONFIG / "fig7.yaml", None, "lockstep", False, 10, 10, 1.0, 0.1, 2e-5,
                       0.2)
    result.reports = {
        PLANT: {"foreign_commands": "7", "rogue_publishers": "/rogue"},
        B: {"handover_sample": "2093", "handover_jump": "9.743e-06",
            "handover_law_step": "9.743e-06"},
    }
    text = format_summary(result)
    assert f"handover      {B} active from sample 2093: jump +0.009743 mA" in text
    assert "refused 7 commands of unannounced senders; rogue publishers: /rogue" in text
    quiet = format_summary(RunResult(CONFIG / "fig7.yaml", None, "lockstep", False, 10, 10, 1.0,
                                     0.1, 2e-5, 0.2))
    assert "handover" not in quiet and "arbitration" not in quiet
