"""The direct engine: the closed loop of the core objects without DDS, for one run or a batch.

It is the reference the ROS graph must match sample for sample (:func:`simulate`; the order of
a sample in docs/interfaces.md, "Time"); by default it runs the same cores compiled
(hydro_bringup.closed_loop.compiled_loop), with bit for bit the same samples.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hydro_bringup.closed_loop import compiled_loop as compiled_cores
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_plant.disturbance import Constant
from hydro_plant.faults import ActuatorChain, SensorChain
from hydro_plant.limits import rated
from hydro_plant.model import step_valve
from hydro_plant.params import (
    Array,
    ParameterError,
)


@dataclass(frozen=True)
class Trajectory:
    """Samples k = 0..K-1 at t_k = k T_e; arrays are time-first: x[k, ..., 3]."""

    t: Array
    x: Array  # true state at t_k
    z_hat: Array  # observer estimate z~ at t_k
    u: Array  # commanded current u_k
    u_applied: Array  # current the valve got (after saturation)
    x_final: Array  # state at t_K
    plant_guards: Array  # per run: square-root guard hits in the plant
    observer_guards: Array
    controller_guards: Array
    saturated: Array  # per run: samples in saturation
    diverged_at: Array  # per run: first sample not finite or beyond the stroke, -1 if none

    def diverged(self) -> bool:
        """True if any run of the batch left the finite numbers (a failed, not a wrong, run)."""
        return bool(np.any(self.diverged_at >= 0))


def sweep(
    scenario: Scenario,
    *,
    dk_l: Array | None = None,
    d: Array | None = None,
    **gains: Array,
) -> tuple[Scenario, tuple[int, ...]]:
    """The scenario with parameters replaced by arrays, one element per run, and the batch shape.

    Args:
        scenario: the scenario to sweep.
        dk_l: the plant's leakage coefficient, one value per run.
        d: a constant perturbation, one value per run.
        **gains: fields of the controller dataclass (e.g. W3=..., lam=...), one value per run.
            All the arrays broadcast to one batch shape.

    Returns:
        The swept scenario and the batch shape, to pass to :func:`simulate`.

    Raises:
        ParameterError: a name in ``gains`` is not a field of the scenario's controller.
        ValueError: the arrays do not broadcast to one shape.
    """
    named = {"dk_l": dk_l, "d": d, **gains}
    given = {k: np.asarray(v, dtype=np.float64) for k, v in named.items() if v is not None}
    shape = np.broadcast_shapes(*(v.shape for v in given.values())) if given else ()
    plant = scenario.plant
    if "dk_l" in given:
        plant = dataclasses.replace(plant, dk_l=np.broadcast_to(given.pop("dk_l"), shape))
    if "d" in given:
        plant = dataclasses.replace(plant, disturbance=Constant(np.broadcast_to(given.pop("d"),
                                                                                shape)))
    controller = scenario.controller
    if given:
        try:
            controller = dataclasses.replace(
                controller,  # type: ignore[type-var]
                **{k: np.broadcast_to(v, shape) for k, v in given.items()},
            )
        except TypeError:
            raise ParameterError(", ".join(given), "sweep", "fields of the controller "
                                 f"{type(controller).__name__}") from None
    return dataclasses.replace(scenario, plant=plant, controller=controller), tuple(shape)


def simulate(
    scenario: Scenario,
    batch_shape: tuple[int, ...] = (),
    progress: Callable[[int, int], None] | None = None,
    compiled: bool = True,
) -> Trajectory:
    """Run the closed loop for scenario.samples samples; batch_shape broadcasts the state.

    Per sample k (docs/interfaces.md, "Time"): the plant's position y_k = x3(t_k) is measured;
    the observer gives z~_k from z_k and y_k; the controller gives u_k from the chosen state
    source; the plant integrates [t_k, t_k + T_e] under u_k (zero-order hold, saturated at the
    valve's rated current, and at u_max if set); the observer advances z_k -> z_{k+1} with
    (u_k, y_k). A state not finite or beyond the stroke is diverged_at. With faults
    (docs/safety.md, "Fault injection") y_k and the pressure reading go through the sensor
    chain; a dropped sample gives the observer and controller nothing new, so the last command
    is held (0 before the first) and the observer advances on its last y; the coil fault acts
    after the saturation. The ROS plant node applies the same rules.

    Args:
        scenario: the cores, the initial states and the run's length.
        batch_shape: run a batch of this shape at once (from :func:`sweep`); () for one run.
        progress: called as progress(k, K) after each sample k of K.
        compiled: run the compiled cores (hydro_bringup.closed_loop.compiled_loop, bit for bit
            the same samples) where the scenario holds cores they compile
            (compiled_loop.supports) and numba is available (not HYDRO_COMPILED=0); else this
            Python loop, the readable reference.

    Returns:
        The samples of the run (or of each run of the batch), with its counters.

    Raises:
        ParameterError: a batch of a scenario with sensor faults or with a law plugin.
    """
    te, n = scenario.te, scenario.samples
    plant, obs, ctrl = scenario.plant, scenario.observer, scenario.controller
    if scenario.faults.sensor_active and batch_shape:
        raise ParameterError("faults", scenario.faults.describe(),
                             "no sensor faults in a batch (sensor chains are per run)")
    if scenario.law is not None and batch_shape:
        raise ParameterError("composed.law", scenario.law.name, "one run at a time (no batch)")
    if compiled and compiled_cores.supports(scenario) and compiled_cores.available():
        return Trajectory(t=np.arange(n) * te,
                          **compiled_cores.simulate(scenario, batch_shape, progress))
    law = None if scenario.law is None else scenario.law.make(te)
    sensors = SensorChain(scenario.faults) if scenario.faults.sensor_active else None
    coil = ActuatorChain(scenario.faults) if scenario.faults.actuator_active else None
    x = np.broadcast_to(scenario.x0, (*batch_shape, 3)).astype(np.float64)
    ostate = obs.start(np.broadcast_to(scenario.z0, (*batch_shape, 3)))
    use_observer = scenario.state_source == "observer"
    xs = np.empty((n, *batch_shape, 3))
    zs = np.empty((n, *batch_shape, 3))
    us = np.empty((n, *batch_shape))
    uas = np.empty((n, *batch_shape))
    counts: dict[str, Any] = {name: np.zeros(batch_shape, dtype=np.int64)
                              for name in ("p", "o", "c", "s")}
    diverged_at = np.full(batch_shape, -1, dtype=np.int64)
    # Until a first measurement arrives the observer holds its own z3(0) (no correction) and
    # the controller commands 0: what the nodes do when sample 0 is dropped.
    y: Any = x[..., 2] if sensors is None else float(scenario.z0[2])
    pressure: Any = x[..., 0]
    u: Any = np.zeros(batch_shape)
    z_hat = obs.estimate(ostate, y)
    i_v: Any = np.zeros(batch_shape)  # the valve's current: the spool lag's state
    with np.errstate(all="ignore"):  # a diverging run is flagged in diverged_at, not warned
        for k in range(n):
            t = k * te
            fresh = True
            if sensors is None:
                y, pressure = x[..., 2], x[..., 0]
            else:
                m = sensors.measure(k, float(x[2]), float(x[0]))
                fresh = m is not None
                if m is not None:
                    y, pressure = m.position, m.pressure
            if fresh:
                z_hat = obs.estimate(ostate, y)
                feedback = z_hat if use_observer else np.stack(
                    np.broadcast_arrays(pressure, x[..., 1], y), axis=-1)
                c_guard: Any
                if law is not None:  # a plugin: (k, y, z~1, z~2, z3) as the topics carry them
                    u, c_guard = float(law.command(k, float(y), *map(float, feedback))), 0
                else:
                    u, c_guard = ctrl.command(feedback, y)
                counts["c"] += c_guard
            u_applied: Any
            u_applied, sat = plant.saturate(u)
            if coil is not None:
                u_applied, _ = coil.apply(t, u_applied)
            xs[k], zs[k], us[k], uas[k] = x, z_hat, u, u_applied
            x, i_v, p_guard = step_valve(plant, x, i_v, u_applied, t, te)
            ostate, o_guard = obs.advance(ostate, rated(u), y, te)
            counts["p"] += p_guard
            counts["o"] += o_guard
            counts["s"] += sat
            diverged_at = np.where(
                (diverged_at < 0) & ~plant.physical(x), k + 1, diverged_at
            )
            if progress is not None:
                progress(k + 1, n)
    return Trajectory(
        t=np.arange(n) * te, x=xs, z_hat=zs, u=us, u_applied=uas, x_final=x,
        plant_guards=counts["p"], observer_guards=counts["o"],
        controller_guards=counts["c"], saturated=counts["s"], diverged_at=diverged_at,
    )
