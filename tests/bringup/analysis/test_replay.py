"""hydro replay: offline redrive reproduces a recording bit for bit; live replay delivers it.

Redrive: a bag recorded from a direct-engine run, redriven with the configuration that made
it, must give back the recorded estimate and command exactly (same cores, same inputs, same
order of operations as hydro_bringup.closed_loop.engine.simulate); a changed observer gain must
change the
estimate and leave every recorded plant message untouched (open loop: nothing is
re-simulated).

Live replay: each test has its own rclpy Context on the test domain, DDS on localhost; it
waits on conditions (matched subscription, received samples) with timeouts, never on sleep.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hydro_bringup.analysis import bagdata, engine_runs, replay
from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_msgs_py import bag, qos, topics

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / "config"
FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
DURATION = 0.005
PLANT_TOPICS = (topics.CLOCK, topics.POSITION, topics.PRESSURE_DIFFERENCE, topics.TRUTH)


def _bits(values: Any) -> Any:
    return np.asarray(values, dtype=np.float64).view(np.int64)


def _record(name: str, directory: Path) -> Path:
    scenario = Scenario.from_file(CONFIG / f"{name}.yaml", DURATION)
    path = directory / name
    engine_runs.write_engine_bag(path, scenario, simulate(scenario), CONFIG / f"{name}.yaml")
    return path


def _raw_by_topic(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    for m in bag.read_messages(path):
        out.setdefault(m.topic, []).append((m.log_time_ns, m.data))
    return out


# --- redrive ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["fig7", "fig2", "fig5"])
def test_redrive_with_the_recording_config_is_bit_for_bit(name: str, tmp_path: Path) -> None:
    """fig7: observer feedback, saturated valve; fig2: full-state feedback from the measured
    pressure and ideal-sensor velocity; fig5: the tanh law."""
    source = _record(name, tmp_path)
    out = tmp_path / "redriven"
    result = replay.redrive(source, CONFIG / f"{name}.yaml", out)
    recorded, new = bagdata.load_bag(source), bagdata.load_bag(out)
    assert new.samples == recorded.samples == round(DURATION / 2e-5)
    np.testing.assert_array_equal(_bits(new.z_hat), _bits(recorded.z_hat))
    np.testing.assert_array_equal(_bits(new.u_redrive), _bits(recorded.u))
    assert result.command_max_abs_difference == 0.0
    assert result.estimate_max_abs_difference == [0.0, 0.0, 0.0]
    assert result.warnings == ()
    # the recorded plant topics and command are copied byte for byte
    before, after = _raw_by_topic(source), _raw_by_topic(out)
    for topic in (*PLANT_TOPICS, topics.COMMAND):
        assert after.get(topic) == before.get(topic), topic
    assert len(after[bagdata.REDRIVE_COMMAND]) == recorded.samples
    assert new.config.origin.startswith("resolved parameters")


def test_redrive_of_a_graph_recording_is_bit_for_bit(tmp_path: Path) -> None:
    """fixtures/graph_fig7 was recorded by the ROS 2 graph (the nodes, DDS, the recorder):
    its estimates and commands are what the observer and controller cores compute on its own
    measurements. If the cores' numerics change on purpose, regenerate the fixture with
    scripts/make_fixture_bags.py."""
    source = FIXTURES / "graph_fig7"
    result = replay.redrive(source, CONFIG / "fig7.yaml", tmp_path / "out")
    recorded, new = bagdata.load_bag(source), bagdata.load_bag(tmp_path / "out")
    assert result.warnings == ()
    np.testing.assert_array_equal(_bits(new.z_hat), _bits(recorded.z_hat))
    np.testing.assert_array_equal(_bits(new.u_redrive), _bits(recorded.u))


def test_redrive_with_another_observer_changes_only_the_estimate(tmp_path: Path) -> None:
    source = _record("fig7", tmp_path)
    text = (CONFIG / "fig7.yaml").read_text().replace("    L3: 1.0\n", "    L3: 2.0\n")
    assert "L3: 2.0" in text
    other = tmp_path / "fig7_L3.yaml"
    other.write_text(text)
    out = tmp_path / "redriven"
    result = replay.redrive(source, other, out)
    recorded, new = bagdata.load_bag(source), bagdata.load_bag(out)
    assert result.warnings == ()  # the plant section is the recording's
    assert new.z_hat is not None and recorded.z_hat is not None
    assert not np.array_equal(new.z_hat[:, 2], recorded.z_hat[:, 2])
    assert result.command_max_abs_difference > 0.0
    # open loop: the plant did not move differently, and its input is still the recorded one
    np.testing.assert_array_equal(_bits(new.x[:, 1:]), _bits(recorded.x[:, 1:]))
    np.testing.assert_array_equal(_bits(new.u), _bits(recorded.u))
    assert new.config.value("hydro_observer", "L3") == 2.0


def test_redrive_with_another_controller_keeps_the_estimate(tmp_path: Path) -> None:
    """The observer advances with the RECORDED commands (what the plant received), not with
    the new controller's: a new gain changes the command and leaves the estimate exact."""
    source = _record("fig7", tmp_path)
    text = (CONFIG / "fig7.yaml").read_text().replace("      W3: 20.0\n", "      W3: 25.0\n")
    other = tmp_path / "fig7_W3.yaml"
    other.write_text(text)
    result = replay.redrive(source, other, tmp_path / "out")
    recorded, new = bagdata.load_bag(source), bagdata.load_bag(tmp_path / "out")
    np.testing.assert_array_equal(_bits(new.z_hat), _bits(recorded.z_hat))
    assert result.command_max_abs_difference > 0.0
    assert new.u_redrive is not None and recorded.u is not None
    assert not np.array_equal(new.u_redrive, recorded.u)


