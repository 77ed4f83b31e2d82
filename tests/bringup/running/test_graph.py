"""The ROS 2 graph (hydro_bringup.running.graph) against the direct engine, sample for sample.

Lockstep is deterministic and the nodes call the same cores in the same order as
engine.simulate, with x1 travelling in Pa (topics.py): so what the graph publishes must equal
the engine's trajectory bit for bit, in one process and in three. Everything is compared from
the bag the run wrote (decoded with hydro_msgs_py.bag and the contract's readers), not from
the nodes' memory. Each test has its own rclpy Context on the test run's domain (conftest).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hydro_bringup.closed_loop.engine import Trajectory, simulate
from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT, Scenario
from hydro_bringup.running.graph import RECORDER, GraphRunner, run_graph
from hydro_msgs_py import bag, convert, topics

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / "config"


def _bits(values: Any) -> np.ndarray:
    """float64 values as their bit patterns: equal arrays of these are bit-for-bit equal."""
    return np.asarray(values, dtype=np.float64).view(np.int64)


def _read_bag(directory: Path, te: float) -> dict[str, dict[int, Any]]:
    """topic -> sample k -> what the contract's reader gives for that message."""
    te_ns = convert.period_ns(te)
    readers: dict[str, Callable[[Any], tuple[Any, ...]]] = {
        topics.POSITION: lambda m: convert.read_position(m, te_ns),
        topics.TRUTH: lambda m: convert.read_truth(m, te_ns),
        topics.ESTIMATE: lambda m: convert.read_estimate(m, te_ns),
        topics.COMMAND: lambda m: convert.read_command(m, te_ns),
        topics.PRESSURE_DIFFERENCE: lambda m: convert.read_pressure(m, te_ns),
    }
    out: dict[str, dict[int, Any]] = {t: {} for t in [*readers, topics.CLOCK]}
    for m in bag.read_messages(directory, topics=topics.ALL_TOPICS):
        if m.topic == topics.CLOCK:
            k = convert.sample_index(m.message.clock, te_ns)
            out[m.topic][k] = k
            continue
        row = readers[m.topic](m.message)
        k = int(row[0])
        assert k not in out[m.topic], f"{m.topic}: sample {k} recorded twice"
        out[m.topic][k] = list(row[1:])
    return out


def _rows(by_k: dict[int, Any], n: int) -> list[Any]:
    assert sorted(by_k) == list(range(n)), "samples missing or extra"
    return [by_k[k] for k in range(n)]


def assert_bag_is_the_engine(directory: Path, scenario: Scenario, traj: Trajectory,
                             n: int | None = None) -> None:
    """Every recorded sample equals the engine's, bit for bit: truth (x3, x2, S*x1), the
    measured position, the pressure, the estimate z~ and the command u."""
    n = scenario.samples if n is None else n
    got = _read_bag(directory, scenario.te)
    x, S = traj.x[:n], float(scenario.plant.servo.S)
    truth = np.array(_rows(got[topics.TRUTH], n))
    np.testing.assert_array_equal(_bits(truth[:, 0]), _bits(x[:, 2]))
    np.testing.assert_array_equal(_bits(truth[:, 1]), _bits(x[:, 1]))
    np.testing.assert_array_equal(_bits(truth[:, 2]), _bits(S * x[:, 0]))
    position = _rows(got[topics.POSITION], n)
    np.testing.assert_array_equal(_bits([p[0] for p in position]), _bits(x[:, 2]))
    if got[topics.PRESSURE_DIFFERENCE]:
        pressure = _rows(got[topics.PRESSURE_DIFFERENCE], n)
        np.testing.assert_array_equal(_bits([p[0] for p in pressure]), _bits(x[:, 0]))
    estimate = np.array([e[0] for e in _rows(got[topics.ESTIMATE], n)])
    np.testing.assert_array_equal(_bits(estimate), _bits(traj.z_hat[:n]))
    command = [c[0] for c in _rows(got[topics.COMMAND], n)]
    np.testing.assert_array_equal(_bits(command), _bits(traj.u[:n]))
    assert len(got[topics.CLOCK]) <= n  # best effort: may drop, never invents


