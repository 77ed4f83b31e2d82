"""The controller node: u_k = law.command(...) for the sample it answers, never the truth.

The expected current is the core law called as engine.simulate calls it: with the observer's
estimate and the measured y (observer feedback), or with the measured [x1, x2, x3] and x3
(full-state feedback).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import FluidPressure, JointState

from hydro_controller.laws import LinearSMC, make_controller
from hydro_controller.node import ControllerNode
from hydro_msgs_py import cdr, convert, topics
from hydro_msgs_py.qos import LOCKSTEP, qos_for
from hydro_msgs_py.scenario import load_params_file, params_for

from support.ros import wait_for

ROOT = Path(__file__).resolve().parents[2]
TE = 2e-5
TE_NS = convert.period_ns(TE)


def _controller(ros_context: Any, name: str, **params: Any) -> ControllerNode:
    params = {"expected_subscribers.command": 1, **params}  # the probe
    return ControllerNode(
        context=ros_context,
        cli_args=["--ros-args", "--params-file", str(ROOT / "config" / f"{name}.yaml")],
        parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


@pytest.mark.parametrize("name", ["fig7", "fig2"])  # observer feedback, full-state feedback
def test_commands_are_the_law_s_and_the_truth_is_not_subscribed(
    name: str, ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    node = _controller(ros_context, name)
    ros_executor.add_node(node)
    try:
        subscribed = {s.topic_name for s in node.subscriptions}
        assert topics.TRUTH not in subscribed
        probe = make_node("probe")
        got: dict[int, float] = {}

        def on_command(msg: JointState) -> None:
            k, u = convert.read_command(msg, TE_NS)
            got[k] = u

        probe.create_subscription(JointState, topics.COMMAND, on_command,
                                  qos_for(topics.COMMAND, LOCKSTEP))
        pos = probe.create_publisher(JointState, topics.POSITION,
                                     qos_for(topics.POSITION, LOCKSTEP))
        full = name == "fig2"
        if full:
            assert topics.PRESSURE_DIFFERENCE in subscribed and topics.ESTIMATE not in subscribed
            other = probe.create_publisher(FluidPressure, topics.PRESSURE_DIFFERENCE,
                                           qos_for(topics.PRESSURE_DIFFERENCE, LOCKSTEP))
        else:
            assert topics.ESTIMATE in subscribed
            other = probe.create_publisher(JointState, topics.ESTIMATE,
                                           qos_for(topics.ESTIMATE, LOCKSTEP))
        assert wait_for(lambda: pos.get_subscription_count() == 1
                        and other.get_subscription_count() == 1 and node.gate.poll(),
                        ros_executor, 5.0)
        states = [np.array([1e5, 0.01, 0.001]), np.array([-2e5, 0.02, 0.002])]
        bad = convert.estimate_msg(0, TE_NS, states[0]) if not full else \
            convert.position_msg(0, TE_NS, 0.001)  # full state: no velocity is bad too
        if not full:
            bad.name = ["rod", "pressure"]
        (other if not full else pos).publish(bad)
        for k, x in enumerate(states):
            if full:
                other.publish(convert.pressure_msg(k, TE_NS, x[0]))
                pos.publish(convert.position_msg(k, TE_NS, x[2], x[1]))
            else:
                other.publish(convert.estimate_msg(k, TE_NS, x))
                pos.publish(convert.position_msg(k, TE_NS, x[2] + 1e-4))
        assert wait_for(lambda: len(got) == 2, ros_executor, 5.0)
        assert node.counters.counts["bad_messages"] == 1
        law = make_controller(params_for("hydro_controller",
                                         load_params_file(ROOT / "config" / f"{name}.yaml")))
        for k, x in enumerate(states):
            y = x[2] if full else x[2] + 1e-4
            assert got[k] == float(law.command(x, y)[0])  # bit for bit
    finally:
        ros_executor.remove_node(node)
        node.destroy_node()


def test_violated_gain_conditions_are_reported_and_the_law_switches_live(
    ros_context: Any
) -> None:
    node = _controller(ros_context, "fig7", **{"variant": "nested_smc", "nested_smc.W2": 0.05})
    try:
        violated = [c for c in node.conditions if not c.holds]
        assert [c.statement for c in violated] == ["W2 > d_max"]  # 0.05 < d_max = 0.1
        assert node._report()["violated_conditions"] == 1
        [ok] = node.set_parameters([Parameter("variant", value="linear_smc")])
        assert ok.successful and isinstance(node.law, LinearSMC)
        [bad] = node.set_parameters([Parameter("linear_smc.W", value=-1.0)])
        assert not bad.successful and "linear_smc.W" in bad.reason
        # a new step, live, is a position the rod can reach: fig7's stroke is +-0.3 m
        [far] = node.set_parameters([Parameter("x3_ref", value=5.0)])
        assert not far.successful and "within the stroke" in far.reason
        assert node.law.x3_ref == 0.2
        [near] = node.set_parameters([Parameter("x3_ref", value=-0.25)])
        assert near.successful and node.law.x3_ref == -0.25
        [ro] = node.set_parameters([Parameter("state_source", value="full_state")])
        assert not ro.successful and node.state_source == "observer"
    finally:
        node.destroy_node()


def test_an_unknown_variant_exits_2_with_one_line() -> None:
    done = subprocess.run([sys.executable, "-m", "hydro_controller.node", "--ros-args", "-p",
                           "variant:=pid"], capture_output=True, text=True, timeout=30)
    assert done.returncode == 2
    assert done.stderr.strip() == (
        "hydro_controller: parameter 'variant' = 'pid' is invalid: allowed one of "
        "['linear_smc', 'second_order_smc', 'nested_smc', 'nested_smc_tanh']")


@pytest.mark.parametrize("name", ["fig7", "fig2"])  # observer feedback, full-state feedback
def test_an_estimate_handed_over_in_process_is_an_input_only_on_observer_feedback(
    name: str, ros_context: Any
) -> None:
    """The paired process hands the observer's estimates to the controller as it publishes
    them (take_estimate). On full-state feedback (fig2; fig5's observer beside the loop) the
    pressure holds the estimate's place among the inputs of a sample: taking the estimate
    there made a sample's state a tuple where a pressure was ('float() argument ... not
    tuple', fig5 paired at 1 kHz, sample 4779)."""
    node = _controller(ros_context, name)
    try:
        te_ns = convert.period_ns(float(node.te))
        node.take_estimate(cdr.estimate_cdr(3, te_ns, 1.0e6, 0.01, 0.1))
        assert (3 in node.first) is (name == "fig7")
    finally:
        node.destroy_node()