def test_redrive_warns_when_the_plant_section_differs(tmp_path: Path) -> None:
    source = _record("fig7", tmp_path)
    other = tmp_path / "fig7_umax.yaml"
    other.write_text((CONFIG / "fig7.yaml").read_text().replace("u_max: 0.01", "u_max: 0.02"))
    result = replay.redrive(source, other, tmp_path / "out")
    assert len(result.warnings) == 1 and "u_max" in result.warnings[0]


def test_full_state_redrive_needs_the_state_sensors(tmp_path: Path) -> None:
    """fig7 records the position only; fig6's full-state controller needs x1 and x2."""
    source = _record("fig7", tmp_path)
    with pytest.raises(bagdata.DataError, match="pressure difference"):
        replay.redrive(source, CONFIG / "fig6.yaml", tmp_path / "out")


def test_redrive_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "redriven"
    rc = replay.main(
        [str(FIXTURES / "fig7_observer"), "--redrive", str(CONFIG / "fig7.yaml"), "--out", str(out)]
    )
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "max |command - recorded| = 0 A" in captured.out
    assert (out / "metadata.yaml").is_file()
    rc = replay.main([str(FIXTURES / "fig7_observer"), "--redrive", str(CONFIG / "fig7.yaml")])
    err = capsys.readouterr().err
    assert (
        rc == 2 and err.strip() == "hydro replay: error: --redrive needs --out DIR for the new bag"
    )


# --- live replay -----------------------------------------------------------------------------


class Receiver:
    """A node subscribed to some topics with the recorder's QoS, counting what arrives."""

    def __init__(self, context: Any, wanted: tuple[str, ...]) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from hydro_bringup.analysis.replay import message_class

        self.node = rclpy.create_node("replay_receiver", context=context)
        self.received: dict[str, list[Any]] = {t: [] for t in wanted}
        for topic in wanted:
            self.node.create_subscription(
                message_class(topics.MESSAGE_TYPES[topic]),
                topic,
                self.received[topic].append,
                qos.recording_qos(topic, qos.LOCKSTEP),
            )
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def spin_until(self, done: Any, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if done():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return bool(done())

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def _replay_in_thread(**kwargs: Any) -> tuple[threading.Thread, dict[str, Any]]:
    result: dict[str, Any] = {}

    def target() -> None:
        try:
            result["sent"] = replay.replay(**kwargs)
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            result["error"] = exc

    thread = threading.Thread(target=target)
    thread.start()
    return thread, result


def test_replay_publishes_every_recorded_message(ros_context: Any) -> None:
    source = FIXTURES / "fig7_observer"
    samples = bagdata.load_bag(source).samples
    wanted = (topics.POSITION, topics.TRUTH, topics.COMMAND)
    receiver = Receiver(ros_context, wanted)
    try:
        thread, result = _replay_in_thread(
            directory=source,
            wanted=wanted,
            rate=0.0,
            context=ros_context,
            wait_for_subscribers=10.0,
        )
        complete = receiver.spin_until(
            lambda: (
                not thread.is_alive() and all(len(v) >= samples for v in receiver.received.values())
            ),
            timeout=20.0,
        )
        thread.join(timeout=10.0)
        assert "error" not in result, result.get("error")
        assert result["sent"] == len(wanted) * samples
        assert complete, {t: len(v) for t, v in receiver.received.items()}
        position = receiver.received[topics.POSITION]
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in position]
        assert stamps == [k * 20_000 for k in range(samples)]
        recorded = bagdata.load_bag(source)
        np.testing.assert_array_equal(
            _bits([m.effort[0] for m in receiver.received[topics.COMMAND]]), _bits(recorded.u)
        )
    finally:
        receiver.close()