@pytest.mark.parametrize(
    ("name", "duration"),
    [("fig7", 0.01), ("fig2", 0.01)]  # observer feedback + saturation; full-state feedback
    + [(name, 0.004) for name in ("fig3", "fig4", "fig5", "fig6", "fig6_as_printed",
                                  "fig7_as_printed")],  # the other laws and variants, briefly
)
def test_in_process_lockstep_is_the_engine_bit_for_bit(
    name: str, duration: float, tmp_path: Path, ros_context: Any
) -> None:
    config = CONFIG / f"{name}.yaml"
    scenario = Scenario.from_file(config, duration)
    result = run_graph(config, tmp_path / "bag", duration=duration, context=ros_context)
    assert result.ok, result.error
    assert result.completed == scenario.samples == round(duration / 2e-5)
    assert result.loops_per_s > 0
    assert_bag_is_the_engine(tmp_path / "bag", scenario, simulate(scenario))
    # the counters the nodes reported are the engine's
    traj = simulate(scenario)
    assert result.counter(PLANT, "saturated") == int(traj.saturated)
    assert result.counter(PLANT, "guards") == int(traj.plant_guards)
    assert result.counter(OBSERVER, "guards") == int(traj.observer_guards)
    assert result.counter(CONTROLLER, "guards") == int(traj.controller_guards)
    for counter in ("stale_commands", "rejected_commands", "bad_messages"):
        assert result.counter(PLANT, counter) == 0


def test_the_bag_holds_every_node_s_resolved_parameters_and_the_config(
    tmp_path: Path, ros_context: Any
) -> None:
    config = CONFIG / "fig7.yaml"
    run_graph(config, tmp_path / "bag", duration=0.002, context=ros_context)
    records = bag.read_metadata(tmp_path / "bag")
    for node in (PLANT, OBSERVER, CONTROLLER):
        params = {k: json.loads(v) for k, v in records[f"parameters/{node}"].items()}
        assert params["Te"] == 2e-5 and params["duration"] == 0.002
    assert json.loads(records[f"parameters/{PLANT}"]["u_max"]) == 0.01
    assert json.loads(records[f"parameters/{CONTROLLER}"]["variant"]) == "nested_smc_tanh"
    assert records["hydro_summary"]["completed"] == "100"
    from mcap.reader import make_reader

    with (tmp_path / "bag" / "bag_0.mcap").open("rb") as stream:
        attachments = list(make_reader(stream).iter_attachments())
    assert [a.name for a in attachments] == ["fig7.yaml"]
    assert attachments[0].data == config.read_bytes()


@pytest.mark.parametrize("name", ["fig7", "fig2"])
def test_no_observer_or_controller_subscribes_to_the_truth(name: str, ros_context: Any) -> None:
    """The truth is recorded, never fed back; nobody subscribes to it in one
    process (the recorder takes it in-process: rig.plan.TAPPED), only the recorder across
    processes (test_three_processes_are_the_engine_bit_for_bit)."""
    with GraphRunner(CONFIG / f"{name}.yaml", duration=0.001, context=ros_context) as graph:
        graph.start()
        assert graph.spin_until(lambda: bool(graph.subscribers_of(topics.POSITION)), 5.0)
        assert graph.subscribers_of(topics.TRUTH) == []
        assert RECORDER not in graph.subscribers_of(topics.POSITION)
        assert RECORDER in graph.subscribers_of(topics.COMMAND)
        for node in (graph.nodes[OBSERVER], graph.nodes[CONTROLLER]):
            subscribed = {s.topic_name for s in node.subscriptions}
            assert topics.TRUTH not in subscribed and topics.POSITION in subscribed
        assert graph.run().ok


