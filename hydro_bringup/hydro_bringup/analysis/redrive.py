"""``hydro replay BAG --redrive CONFIG --out DIR``: a recorded run offline through new cores.

Open loop: the recorded measurements and commands go through CONFIG's observer and controller
into a new bag; the plant is not re-simulated. What that means: docs/analysis.md, "Redrive".
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hydro_bringup.analysis.bagdata import (
    REDRIVE_COMMAND,
    DataError,
    RunData,
    check_bag,
    load_bag,
)
from hydro_bringup.closed_loop.scenario import PLANT, Scenario
from hydro_bringup.closed_loop.strict import load_scenario
from hydro_msgs_py import bag, convert, qos, topics
from hydro_msgs_py.bag.run_records import (
    CONFIG_RECORD,
    PARAMS_RECORD,
    REDRIVE_RECORD,
    ConfigRecord,
    RedriveRecord,
    SummaryRecord,
    encode,
    encode_json,
    write_summary,
)


def sample_time_ns(message: bag.BagMessage) -> int:
    """Sample time of a message: header.stamp, or Clock.clock, else its log time [ns]."""
    decoded = message.message
    stamp = getattr(getattr(decoded, "header", None), "stamp", None)
    if stamp is None:
        stamp = getattr(decoded, "clock", None)
    if stamp is None:
        return message.log_time_ns
    return int(stamp.sec) * convert.NS_PER_S + int(stamp.nanosec)


def bag_topics(path: Path) -> dict[str, str]:
    """Topic -> type name of a bag (DataError naming ``hydro repair`` if unreadable)."""
    try:
        return bag.read_topics(path)
    except bag.BagError as exc:
        raise DataError(str(exc)) from None


@dataclass(frozen=True)
class RedriveResult:
    """What a redrive wrote and how its outputs compare with the recording."""

    out: Path
    samples: int
    estimate_max_abs_difference: list[float]  # per component [z~1 Pa, z~2 m/s, z3 m]; NaN if none
    command_max_abs_difference: float  # |u_redrive - u_recorded|, NaN if not recorded
    observer_guards: int
    controller_guards: int
    warnings: tuple[str, ...]


def _finite_column(values: Any, what: str, path: Path) -> Any:
    if values is None:
        raise DataError(f"{path}: the redrive needs {what}, which the bag does not hold")
    missing = np.flatnonzero(~np.isfinite(values))
    if missing.size:
        raise DataError(
            f"{path}: {what} lacks {missing.size} samples (first k = {missing[0]}); "
            "a redrive needs every sample"
        )
    return values


def redrive_arrays(
    scenario: Scenario,
    y: Any,
    u_recorded: Any,
    pressure: Any = None,
    velocity: Any = None,
) -> tuple[Any, Any, int, int]:
    """Run the observer and controller of ``scenario`` over recorded y_k and u_k, open loop.

    Per sample k, in the engine's order: z~_k = estimate(z_k, y_k); u'_k = command(z~_k, or the
    measured state [x1, x2, y_k] for full_state, y_k); z_{k+1} = advance(z_k, u_k recorded, y_k).
    Returns (z~ [K, 3], u' [K], observer guard count, controller guard count).
    """
    obs, ctrl, te = scenario.observer, scenario.controller, scenario.te
    full_state = scenario.state_source == "full_state"
    n = len(y)
    z_hat = np.empty((n, 3))
    u_new = np.empty(n)
    o_guards = c_guards = 0
    state = obs.start(np.asarray(scenario.z0, dtype=np.float64))
    for k in range(n):
        yk = float(y[k])
        zt = obs.estimate(state, yk)
        xhat = np.array((float(pressure[k]), float(velocity[k]), yk)) if full_state else zt
        u, c_guard = ctrl.command(xhat, yk)
        z_hat[k], u_new[k] = zt, u
        state, o_guard = obs.advance(state, float(u_recorded[k]), yk, te)
        o_guards += int(np.sum(o_guard))
        c_guards += int(np.sum(c_guard))
    return z_hat, u_new, o_guards, c_guards


def _plant_differences(recorded: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """Plant parameters both sides set, to different values (a side's defaults are unknown)."""
    ignored = {"duration", "use_sim_time", "start_type_description_service"}
    shared = (set(recorded) & set(new)) - ignored
    return sorted(k for k in shared if recorded[k] != new[k])


def _write_bag(out: Path, path: Path, config: Path, scenario: Scenario, run: RunData,
               z_hat: Any, u_new: Any, guards: tuple[int, int]) -> None:
    """The redrive bag: the recorded topics, the new estimate in place of the recorded one, the
    new command on /hydro/redrive/command next to each recorded command (after the recorded
    messages for a sample without one), and the schema's records."""
    source_topics = bag_topics(path)
    te_ns = convert.period_ns(scenario.te)
    o_guards, c_guards = guards
    sample_of: dict[int, int] = {}
    written_estimates: set[int] = set()
    n = len(u_new)
    timing = str(scenario.params[PLANT].get("timing", qos.LOCKSTEP))
    timing = timing if timing in qos.TIMINGS else qos.LOCKSTEP

    def offered(topic: str) -> list[Any]:
        return [qos.qos_for(topic, timing)] if topic in topics.MESSAGE_TYPES else []

    copied = [t for t in source_topics if t not in (topics.ESTIMATE, REDRIVE_COMMAND)]
    with bag.BagWriter(out) as writer:
        for topic in copied:
            writer.add_topic(topic, source_topics[topic], offered(topic))
        writer.add_topic(
            topics.ESTIMATE, topics.MESSAGE_TYPES[topics.ESTIMATE], offered(topics.ESTIMATE)
        )
        writer.add_topic(
            REDRIVE_COMMAND, topics.MESSAGE_TYPES[topics.COMMAND], offered(topics.COMMAND)
        )
        writer.add_metadata(CONFIG_RECORD, encode(ConfigRecord(
            config_file=str(config), config_text=config.read_text(encoding="utf-8"),
            source=f"open-loop redrive of {path} (hydro replay --redrive)")))
        writer.add_metadata(PARAMS_RECORD, encode_json(
            {node: dict(params) for node, params in scenario.params.items()}))
        summary = SummaryRecord(observer_guards=o_guards, controller_guards=c_guards, samples=n)
        if "plant_guards" in run.guards:
            summary["plant_guards"] = run.guards["plant_guards"]
        write_summary(writer, summary)
        writer.add_metadata(REDRIVE_RECORD, encode(RedriveRecord(
            source_bag=str(path), config_file=str(config),
            semantics="open loop: recorded measurements and commands through new observer and "
            "controller cores; the plant is not re-simulated; the observer advances with the "
            "recorded commands; /hydro/redrive/command is never applied",
            recorded_configuration_origin=run.config.origin)))

        def write_estimate(k: int, log_time: int) -> None:
            if k < n and k not in written_estimates:
                writer.write(
                    topics.ESTIMATE,
                    bag.serialize(convert.estimate_msg(k, te_ns, z_hat[k])),
                    log_time,
                )
                written_estimates.add(k)

        last_log = 0
        for message in bag.read_messages(path):
            last_log = max(last_log, message.log_time_ns)
            if message.topic == REDRIVE_COMMAND:
                continue
            k = sample_time_ns(message) // te_ns
            if message.topic == topics.ESTIMATE:
                write_estimate(k, message.log_time_ns)
                continue
            if message.topic == topics.COMMAND:
                write_estimate(k, message.log_time_ns)
            writer.write(message.topic, message.data, message.log_time_ns, message.publish_time_ns)
            if message.topic == topics.COMMAND and k < n:
                writer.write(
                    REDRIVE_COMMAND,
                    bag.serialize(convert.command_msg(k, te_ns, float(u_new[k]))),
                    message.log_time_ns,
                )
                sample_of[k] = message.log_time_ns
        for k in range(n):  # samples without a recorded estimate or command
            write_estimate(k, max(last_log, k * te_ns))
            if k not in sample_of:
                writer.write(
                    REDRIVE_COMMAND,
                    bag.serialize(convert.command_msg(k, te_ns, float(u_new[k]))),
                    max(last_log, k * te_ns),
                )


def redrive(directory: str | Path, config: str | Path, out: str | Path) -> RedriveResult:
    """Open-loop redrive of a recorded run through the cores of ``config``; see module doc."""
    path = check_bag(directory)
    config = Path(config)
    out = Path(out)
    if not config.is_file():
        raise DataError(f"{config}: no such parameter file")
    scenario = load_scenario(config)
    run = load_bag(path)
    warnings: list[str] = []
    te_ns = convert.period_ns(scenario.te)
    if te_ns != convert.period_ns(run.te):
        raise DataError(
            f"{path}: recorded at Te = {run.te:g} s, {config} has Te = {scenario.te:g} s"
        )
    y = _finite_column(run.y, "the position measurements (/hydro/plant/position)", path)
    u_rec = _finite_column(run.u, "the recorded commands (/hydro/controller/command)", path)
    pressure = velocity = None
    if scenario.state_source == "full_state":
        pressure = _finite_column(
            run.pressure,
            "the measured pressure difference (full_state: publish_pressure or ideal_state_sensor)",
            path,
        )
        velocity = _finite_column(
            run.y_velocity, "the measured velocity (full_state: ideal_state_sensor)", path
        )
    if run.config.known:
        differing = _plant_differences(run.config.node(PLANT), scenario.params[PLANT])
        if differing:
            warnings.append(
                "the plant section of the redrive config differs from the recording "
                f"({', '.join(differing)}); the plant is not re-simulated"
            )
    z_hat, u_new, o_guards, c_guards = redrive_arrays(scenario, y, u_rec, pressure, velocity)

    _write_bag(out, path, config, scenario, run, z_hat, u_new, (o_guards, c_guards))
    est_diff = (
        [float(np.max(np.abs(z_hat[:, i] - run.z_hat[:, i]))) for i in range(3)]
        if run.z_hat is not None
        else [float("nan")] * 3
    )
    return RedriveResult(
        out=out,
        samples=len(u_new),
        estimate_max_abs_difference=est_diff,
        command_max_abs_difference=float(np.max(np.abs(u_new - u_rec))),
        observer_guards=o_guards,
        controller_guards=c_guards,
        warnings=tuple(warnings),
    )


# --- command line ----------------------------------------------------------------------------