def test_replay_paces_by_sample_time(ros_context: Any, tmp_path: Path) -> None:
    """At rate R the replay of a bag spanning T of sample time takes at least T / R."""
    source = FIXTURES / "fig2_full_state"
    run = bagdata.load_bag(source)
    span = float(run.t[-1] - run.t[0])  # 0.01998 s
    rate = 0.1
    started = time.monotonic()
    sent = replay.replay(source, [topics.CLOCK], rate=rate, context=ros_context)
    elapsed = time.monotonic() - started
    assert sent == run.samples
    assert span / rate <= elapsed < span / rate + 2.0


def test_replay_command_line_process(ros_context: Any) -> None:
    """``python -m hydro_bringup.analysis.replay`` in its own process, found over localhost DDS."""
    source = FIXTURES / "fig7_observer"
    samples = bagdata.load_bag(source).samples
    receiver = Receiver(ros_context, (topics.POSITION,))
    env = dict(os.environ)
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)  # the command sets LOCALHOST itself
    env["PYTHONPATH"] = os.pathsep.join(
        str(ROOT / p)
        for p in (
            "hydro_plant",
            "hydro_controller",
            "hydro_observer",
            "hydro_msgs_py",
            "hydro_node_common",
            "hydro_bringup",
        )
    )
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hydro_bringup.analysis.replay",
            str(source),
            "--topics",
            topics.POSITION,
            "--rate",
            "0",
            "--wait-for-subscribers",
            "15",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        done = receiver.spin_until(
            lambda: len(receiver.received[topics.POSITION]) >= samples, timeout=30.0
        )
        out, err = process.communicate(timeout=20.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
        receiver.close()
    assert process.returncode == 0, err
    assert f"replayed {samples} messages" in out
    assert done, len(receiver.received[topics.POSITION])


def test_replay_rejects_unknown_topics(ros_context: Any) -> None:
    with pytest.raises(bagdata.DataError, match="/no/such/topic"):
        replay.replay(FIXTURES / "fig7_observer", ["/no/such/topic"], context=ros_context)


def test_lockstep_replay_waits_for_each_answer(ros_context: Any) -> None:
    """--step-on: the next sample goes out only after the answer to the previous one, so a
    responder with a history of ONE sample still sees every sample, in order, none skipped."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from hydro_msgs_py import convert

    source = FIXTURES / "graph_fig7"
    samples = bagdata.load_bag(source).samples
    te_ns = 20_000
    receiver = Receiver(ros_context, ())
    seen: list[int] = []
    answer = receiver.node.create_publisher(
        JointState, topics.COMMAND, qos.qos_for(topics.COMMAND, qos.LOCKSTEP)
    )

    def respond(msg: Any) -> None:
        k, _, _ = convert.read_position(msg, te_ns)
        seen.append(k)
        answer.publish(convert.command_msg(k, te_ns, 0.0))

    one = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    receiver.node.create_subscription(JointState, topics.POSITION, respond, one)
    try:
        thread, result = _replay_in_thread(
            directory=source,
            wanted=[topics.POSITION],
            rate=0.0,
            context=ros_context,
            wait_for_subscribers=10.0,
            step_on=topics.COMMAND,
            step_timeout=10.0,
        )
        receiver.spin_until(lambda: not thread.is_alive(), timeout=30.0)
        thread.join(timeout=10.0)
        assert "error" not in result, result.get("error")
        assert result["sent"] == samples
        assert seen == list(range(samples))
    finally:
        receiver.close()
