"""The example controller examples/pi_servo_controller: its law alone, the law on fig7's plant in
the direct engine, its node in-process (answers while active, with the sample's stamp and its
name), and that it needs nothing of hydro-rig's own packages.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib.util
import math
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from test_dependencies import required_key

from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_msgs_py import convert, topics
from hydro_msgs_py.qos import LOCKSTEP, qos_for
from pi_servo_controller.law import PARAMETERS, PiServoLaw, checked
from pi_servo_controller.node import PiServoNode

from support.ros import wait_for, wait_for_matched

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "examples" / "pi_servo_controller"
TE = 2e-5
TE_NS = convert.period_ns(TE)


# --- the law ---------------------------------------------------------------------------


def law(**params: float) -> PiServoLaw:
    return PiServoLaw({"x3_ref": 0.2, "kp": 0.0, "ki": 0.0, "kv": 0.0, "u_max": 1.0, **params},
                      TE)


def test_each_term_of_the_law() -> None:
    assert law(kp=0.5).command(0, 0.15, 0.0, 0.0, 0.0) == 0.5 * (0.2 - 0.15)
    assert law(kv=0.01).command(0, 0.2, 0.0, 0.3, 0.0) == -0.01 * 0.3
    pi = law(ki=10.0)
    first = pi.command(0, 0.1, 0.0, 0.0, 0.0)
    second = pi.command(1, 0.1, 0.0, 0.0, 0.0)
    assert first == 10.0 * (TE * 0.1)
    assert second == 10.0 * (TE * 0.1 + TE * 0.1)


def test_the_command_is_clamped_and_the_integral_does_not_wind_up() -> None:
    limited = law(kp=1.0, ki=100.0, u_max=0.01)
    for k in range(1000):  # e = 0.2 m: kp e alone is 20 times the limit
        assert limited.command(k, 0.0, 0.0, 0.0, 0.0) == 0.01
    assert limited.state == [0.0]  # held while saturated
    # past the reference: the command turns at once (a wound-up integral would hold it up)
    e = 0.2 - (0.2 + 1e-3)
    assert limited.command(1000, 0.2 + 1e-3, 0.0, 0.0, 0.0) == 1.0 * e + 100.0 * (TE * e)
    free = law(ki=100.0, u_max=0.01)
    free.command(0, 0.0, 0.0, 0.0, 0.0)
    assert free.state == [TE * 0.2]  # within the limit it integrates


def test_parameters_defaults_and_one_line_errors() -> None:
    assert checked({}, TE) == [*PARAMETERS.values(), TE]
    assert checked({"kp": 1.0, "Te": 5.0, "other": 3.0}, TE)[1] == 1.0  # other names ignored
    for bad, name in [({"kp": -1.0}, "kp"), ({"u_max": 0.0}, "u_max"),
                      ({"ki": math.nan}, "ki"), ({"kv": "x"}, "kv")]:
        with pytest.raises(ValueError, match=f"^{name} = ") as info:
            PiServoLaw(bad, TE)  # type: ignore[arg-type]
        assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match="^Te = "):
        PiServoLaw({}, 0.0)


def test_the_plugin_interface() -> None:
    """The entry point, the class attributes and command's signature of docs/controllers.md."""
    (found,) = [e for e in entry_points(group="hydro_rig.laws") if e.name == "pi_servo"]
    assert found.value == "pi_servo_controller.law:PiServoLaw"
    cls = found.load()
    assert cls is PiServoLaw and cls.NODE_NAME == "pi_servo_controller"
    assert all(isinstance(v, float) for v in cls.PARAMETERS.values())
    assert set(cls.PARAMETERS) == {"x3_ref", "kp", "ki", "kv", "u_max"}
    assert isinstance(cls(dict(cls.PARAMETERS), TE).command(0, 0.0, 0.0, 0.0, 0.0), float)


@pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba not installed")
def test_compiled_step_gives_the_same_commands_bit_for_bit() -> None:
    rng = np.random.default_rng(7)
    params = {"kp": 0.4, "ki": 20.0, "kv": 0.006, "u_max": 0.01}
    python, compiled = PiServoLaw(params, TE), PiServoLaw(params, TE)
    step, state, values = compiled.compiled()
    assert state.dtype == values.dtype == np.float64
    for k in range(2000):
        y, z2 = 0.2 + 0.02 * rng.standard_normal(), rng.standard_normal()
        assert step(state, values, k, y, 1e7, z2, y) == python.command(k, y, 1e7, z2, y)
    assert state[0] == python.state[0]


class EngineLaw:
    """PiServoLaw in the direct engine's controller seat (command(z~, y) -> (u, guard))."""

    def __init__(self, te: float) -> None:
        self.law = PiServoLaw({}, te)
        self.k = 0

    def command(self, z: Any, y: Any) -> tuple[float, int]:
        u = self.law.command(self.k, float(y), float(z[0]), float(z[1]), float(z[2]))
        self.k += 1
        return u, 0


def test_the_default_gains_settle_fig7_within_its_run() -> None:
    """fig7's plant and observer (d = 0.1 m/s, dk_l = 25000 N/m, Te = 20 us, 0.5 s), the law in
    the controller's place: the rod reaches 0.2 m, stays in the stroke, ends within 1 mm."""
    scenario = Scenario.from_file(ROOT / "config" / "fig7.yaml")
    assert scenario.duration == 0.5 and scenario.te == TE
    run = simulate(dataclasses.replace(scenario, controller=EngineLaw(scenario.te)),
                   compiled=False)
    x3 = run.x[:, 2]
    assert int(run.diverged_at) == -1
    assert np.abs(x3).max() < 0.25
    assert abs(0.2 - float(run.x_final[2])) < 1e-3
    assert np.abs(0.2 - x3[int(0.9 * len(x3)):]).max() < 2e-3  # the last 50 ms
    assert np.abs(run.u).max() <= PARAMETERS["u_max"]


# --- the package -----------------------------------------------------------------------


def example_imports() -> set[str]:
    names: set[str] = set()
    for path in [*PACKAGE.glob("pi_servo_controller/*.py"), *PACKAGE.glob("launch/*.py")]:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n != "__future__"}


def test_the_example_uses_no_hydro_package_and_declares_its_imports() -> None:
    imports = example_imports() - {"pi_servo_controller"}
    assert "rclpy" in imports  # the scan works
    assert not [n for n in imports if n.startswith("hydro")]
    root = ET.parse(PACKAGE / "package.xml").getroot()
    assert root.get("format") == "3"
    declared = {str(e.text).strip() for e in root.iter("exec_depend")}
    optional = {"numba", "numpy"}  # compiled() only, where numba is importable
    needed = {required_key("pi_servo_controller", m)[0] for m in imports - optional}
    assert needed <= declared, sorted(needed - declared)


# --- the node --------------------------------------------------------------------------


@pytest.fixture
def controller(ros_context: Any, ros_executor: Any) -> Iterator[PiServoNode]:
    node = PiServoNode(context=ros_context, cli_args=[
        "--ros-args", "--params-file", str(ROOT / "config" / "fig7.yaml"),
        "--params-file", str(PACKAGE / "config" / "pi_servo.yaml"),
        "-p", "expected_subscribers.command:=1"])  # the probe
    ros_executor.add_node(node)
    try:
        yield node
    finally:
        ros_executor.remove_node(node)
        node.destroy_node()


class Probe:
    """The rig's side: publishes position and estimate, records the commands."""

    def __init__(self, make_node: Any, executor: Any) -> None:
        self.node = make_node("probe")
        self.executor = executor
        self.commands: list[JointState] = []
        profile = qos_for(topics.POSITION, LOCKSTEP)
        self.node.create_subscription(JointState, topics.COMMAND, self.commands.append, profile)
        self.position = self.node.create_publisher(JointState, topics.POSITION, profile)
        self.estimate = self.node.create_publisher(JointState, topics.ESTIMATE, profile)

    def connected(self, controller: PiServoNode) -> None:
        assert wait_for_matched(self.position, 1, self.executor, 10.0)
        assert wait_for_matched(self.estimate, 1, self.executor, 10.0)
        assert wait_for(controller.release, self.executor, 10.0)

    def sample(self, k: int, y: float, z: list[float]) -> None:
        self.position.publish(convert.position_msg(k, TE_NS, y))
        self.estimate.publish(convert.estimate_msg(k, TE_NS, z))