@pytest.mark.parametrize("paired", [False, True], ids=["three", "paired"])
def test_three_processes_are_the_engine_bit_for_bit(
    tmp_path: Path, own_domain_context: Any, paired: bool
) -> None:
    """Plant, observer and controller as three OS processes (or the observer and the
    controller paired in one, running.observer_controller): the same samples, bit for bit."""
    config, duration = CONFIG / "fig7.yaml", 0.004
    scenario = Scenario.from_file(config, duration)
    with GraphRunner(config, tmp_path / "bag", duration=duration, processes=True,
                     paired=paired, context=own_domain_context,
                     log_dir=tmp_path / "log") as graph:
        result = graph.run()
        assert graph.subscribers_of(topics.TRUTH) == [RECORDER]
        # paired: the controller takes the observer's estimate in-process, not over DDS
        assert (graph.subscribers_of(topics.ESTIMATE) == [RECORDER]) is paired
        pids = [c.pid for c in graph.children.values()]
        assert (graph.children[OBSERVER] is graph.children[CONTROLLER]) is paired
    assert len(set(pids)) == 3 - paired
    assert result.ok, result.error
    assert result.completed == scenario.samples == 200
    assert set(result.parameters) == {PLANT, OBSERVER, CONTROLLER}
    assert result.parameters[PLANT]["expected_subscribers.position"] == 3
    assert_bag_is_the_engine(tmp_path / "bag", scenario, simulate(scenario))
    for pid in pids:  # every child was stopped and reaped: no orphans
        assert not Path(f"/proc/{pid}").exists()


def test_a_diverging_plant_stops_the_run_at_the_engine_s_sample(
    tmp_path: Path, ros_context: Any
) -> None:
    """A near-massless rod (plant only) is thrown beyond the stroke at once (before, RK4 blew
    up at sample 11): the engine flags diverged_at = 1; the graph stops there with an error and
    never publishes a sample beyond the physical limits."""
    text = (CONFIG / "fig2.yaml").read_text()
    config = tmp_path / "diverge.yaml"
    config.write_text(text.replace("hydro_plant:\n  ros__parameters:\n",
                                   "hydro_plant:\n  ros__parameters:\n"
                                   "    model: {m: 1.0e-06, m0: 1.0e-06}\n"))
    scenario = Scenario.from_file(config, 0.01)
    traj = simulate(scenario)
    assert traj.diverged_at == 1
    result = run_graph(config, tmp_path / "bag", duration=0.01, context=ros_context)
    assert result.diverged_at == 1 and not result.ok
    assert result.completed == 1
    assert_bag_is_the_engine(tmp_path / "bag", scenario, traj, n=1)


def test_realtime_mode_steps_on_the_wall_clock(tmp_path: Path, ros_context: Any) -> None:
    """Realtime (best effort, zero-order hold): the run ends after its samples and reports its
    late/missing counters; what it records is finite and stamped on the sample grid."""
    result = run_graph(CONFIG / "fig7.yaml", tmp_path / "bag", duration=0.1, timing="realtime",
                       params={"Te": 0.005}, context=ros_context)
    assert result.error is None and result.diverged_at < 0
    assert result.samples == 20
    report = result.reports[PLANT]
    assert report["timing"] == "realtime" and report["sample"] == "20"
    assert {"late_commands", "missing_commands", "overruns"} <= set(report)
    assert 0 < result.completed <= 20 and np.all(np.isfinite(result.u))
    assert topics.CLOCK not in result.counts  # /clock is lockstep only


FAULTS = ("    faults: {seed: 1, bias: 1.0e-04, noise_std: 1.0e-05, quantization: 1.0e-06, "
          "delay_samples: 2, drop_probability: 0.2, coil_open_at: 0.006, "
          "pressure_noise_std: 1000.0}\n")


