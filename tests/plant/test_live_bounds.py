"""The values of the live-parameter attack, each refused at start and through a real
set_parameters call on a running plant (docs/safety.md, "Plausibility bounds"): the same bounds
at start and live, and the safety settings read-only while the run is live."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from hydro_bringup.closed_loop.strict import checked_scenario
from hydro_msgs_py.scenario import ScenarioError, load_params_file
from hydro_plant.node import PlantNode
from hydro_plant.params import ParameterError

from support.ros import wait_for

FIG2 = Path(__file__).resolve().parents[2] / "config" / "fig2.yaml"
# each value the attack used, and its non-finite and negative kin
ATTACK = [
    ("watchdog.failsafe_current", 1e6),
    ("watchdog.failsafe_current", -1e6),
    ("watchdog.failsafe_current", 1.5),
    ("watchdog.failsafe_current", math.nan),
    ("dk_l", 1e300),
    ("dk_l", -1e300),
    ("dk_l", math.inf),
    ("dk_l", 2e6),
    ("disturbance.value", 1e300),
    ("disturbance.value", -1e300),
    ("disturbance.value", math.nan),
    ("disturbance.value", 200.0),
    ("disturbance.amplitude", 1e300),
    ("disturbance.offset", -1e300),
    ("disturbance.values", [0.1, 1e300]),
]
IDS = [f"{n}={v}" for n, v in ATTACK]


def _plant(ros_context: Any, **params: Any) -> PlantNode:
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return PlantNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(FIG2)],
                     parameter_overrides=overrides)


@pytest.mark.parametrize(("name", "value"), ATTACK, ids=IDS)
def test_refused_at_start_by_the_node(name: str, value: Any, ros_context: Any) -> None:
    with pytest.raises(ParameterError) as err:
        _plant(ros_context, **{name: value})
    assert err.value.name.endswith(name.split(".")[-1]) or name in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(("name", "value"), ATTACK, ids=IDS)
def test_refused_at_start_by_hydro_run(name: str, value: Any) -> None:
    with pytest.raises((ParameterError, ScenarioError)) as err:
        checked_scenario(FIG2, load_params_file(FIG2), {name: value})
    assert "\n" not in str(err.value) and name.split(".")[-1] in str(err.value)


@pytest.mark.parametrize(("name", "value"), [ATTACK[0], ATTACK[4], ATTACK[8]],
                         ids=[IDS[0], IDS[4], IDS[8]])
def test_refused_at_start_by_the_node_process(name: str, value: float, tmp_path: Path) -> None:
    own = tmp_path / "attack.yaml"  # a later file's node section wins over fig2's
    own.write_text(f"hydro_plant:\n  ros__parameters:\n    {name}: {value!r}\n")
    done = subprocess.run(
        [sys.executable, "-m", "hydro_plant.node", "--ros-args", "--params-file", str(FIG2),
         "--params-file", str(own)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    [line] = done.stderr.splitlines()
    assert line.startswith(f"hydro_plant: parameter '{name}' = ") and "invalid" in line, line


def _live(ros_context: Any, ros_executor: Any, make_node: Any, **params: Any) -> tuple[
        PlantNode, AsyncParameterClient]:
    """A plant whose run is live (sample 0 published, waiting for its command) and a client
    of its parameter services in another node."""
    plant = _plant(ros_context, **{"expected_subscribers.position": 0, **params})
    ros_executor.add_node(plant)
    assert wait_for(lambda: plant.started, ros_executor, 5.0)
    client = AsyncParameterClient(make_node("attacker"), "/hydro_plant")
    assert wait_for(lambda: client.services_are_ready(), ros_executor, 10.0)
    return plant, client


def _set(client: AsyncParameterClient, ros_executor: Any, name: str, value: Any) -> Any:
    future = client.set_parameters([Parameter(name, value=value)])
    assert wait_for(future.done, ros_executor, 10.0)
    [result] = future.result().results
    return result


def test_refused_live_through_set_parameters(ros_context: Any, ros_executor: Any,
                                             make_node: Any) -> None:
    plant, client = _live(ros_context, ros_executor, make_node)
    try:
        before = dict(plant.params.values)
        safety, model = plant.safety, plant.plant
        for name, value in ATTACK:
            result = _set(client, ros_executor, name, value)
            assert not result.successful, (name, value)
            assert result.reason and "\n" not in result.reason, (name, result.reason)
        assert plant.params.values == before
        assert plant.safety is safety and plant.plant is model
        assert not plant.finished.done() and plant.k == 0
        # within the bounds a live change of the plant's uncertainty still goes through
        assert _set(client, ros_executor, "dk_l", 30000.0).successful
        assert plant.plant.dk_l == 30000.0
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


@pytest.mark.parametrize(("name", "value"), [("watchdog.failsafe_current", -0.001),
                                             ("watchdog.timeout", 0.0),
                                             ("watchdog.timeout", 10.0)])
def test_the_safety_settings_are_read_only_while_the_run_is_live(
        name: str, value: float, ros_context: Any, ros_executor: Any, make_node: Any) -> None:
    """Valid values too: a live run's watchdog is the one it started with."""
    plant, client = _live(ros_context, ros_executor, make_node)
    try:
        result = _set(client, ros_executor, name, value)
        assert not result.successful and "read-only while the run is live" in result.reason
        assert plant.safety.failsafe_current == 0.0 and plant.safety.watchdog_timeout == 0.05
    finally:
        ros_executor.remove_node(plant)
        plant.destroy_node()


def test_the_safety_settings_may_change_before_the_start(ros_context: Any) -> None:
    """Held by start.hold, the run is not live: a valid fail-safe current is taken."""
    plant = _plant(ros_context, **{"start.hold": True})
    try:
        [ok] = plant.set_parameters([Parameter("watchdog.failsafe_current", value=-0.001)])
        assert ok.successful and plant.safety.failsafe_current == -0.001
        [far] = plant.set_parameters([Parameter("watchdog.failsafe_current", value=1e6)])
        assert not far.successful and plant.safety.failsafe_current == -0.001
    finally:
        plant.destroy_node()


def test_the_fail_safe_current_stays_within_a_lower_rating(ros_context: Any) -> None:
    with pytest.raises(ParameterError, match=r"\[-0.01, 0.01\]"):
        _plant(ros_context, rated_current=0.01, **{"watchdog.failsafe_current": 0.02})
