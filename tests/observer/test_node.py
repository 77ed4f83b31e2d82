"""The observer node: buffers by stamp, and estimates exactly as engine.simulate does.

z~_k = obs.estimate(state_k, y_k) with state_k = obs.advance(state_{k-1}, u_{k-1}, y_{k-1}, Te),
whatever order position and command messages arrive in (each topic in order, as DDS delivers
one writer's samples). A sample the plant's sensor dropped (no measurement, no command) is
stepped over on the held y and u, as the engine does.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from hydro_msgs_py import convert, topics
from hydro_msgs_py.qos import LOCKSTEP, qos_for
from hydro_msgs_py.scenario import load_params_file, params_for
from hydro_observer.node import ObserverNode
from hydro_observer.smo import observer_from_params
from hydro_plant.model import initial_state

from support.ros import announce_controller, wait_for

ROOT = Path(__file__).resolve().parents[2]
FIG7 = ROOT / "config" / "fig7.yaml"  # gated observer, z3(0) = -0.1 m
TE = 2e-5
TE_NS = convert.period_ns(TE)


def test_estimates_match_the_core_whatever_the_arrival_order(
    ros_context: Any, ros_executor: Any, make_node: Any
) -> None:
    observer = ObserverNode(context=ros_context,
                            cli_args=["--ros-args", "--params-file", str(FIG7)],
                            parameter_overrides=[Parameter("duration", value=5 * TE)])
    ros_executor.add_node(observer)
    try:
        probe = make_node("probe")
        announce_controller(probe)
        got: dict[int, np.ndarray] = {}

        def on_estimate(msg: JointState) -> None:
            k, zhat = convert.read_estimate(msg, TE_NS)
            got[k] = zhat

        probe.create_subscription(JointState, topics.ESTIMATE, on_estimate,
                                  qos_for(topics.ESTIMATE, LOCKSTEP))
        pos = probe.create_publisher(JointState, topics.POSITION, qos_for(topics.POSITION,
                                                                          LOCKSTEP))
        cmd = probe.create_publisher(JointState, topics.COMMAND, qos_for(topics.COMMAND,
                                                                         LOCKSTEP))
        assert wait_for(lambda: pos.get_subscription_count() == 1
                        and cmd.get_subscription_count() == 1
                        and observer.gate.poll()  # and the controller confirmed (lifecycle)
                        and observer.arbitration.arbiter.active() == ("/hydro_controller",),
                        ros_executor, 5.0)
        ys = [0.0, 1e-5, float("nan"), 6e-5, 1e-4]  # sample 2: dropped by the sensor
        us = [0.004, 0.006, float("nan"), -0.002, 0.001]
        bad = convert.position_msg(0, TE_NS, 0.0)
        bad.name = ["piston"]
        pos.publish(bad)  # wrong joint name: counted, ignored
        # across topics scrambled: a command before its sample's measurement, a measurement
        # before the previous command; sample 2 never comes
        for topic, k in [("u", 0), ("y", 0), ("y", 1), ("u", 1), ("y", 3), ("y", 4), ("u", 3)]:
            if topic == "y":
                pos.publish(convert.position_msg(k, TE_NS, ys[k]))
            else:
                cmd.publish(convert.command_msg(k, TE_NS, us[k]))
        assert wait_for(lambda: len(got) == 4, ros_executor, 5.0)
        assert observer.counters.counts["bad_messages"] == 1
        assert observer.counters.counts["skipped_samples"] == 1
        assert sorted(got) == [0, 1, 3, 4]

        params = params_for("hydro_observer", load_params_file(FIG7))
        obs = observer_from_params(params)
        state = obs.start(initial_state(params))
        y_held, u_held = 0.0, 0.0
        for k in range(5):  # engine.simulate's loop, sample 2 dropped
            if k != 2:
                np.testing.assert_array_equal(got[k], obs.estimate(state, ys[k]))  # bit for bit
                y_held, u_held = ys[k], us[k]
            state, _ = obs.advance(state, u_held, y_held, TE)
    finally:
        ros_executor.remove_node(observer)
        observer.destroy_node()


def test_a_bad_gain_exits_2_with_one_line() -> None:
    done = subprocess.run([sys.executable, "-m", "hydro_observer.node", "--ros-args", "-p",
                           "L1:=-1.0"], capture_output=True, text=True, timeout=30)
    assert done.returncode == 2
    assert done.stderr.strip() == (
        "hydro_observer: parameter 'L1' = -1.0 is invalid: allowed a finite number > 0")