def test_unconfigured_it_subscribes_to_nothing(controller: PiServoNode) -> None:
    topics_now = {s.topic_name for s in controller.subscriptions}
    assert topics.POSITION not in topics_now and topics.ESTIMATE not in topics_now
    assert controller.get_parameter("Te").value == TE  # from the scenario's '/**'
    assert controller.get_parameter("kp").value == 0.4  # from config/pi_servo.yaml


def test_active_it_answers_each_pair_with_its_stamp_and_name(
    controller: PiServoNode, make_node: Any, ros_executor: Any
) -> None:
    from rclpy.lifecycle import TransitionCallbackReturn

    assert controller.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert controller.trigger_activate() == TransitionCallbackReturn.SUCCESS
    probe = Probe(make_node, ros_executor)
    probe.connected(controller)
    expected = PiServoLaw({"kp": 0.4, "ki": 20.0, "kv": 0.006, "u_max": 0.01}, TE)
    pairs = [(3, 0.01, [1e6, 0.5, 0.02]), (4, 0.0102, [1.1e6, 0.48, 0.0203])]
    for k, y, z in pairs:
        probe.sample(k, y, z)
    assert wait_for(lambda: len(probe.commands) >= 2, ros_executor, 10.0)
    for msg, (k, y, z) in zip(probe.commands, pairs, strict=True):
        assert convert.sample_index(msg.header.stamp, TE_NS) == k
        assert msg.header.frame_id == "/pi_servo_controller"
        assert list(msg.name) == ["servo_valve"]
        assert convert.read_command(msg, TE_NS)[1] == expected.command(k, y, *z)


def test_inactive_it_answers_nothing(
    controller: PiServoNode, make_node: Any, ros_executor: Any
) -> None:
    """Configured but inactive: sample 5 gets no command; once active, sample 6 does (the
    commands come in order on one reliable topic, so sample 5's would be first)."""
    controller.trigger_configure()
    probe = Probe(make_node, ros_executor)
    probe.connected(controller)
    probe.sample(5, 0.01, [1e6, 0.5, 0.02])
    assert wait_for(lambda: controller.passed_inactive == 1, ros_executor, 10.0)
    controller.trigger_activate()
    probe.sample(6, 0.011, [1e6, 0.5, 0.021])
    assert wait_for(lambda: len(probe.commands) >= 1, ros_executor, 10.0)
    assert [convert.sample_index(m.header.stamp, TE_NS) for m in probe.commands] == [6]
    controller.trigger_deactivate()
    probe.sample(7, 0.012, [1e6, 0.5, 0.022])
    assert wait_for(lambda: controller.passed_inactive == 2, ros_executor, 10.0)
    controller.trigger_activate()
    probe.sample(8, 0.013, [1e6, 0.5, 0.023])
    assert wait_for(lambda: len(probe.commands) >= 2, ros_executor, 10.0)
    assert [convert.sample_index(m.header.stamp, TE_NS) for m in probe.commands] == [6, 8]


def test_a_bad_parameter_ends_the_node_with_one_line(ros_context: Any) -> None:
    with pytest.raises(ValueError, match="^u_max = -1.0: expected a number > 0"):
        PiServoNode(context=ros_context, parameter_overrides=[Parameter("u_max", value=-1.0)])


@pytest.mark.parametrize("argument", ["Te:=-1.0", "kp:=1", "timing:=fast"])
def test_the_console_script_refuses_a_bad_parameter(argument: str) -> None:
    import subprocess

    result = subprocess.run(["pi_servo_controller_node", "--ros-args", "-p", argument],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and argument.split(":=")[0] in lines[0], result.stderr
