"""Direct-engine runs where the analysis takes bags: an engine Trajectory as the
:class:`~hydro_bringup.analysis.bagdata.RunData` a recording gives (:func:`from_trajectory`,
:func:`run_engine`), and written as the bag the graph would record (:func:`write_engine_bag`,
with the schema's metadata records, hydro_msgs_py.bag.run_records)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import cast

import numpy as np

from hydro_bringup.analysis.bagdata import Array, DataError, RunConfig, RunData
from hydro_bringup.analysis.run_config import GUARD_COUNTS
from hydro_bringup.closed_loop.engine import Trajectory
from hydro_bringup.closed_loop.scenario import PLANT, Scenario
from hydro_msgs_py import bag, convert, qos, topics
from hydro_msgs_py.bag.run_records import (
    CONFIG_RECORD,
    PARAMS_RECORD,
    ConfigRecord,
    SummaryRecord,
    encode,
    encode_json,
    write_summary,
)


def _single(array: Array, name: str) -> Array:
    if array.ndim > 2 or (name != "u" and array.ndim != 2):
        raise DataError(f"a batch trajectory ({name} of shape {array.shape}): pick one run first")
    return np.asarray(array, dtype=np.float64)


def config_of_scenario(
    scenario: Scenario, text: str | None = None, origin: str = "engine"
) -> RunConfig:
    per_node = {f"/{node}": dict(params) for node, params in scenario.params.items()}
    return RunConfig(per_node, text, origin)


def summary_of(traj: Trajectory) -> SummaryRecord:
    return SummaryRecord(
        samples=int(traj.t.size),
        plant_guards=int(traj.plant_guards),
        observer_guards=int(traj.observer_guards),
        controller_guards=int(traj.controller_guards),
        saturated_samples=int(traj.saturated),
        diverged_at=int(traj.diverged_at),
    )


def from_trajectory(
    traj: Trajectory,
    scenario: Scenario,
    name: str = "engine",
    source: str = "direct engine",
    config_text: str | None = None,
) -> RunData:
    """The arrays of an engine run, laid out as bagdata.load_bag lays out its recording."""
    if np.ndim(traj.plant_guards) != 0:
        raise DataError("a batch trajectory: pick one run first")
    x = _single(traj.x, "x")
    z = _single(traj.z_hat, "z_hat")
    u = np.asarray(traj.u, dtype=np.float64)
    plant_p = scenario.params[PLANT]
    ideal = bool(plant_p.get("ideal_state_sensor", False))
    pressure = bool(plant_p.get("publish_pressure", False)) or ideal
    summary = cast(dict[str, int], dict(summary_of(traj)))  # every field an int
    config = dataclasses.replace(config_of_scenario(scenario, config_text), summary=summary)
    return RunData(
        name=name,
        source=source,
        te=scenario.te,
        t=np.asarray(traj.t, dtype=np.float64),
        x=x,
        y=x[:, 2].copy(),
        y_velocity=x[:, 1].copy() if ideal else None,
        pressure=x[:, 0].copy() if pressure else None,
        z_hat=z,
        u=u,
        u_redrive=None,
        x3_ref=float(scenario.controller.x3_ref),
        u_max=float(scenario.plant.u_max),
        S=float(scenario.plant.servo.S),
        config=config,
        guards={k: v for k, v in summary.items() if k in GUARD_COUNTS},
        saturated_samples=int(traj.saturated),
        missing={},
        notes=(f"configuration: {source}",),
        has_truth=bool(plant_p.get("publish_truth", True)),
    )


def run_engine(
    config_path: str | Path, duration: float | None = None, name: str | None = None
) -> RunData:
    """Run the direct engine for a parameter file and return its RunData."""
    from hydro_bringup.closed_loop.engine import simulate
    from hydro_bringup.closed_loop.strict import load_scenario

    path = Path(config_path)
    scenario = load_scenario(path, duration)  # as strict as hydro run
    traj = simulate(scenario)
    return from_trajectory(
        traj, scenario, name or path.stem, f"direct engine, {path}", path.read_text("utf-8")
    )


def write_engine_bag(
    directory: str | Path,
    scenario: Scenario,
    traj: Trajectory,
    config_path: str | Path | None = None,
    compression: str | None = None,
) -> Path:
    """Record an engine run as the graph would: the topics the plant's parameters enable.

    Per sample k, in causal order: /clock, position (with velocity for an ideal state
    sensor), pressure difference (publish_pressure or ideal_state_sensor), truth
    (publish_truth), estimate, command. Log time = t_k plus the message's place in that order,
    in ns, so that log-time order is the causal order. Stores the configuration and the guard
    counts as the schema's metadata records (hydro_msgs_py.bag.run_records).
    """
    x = _single(traj.x, "x")
    z = _single(traj.z_hat, "z_hat")
    u = np.asarray(traj.u, dtype=np.float64)
    te_ns = convert.period_ns(scenario.te)
    plant_p = scenario.params[PLANT]
    timing = str(plant_p.get("timing", qos.LOCKSTEP))
    timing = timing if timing in qos.TIMINGS else qos.LOCKSTEP
    ideal = bool(plant_p.get("ideal_state_sensor", False))
    with_pressure = bool(plant_p.get("publish_pressure", False)) or ideal
    with_truth = bool(plant_p.get("publish_truth", True))
    S = float(scenario.plant.servo.S)
    order = [topics.CLOCK, topics.POSITION]
    if with_pressure:
        order.append(topics.PRESSURE_DIFFERENCE)
    if with_truth:
        order.append(topics.TRUTH)
    order += [topics.ESTIMATE, topics.COMMAND]
    text = Path(config_path).read_text("utf-8") if config_path is not None else None
    with bag.BagWriter(directory, compression=compression) as writer:
        for topic in order:
            writer.add_topic(topic, topics.MESSAGE_TYPES[topic], [qos.qos_for(topic, timing)])
        writer.add_metadata(CONFIG_RECORD, encode(ConfigRecord(
            config_file=str(config_path) if config_path is not None else "",
            config_text=text or "",
            source="direct engine (hydro_bringup.analysis.engine_runs.write_engine_bag)",
            duration=scenario.duration)))
        writer.add_metadata(PARAMS_RECORD, encode_json(
            {node: dict(params) for node, params in scenario.params.items()}))
        write_summary(writer, summary_of(traj))
        for k in range(u.size):
            x1, x2, x3 = (float(v) for v in x[k])
            messages = {
                topics.CLOCK: convert.clock_msg(k, te_ns),
                topics.POSITION: convert.position_msg(k, te_ns, x3, x2 if ideal else None),
                topics.PRESSURE_DIFFERENCE: convert.pressure_msg(k, te_ns, x1),
                topics.TRUTH: convert.truth_msg(k, te_ns, x[k], S),
                topics.ESTIMATE: convert.estimate_msg(k, te_ns, z[k]),
                topics.COMMAND: convert.command_msg(k, te_ns, float(u[k])),
            }
            for i, topic in enumerate(order):
                writer.write(topic, bag.serialize(messages[topic]), k * te_ns + i)
    return Path(directory)
