"""The plant node: lockstep handshake, robustness to bad commands, parameters, start-up errors.

A probe node plays the controller: it receives the plant's samples and answers (or not) with
commands. Expected states come from the core (hydro_plant.model) called as engine.simulate
calls it: saturate, then step [t_k, t_k + Te].
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from hydro_msgs_py import convert, topics
from hydro_msgs_py.qos import LOCKSTEP, qos_for
from hydro_msgs_py.scenario import load_params_file, params_for
from hydro_plant.model import initial_state, plant_from_params
from hydro_plant.node import PlantNode

from support.ros import announce_controller, wait_for

ROOT = Path(__file__).resolve().parents[2]
FIG2 = ROOT / "config" / "fig2.yaml"  # no valve saturation, ideal state sensor
TE = 2e-5
TE_NS = convert.period_ns(TE)


class Probe:
    """Receives position and truth from the plant and publishes commands to it."""

    def __init__(self, make_node: Any) -> None:
        self.node = make_node("probe")
        self.positions: dict[int, tuple[float, float | None]] = {}
        self.truth: dict[int, tuple[float, float, float]] = {}
        self.announcement = announce_controller(self.node)
        self.pub = self.node.create_publisher(JointState, topics.COMMAND,
                                              qos_for(topics.COMMAND, LOCKSTEP))
        self.node.create_subscription(JointState, topics.POSITION, self._position,
                                      qos_for(topics.POSITION, LOCKSTEP))
        self.node.create_subscription(JointState, topics.TRUTH, self._truth,
                                      qos_for(topics.TRUTH, LOCKSTEP))

    def _position(self, msg: JointState) -> None:
        k, x3, x2 = convert.read_position(msg, TE_NS)
        self.positions[k] = (x3, x2)

    def _truth(self, msg: JointState) -> None:
        k, *values = convert.read_truth(msg, TE_NS)
        self.truth[k] = (values[0], values[1], values[2])

    def command(self, k: int, u: float, names: tuple[str, ...] = ("servo_valve",)) -> None:
        msg = convert.command_msg(k, TE_NS, u)
        msg.name = list(names)
        self.pub.publish(msg)


def _plant(ros_context: Any, samples: int, **params: Any) -> PlantNode:
    overrides = [Parameter("duration", value=samples * TE),
                 Parameter("expected_subscribers.position", value=1),  # the probe
                 Parameter("expected_subscribers.truth", value=1), *(
                     Parameter(k, value=v) for k, v in params.items())]
    return PlantNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(FIG2)],
                     parameter_overrides=overrides)


def _core_states(us: list[float]) -> list[np.ndarray]:
    """x_0 .. x_n under the commands us, from the core as engine.simulate calls it."""
    params = params_for("hydro_plant", load_params_file(FIG2))
    plant, x = plant_from_params(params), initial_state(params)
    states = [x]
    for k, u in enumerate(us):
        x, _ = plant.step(x, plant.saturate(u)[0], k * TE, TE)
        states.append(x)
    return states


def test_lockstep_handshake_counts_bad_commands_and_holds_the_last_good_one(
    ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    plant = _plant(ros_context, samples=4)
    ros_executor.add_node(plant)
    try:
        probe = Probe(make_node)
        assert wait_for(lambda: 0 in probe.positions, ros_executor, 5.0)
        counts = plant.counters.counts

        probe.command(0, 0.001, names=("valve",))  # wrong joint name: counted, no crash
        assert wait_for(lambda: counts["bad_messages"] == 1, ros_executor, 2.0)
        probe.command(5, 0.001)  # a sample the plant has not measured: outside the stamp
        # window, refused before the arbitration (never an impersonation, never applied)
        assert wait_for(lambda: counts["future_commands"] == 1, ros_executor, 2.0)
        assert plant.k == 0 and 1 not in probe.positions
        assert plant.intake.report()["future_senders"].endswith(":1")

        probe.command(0, 0.002)
        assert wait_for(lambda: 1 in probe.positions, ros_executor, 2.0)
        probe.command(1, math.nan)  # rejected, never integrated: 0.002 is held
        assert wait_for(lambda: 2 in probe.positions, ros_executor, 2.0)
        assert counts["rejected_commands"] == 1
        probe.command(2, -0.003)
        assert wait_for(lambda: 3 in probe.positions, ros_executor, 2.0)
        probe.command(3, 0.004)
        assert wait_for(lambda: plant.finished.done(), ros_executor, 2.0)
        assert wait_for(lambda: len(probe.truth) == 4, ros_executor, 2.0)

        states = _core_states([0.002, 0.002, -0.003, 0.004])
        for k in range(4):
            x3, x2 = probe.positions[k]
            assert (x3, x2) == (states[k][2], states[k][1])  # bit for bit
            assert probe.truth[k] == (states[k][2], states[k][1], 1.5e-3 * states[k][0])
        np.testing.assert_array_equal(plant.x, states[4])
        assert sorted(probe.positions) == [0, 1, 2, 3]  # nothing after the last sample
        assert plant.exit_code == 0
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_a_non_finite_state_stops_the_run_and_is_never_published(
    ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    # no parameter within the bounds overflows the state (docs/safety.md): the integrator does
    plant = _plant(ros_context, samples=10)
    plant.stepper = SimpleNamespace(step=lambda *_: (math.inf, 0.0, 0.0, 0))
    ros_executor.add_node(plant)
    try:
        probe = Probe(make_node)
        assert wait_for(lambda: 0 in probe.positions, ros_executor, 5.0)
        probe.command(0, 0.001)
        assert wait_for(lambda: plant.finished.done(), ros_executor, 2.0)
        assert plant.diverged_at == 1 and plant.exit_code == 1
        assert "not finite" in plant.diagnostics.message
        wait_for(lambda: 1 in probe.positions, ros_executor, 0.2)
        assert sorted(probe.positions) == [0]
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_an_absurd_current_is_integrated_at_the_rated_current_and_counted(
    ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    plant = _plant(ros_context, samples=3)
    ros_executor.add_node(plant)
    try:
        probe = Probe(make_node)
        for k, u in enumerate((1e300, -1e6, 0.002)):
            assert wait_for(lambda k=k: k in probe.positions, ros_executor, 5.0)
            probe.command(k, u)
        assert wait_for(lambda: plant.finished.done(), ros_executor, 2.0)
        assert plant.exit_code == 0 and plant.counters.counts["over_rated_commands"] == 2
        np.testing.assert_array_equal(plant.x, _core_states([1.0, -1.0, 0.002])[3])
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_the_rod_beyond_the_stroke_stops_the_run(
    ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    plant = _plant(ros_context, samples=10, initial_state=[0.0, 10.0, 0.2999])
    ros_executor.add_node(plant)
    try:
        probe = Probe(make_node)
        assert wait_for(lambda: 0 in probe.positions, ros_executor, 5.0)
        probe.command(0, 0.0)  # 10 m/s for 20 us: 0.2 mm, past the 0.3 m half stroke
        assert wait_for(lambda: plant.finished.done(), ros_executor, 2.0)
        assert plant.diverged_at == 1 and plant.exit_code == 1
        assert "stroke" in plant.diagnostics.message
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_parameters_are_declared_with_descriptors_and_validated_live(ros_context: Any) -> None:
    plant = _plant(ros_context, samples=2)
    try:
        assert not plant.has_parameter("variant")  # the file's other nodes' parameters
        assert not plant.has_parameter("L1")
        te = plant.describe_parameter("Te")
        assert te.read_only and te.floating_point_range[0].from_value == 0.0
        assert plant.describe_parameter("substeps").integer_range[0].to_value == 1000
        assert "one of" in plant.describe_parameter("disturbance.kind").additional_constraints

        [ok] = plant.set_parameters([Parameter("dk_l", value=10000.0)])
        assert ok.successful and plant.plant.dk_l == 10000.0
        [bad] = plant.set_parameters([Parameter("dk_l", value=-2e5)])
        assert not bad.successful and "dk_l" in bad.reason and plant.plant.dk_l == 10000.0
        [kind] = plant.set_parameters([Parameter("disturbance.kind", value="ramp")])
        assert not kind.successful and "one of" in kind.reason
        [ro] = plant.set_parameters([Parameter("Te", value=1e-4)])
        assert not ro.successful and plant.te == TE
    finally:
        plant.destroy_node()


def _run_node(module: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", module, "--ros-args", *args],
                          capture_output=True, text=True, timeout=30)


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (["-p", "Te:=-1.0"],
         "hydro_plant: parameter 'Te' = -1.0 is invalid: allowed a finite number > 0"),
        (["-p", "substeps:=2.5"],
         "hydro_plant: parameter 'substeps' = 2.5 is invalid: allowed an integer in [1, 1000], "
         "as an integer"),
        (["-p", "dk_l:=-200000.0"],  # a node section of a file would win over a -p
         "hydro_plant: parameter 'dk_l' = -200000.0 is invalid: allowed a finite number in "
         "(-model.kl, 10 model.kl] = (-125000, 1.25e+06]"),
    ],
)
def test_a_bad_parameter_exits_2_with_one_line(args: list[str], line: str) -> None:
    done = _run_node("hydro_plant.node", *args)
    assert done.returncode == 2
    assert done.stderr.strip() == line


def test_a_bad_parameter_file_exits_2_naming_the_key(tmp_path: Path) -> None:
    config = tmp_path / "bad.yaml"
    config.write_text(FIG2.read_text().replace("u_max: 0.0", "u_max: -0.5"))
    done = _run_node("hydro_plant.node", "--params-file", str(config))
    assert (done.returncode, done.stderr.strip()) == (
        2, "hydro_plant: parameter 'u_max' = -0.5 is invalid: allowed a finite number >= 0")
    config.write_text("hydro_plant:\n  ros__parameters:\n    Te: [1\n")
    done = _run_node("hydro_plant.node", "--params-file", str(config))
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    assert done.stderr.startswith(f"hydro_plant: {config}: not valid YAML")