@pytest.mark.parametrize("name", ["fig7", "fig2"])
def test_faults_act_in_the_graph_as_in_the_engine(
    name: str, tmp_path: Path, ros_context: Any
) -> None:
    """Every sensor fault and the coil fault (hydro_plant.faults): the plant publishes what the
    sensor chain gives, nothing for a dropped sample (about 20 %), holds the command over it
    and opens the coil at 6 ms; the observer steps over dropped samples on the held y and u.
    Truth, measurements, estimates and commands equal the engine's bit for bit."""
    from hydro_plant.faults import SensorChain

    config = tmp_path / f"{name}_faults.yaml"
    config.write_text((CONFIG / f"{name}.yaml").read_text().replace(
        "hydro_plant:\n  ros__parameters:\n", "hydro_plant:\n  ros__parameters:\n" + FAULTS))
    scenario = Scenario.from_file(config, 0.01)
    assert scenario.faults.sensor_active and scenario.faults.actuator_active
    traj = simulate(scenario)
    sensor = SensorChain(scenario.faults)
    measured = [sensor.measure(k, float(traj.x[k, 2]), float(traj.x[k, 0]))
                for k in range(scenario.samples)]
    fresh = [k for k, m in enumerate(measured) if m is not None]
    published = [m for m in measured if m is not None]
    assert 0 in fresh and 60 < scenario.samples - len(fresh) < 140

    result = run_graph(config, tmp_path / "bag", duration=0.01, context=ros_context)
    assert result.ok, result.error
    assert result.counter(PLANT, "dropped_samples") == scenario.samples - len(fresh)
    # each fault is named on /diagnostics, and the bag holds those reports
    report = result.reports[PLANT]
    for fault in ("bias=0.0001 m", "noise_std=1e-05 m", "quantization=1e-06 m",
                  "delay=2 samples", "drop_probability=0.2", "coil_open_at=0.006 s"):
        assert fault in report["faults"], fault
    assert report["coil_open"] == "True"
    recorded = [{kv.key: kv.value for kv in s.values}
                for m in bag.read_messages(tmp_path / "bag", topics=[topics.DIAGNOSTICS])
                for s in m.message.status if s.hardware_id == PLANT]
    assert recorded and recorded[-1]["faults"] == report["faults"]
    got = _read_bag(tmp_path / "bag", scenario.te)
    truth = np.array(_rows(got[topics.TRUTH], scenario.samples))
    np.testing.assert_array_equal(_bits(truth[:, 0]), _bits(traj.x[:, 2]))
    np.testing.assert_array_equal(_bits(truth[:, 2]), _bits(scenario.plant.servo.S
                                                            * traj.x[:, 0]))
    for topic in (topics.POSITION, topics.ESTIMATE, topics.COMMAND):
        assert sorted(got[topic]) == fresh, topic
    np.testing.assert_array_equal(_bits([got[topics.POSITION][k][0] for k in fresh]),
                                  _bits([m.position for m in published]))
    if name == "fig2":
        np.testing.assert_array_equal(
            _bits([got[topics.PRESSURE_DIFFERENCE][k][0] for k in fresh]),
            _bits([m.pressure for m in published]))
    np.testing.assert_array_equal(_bits([got[topics.ESTIMATE][k][0] for k in fresh]),
                                  _bits(traj.z_hat[fresh]))
    np.testing.assert_array_equal(_bits([got[topics.COMMAND][k][0] for k in fresh]),
                                  _bits(traj.u[fresh]))


@pytest.mark.parametrize(
    "msg",
    [
        convert.truth_msg(7, 20000, [1.5e6, -0.25, 0.125], 1.5e-3),
        convert.position_msg(123456, 20000, 0.2),
        convert.position_msg(3, 20000, 0.2, -1e-3),
        convert.estimate_msg(2**20, 20000, [1e5, 2e-2, 3e-3]),
        convert.command_msg(99, 20000, -0.0123),
    ],
)
def test_the_recorder_reads_joint_states_from_cdr_as_rclpy_does(msg: Any) -> None:
    """cdr.joint_state_cdr (no message objects) against rclpy's own deserializer."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    from hydro_msgs_py.cdr import joint_state_cdr

    data = serialize_message(msg)
    back = deserialize_message(data, JointState)
    stamp, names, position, velocity, effort = joint_state_cdr(data)
    assert stamp == back.header.stamp.sec * 10**9 + back.header.stamp.nanosec
    assert names == tuple(back.name)
    assert position == tuple(back.position) and velocity == tuple(back.velocity)
    assert effort == tuple(back.effort)
