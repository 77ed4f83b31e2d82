"""Namespaced rigs side by side: no cross-talk, and each the same run as a rig without one.

Three rigs run at once in one process, on one rclpy Context (one DDS participant, so every
topic of one rig would reach the others if the names collided): one without a namespace and two
under /rig1 and /rig2. Lockstep is deterministic, so each namespaced bag must hold the plain
rig's messages byte for byte under its own names, and nothing of the others.
"""

from __future__ import annotations

import threading
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rcl_interfaces.msg import ParameterEvent
from rclpy.serialization import deserialize_message

from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_bringup.running.graph import GraphRunner, RunResult
from hydro_msgs_py import cdr, topics
from hydro_msgs_py.scenario import load_params_file, under_namespace

CONFIG = Path(__file__).resolve().parents[3] / "config" / "fig7.yaml"
DURATION = 0.005
NAMESPACES = ("", "/rig1", "/rig2")


def _raw(directory: Path) -> dict[str, list[bytes]]:
    """topic -> the CDR bytes of its messages, in log-time order."""
    out: dict[str, list[bytes]] = defaultdict(list)
    for path in sorted(directory.glob("*.mcap")):
        with path.open("rb") as stream:
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=True):
                out[channel.topic].append(message.data)
    return out


def _bag(tmp_path: Path, namespace: str) -> Path:
    return tmp_path / (namespace.strip("/") or "plain")


def _bits(values: Any) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).view(np.int64)


def test_namespaced_rigs_run_side_by_side_without_cross_talk(
    tmp_path: Path, ros_context: Any
) -> None:
    runners = [GraphRunner(CONFIG, _bag(tmp_path, ns), duration=DURATION,
                           context=ros_context, namespace=ns) for ns in NAMESPACES]
    results: dict[str, RunResult] = {}
    try:
        for runner in runners:
            runner.start()
        threads = [threading.Thread(target=lambda r=r: results.__setitem__(r.namespace, r.run()))
                   for r in runners]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(timeout=120)
    finally:
        for runner in runners:
            runner.close()
    assert set(results) == set(NAMESPACES)
    for result in results.values():
        assert result.ok, (result.namespace, result.error)

    scenario = Scenario.from_file(CONFIG, DURATION)
    traj, n = simulate(scenario), scenario.samples
    plain, bags = results[""], {ns: _raw(_bag(tmp_path, ns)) for ns in NAMESPACES}
    np.testing.assert_array_equal(_bits(plain.x3), _bits(traj.x[:n, 2]))
    np.testing.assert_array_equal(_bits(plain.u), _bits(traj.u[:n]))
    rig_topics = [t for t in topics.ALL_TOPICS if t in bags[""]]
    assert len(rig_topics) >= 5
    for ns in NAMESPACES[1:]:
        result, recorded = results[ns], bags[ns]
        assert result.namespace == ns
        for series in ("k", "x3", "u"):
            np.testing.assert_array_equal(getattr(result, series), getattr(plain, series))
        # only its own names: the rig topics and /diagnostics under ns, the global events
        # (which this process's nodes sent before the recorders subscribed: maybe none)
        own = {topics.namespaced(t, ns)
               for t in (*rig_topics, topics.DIAGNOSTICS, topics.CONTROLLER_STATE)}
        assert own <= set(recorded) <= own | {"/parameter_events"}
        for topic in rig_topics:
            got, want = recorded[topics.namespaced(topic, ns)], bags[""][topic]
            if topic == topics.CLOCK:  # best effort: may drop one, never another rig's
                assert set(got) <= set(want)
            elif topic == topics.COMMAND:  # the same commands, each naming its sender
                te_ns = round(scenario.te * 1e9)
                assert [cdr.read_command(d, te_ns) for d in got] == [
                    (f"{ns}/hydro_controller", *cdr.read_command(d, te_ns)[1:])  # type: ignore[index]
                    for d in want]
            else:
                assert got == want, topic
        nodes = {deserialize_message(data, ParameterEvent).node
                 for data in recorded.get("/parameter_events", [])}
        assert all(node.startswith(f"{ns}/") for node in nodes), nodes
    plain_nodes = {deserialize_message(data, ParameterEvent).node
                   for data in bags[""].get("/parameter_events", [])}
    assert all(node.count("/") == 1 for node in plain_nodes), plain_nodes


def test_parameter_file_sections_move_under_the_namespace() -> None:
    moved = under_namespace(load_params_file(CONFIG), "/rig1")
    assert "/**" in moved and "/rig1/hydro_plant" in moved and "/hydro_plant" not in moved
    assert under_namespace({"/**/hydro_plant": {"a": 1}, "/*": {"b": 2}}, "/r") == {
        "/**/hydro_plant": {"a": 1}, "/r/*": {"b": 2}}


@pytest.mark.parametrize(("given", "expected"), [("", ""), ("/", ""), ("rig1", "/rig1"),
                                                 ("/a/b/", "/a/b")])
def test_namespace_forms(given: str, expected: str) -> None:
    assert topics.check_namespace(given) == expected


@pytest.mark.parametrize("bad", ["/1rig", "/a b", "/a//b", "/rig-1"])
def test_malformed_namespaces_are_refused(bad: str) -> None:
    with pytest.raises(ValueError, match="namespace"):
        topics.check_namespace(bad)


def test_the_namespace_alone_moves_a_node() -> None:
    """The rig's nodes name their topics relative, so `-r __ns:=/rig1` is all it takes."""
    assert topics.namespace_arguments("") == []
    assert topics.namespace_arguments("/rig1") == ["-r", "__ns:=/rig1"]
    for topic in topics.RIG_TOPICS:
        assert topics.relative(topic) == topic.removeprefix("/")
    assert topics.relative("/parameter_events") == "/parameter_events"
