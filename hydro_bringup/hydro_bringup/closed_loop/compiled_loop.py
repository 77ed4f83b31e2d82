"""The compiled cores: the direct engine's closed loop, one numba function call per run.

It runs the packages' own compiled functions (hydro_plant, hydro_observer, hydro_controller
``compiled``); only the sample loop's glue is written here. Why it equals the Python cores bit
for bit, and how it is cached: docs/design.md, "Decisions" (3).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from hydro_bringup.closed_loop import plugins
from hydro_bringup.closed_loop.plugins import PluginImage, PythonStep
from hydro_controller import compiled as law_cores
from hydro_controller import valve as law_valve
from hydro_controller.compiled import LAW_VARIANTS, LawImage, law_command, law_of
from hydro_observer import compiled as observer_cores
from hydro_observer import smo
from hydro_observer.compiled import ObserverImage, observer_of
from hydro_plant import compiled as plant_cores
from hydro_plant import faults, limits, model
from hydro_plant.compiled import Dist, Servo, digest, dist_of, register, scalar_at, servo_of
from hydro_plant.disturbance import Constant, Piecewise, Sine, Step
from hydro_plant.faults import STREAM_DROP, STREAM_POSITION_NOISE, STREAM_PRESSURE_NOISE
from hydro_plant.faults import _stream as fault_stream
from hydro_plant.params import Array

if TYPE_CHECKING:
    from hydro_bringup.closed_loop.scenario import Scenario

CORES = (*observer_cores.CORES, observer_cores, law_cores.laws, law_valve, law_cores)
"""The modules whose functions the compiled loop runs (their sources key the cache)."""
JITTED = (*plant_cores.JITTED, *observer_cores.JITTED, *law_cores.JITTED, law_command,
          plant_cores.disturbance_value, plant_cores.servo_at, observer_cores.observer_at,
          law_cores.law_at)
PROGRESS_CHUNK = 1 << 14  # samples per compiled call when a progress callback is given
BLOCK_BYTES = 64 << 20  # a batch's runs are computed in blocks of about this many bytes
NO_ROWS = np.zeros((0, 4))  # the loop's `ms` when nobody reads the published measurements



class PlantK(NamedTuple):
    """The plant (Plant's field names), the coil fault and the sensor chain of one run."""

    servo: Servo
    dk_l: float
    substeps: int
    disturbance: Dist
    limit: float
    stroke: float
    coil_open_at: float
    sensors: bool
    bias: float
    noise_std: float
    quantization: float
    delay: int
    drop_probability: float
    pressure_noise_std: float
    hold_from: int = -1  # from this sample no law commands: the last command is held
    failsafe_from: int = -1  # from this sample the valve gets failsafe_current
    failsafe_current: float = 0.0
    valve_bandwidth: float = 0.0  # the spool lag [Hz]; 0: none


def _loop(
    k0: int, k1: int, te: float, pk: PlantK, law: LawImage, variant: int, obs: ObserverImage,
    use_observer: bool, draws: Array, st: Array, cnt: Array, line: Array,
    xs: Array, zs: Array, us: Array, uas: Array, base: int, ms: Array,
) -> None:
    """engine.simulate for samples k0..k1-1 of one run; st, cnt and line carry the state.

    st = [x1 x2 x3, z1 z2 z3, s_filtered, y, pressure, u, z~1 z~2 z~3, the valve's current];
    cnt = [plant guards, observer guards, controller guards, saturated, diverged_at];
    draws[k] = [position noise, pressure noise, drop uniform]; line[k] = the sensor's sample k.
    Sample k goes to row k - base of xs, zs, us, uas, and of ms unless ms has no rows: the
    measurement the plant publishes, [y_k, pressure_k, 1.0 published / 0.0 dropped, 1.0
    commanded / 0.0 not]. From pk.hold_from on no law commands (the composed rig without an
    active controller: u held, as a plant holds the last command it got), from
    pk.failsafe_from on the valve gets pk.failsafe_current (the watchdog's fail-safe).
    """
    x1, x2, x3, z1, z2, z3, s_f, y, pressure, u, zt1, zt2, zt3, i_v = st
    for k in range(k0, k1):
        t = k * te
        fresh = True
        if not pk.sensors:
            y, pressure = x3, x1
        else:
            position, prs = faults.sensor_reading(pk, x3, x1, draws[k, 0], draws[k, 1])
            dropped = pk.drop_probability > 0.0 and draws[k, 2] < pk.drop_probability
            line[k, 0], line[k, 1] = position, prs
            origin = max(0, k - pk.delay)
            fresh = not dropped
            if fresh:
                y, pressure = line[origin, 0], line[origin, 1]
        commanded = fresh and (pk.hold_from < 0 or k < pk.hold_from)
        if fresh:
            zt1, zt2, zt3 = smo.smo_estimate(obs, z1, z2, z3, s_f, y)
        if commanded:
            if use_observer:
                u, c_guard = law_sample(law, variant, k, zt1, zt2, zt3, y)
            else:
                u, c_guard = law_sample(law, variant, k, pressure, x2, y, y)
            cnt[2] += c_guard
        u_valve = u
        if pk.failsafe_from >= 0 and k >= pk.failsafe_from:
            u_valve = pk.failsafe_current
        u_applied, sat = model.saturate(u_valve, pk.limit)
        cnt[3] += sat
        if pk.coil_open_at >= 0.0 and t >= pk.coil_open_at:
            u_applied = 0.0
        r = k - base
        xs[r, 0], xs[r, 1], xs[r, 2] = x1, x2, x3
        zs[r, 0], zs[r, 1], zs[r, 2] = zt1, zt2, zt3
        us[r], uas[r] = u, u_applied
        if ms.shape[0] > 0:
            ms[r, 0], ms[r, 1] = y, pressure
            ms[r, 2], ms[r, 3] = 1.0 if fresh else 0.0, 1.0 if commanded else 0.0
        stepped: Any = model.rk4_valve(pk, x1, x2, x3, i_v, u_applied, t, te)
        x1, x2, x3, i_v, p_guard = stepped
        z1, z2, z3, s_f, o_guard = smo.smo_advance(obs, z1, z2, z3, s_f, limits.rated(u), y,
                                                   te)
        cnt[0] += p_guard
        cnt[1] += o_guard
        physical = (math.isfinite(x1) and math.isfinite(x2) and math.isfinite(x3)
                    and abs(x3) <= pk.stroke)
        if cnt[4] < 0 and not physical:
            cnt[4] = k + 1
    st[:] = (x1, x2, x3, z1, z2, z3, s_f, y, pressure, u, zt1, zt2, zt3, i_v)


def law_sample(law: Any, variant: int, k: int, x1: float, x2: float, x3: float, y: float
               ) -> tuple[float, int]:
    """Sample k's command and guard hits: a built-in law (a LawImage: law_command) or a
    plugin (a PluginImage: its step on (k, y, x1, x2, x3), x the feedback, the observer's
    z~1, z~2, z3 as the estimate topic carries them). Compiled by its overload below, which
    picks the branch by the type of ``law``.

    Args:
        law: A LawImage or a PluginImage.
        variant: The built-in law's variant (unused for a plugin).
        k: The sample.
        x1: The feedback's x1 (z~1 [Pa]).
        x2: x2 (z~2 [m/s]).
        x3: x3 (z3 [m]).
        y: The measured position [m].

    Returns:
        u_k [A] and the guard hits (0 for a plugin).
    """
    if isinstance(law, PluginImage):
        if law.state.size or law.params.size or not hasattr(law.step, "__wrapper_address__"):
            return float(law.step(law.state, law.params, k, y, x1, x2, x3)), 0
        return float(law.step(k, y, x1, x2, x3)), 0
    u, guarded = law_command(law, variant, x1, x2, x3, y)
    return u, int(guarded)


def _law_sample_overload(law: Any, variant: Any, k: Any, x1: Any, x2: Any, x3: Any, y: Any
                         ) -> Any:
    # numba compares the implementation's parameters (names and annotations) with these
    if getattr(law, "instance_class", None) is not PluginImage:
        def builtin(law: Any, variant: Any, k: Any, x1: Any, x2: Any, x3: Any,
                    y: Any) -> Any:
            return law_command(law, variant, x1, x2, x3, y)
        return builtin
    if len(law.types[0].signature.args) == 7:  # a compiled plugin: its arrays passed
        def compiled_plugin(law: Any, variant: Any, k: Any, x1: Any, x2: Any, x3: Any,
                            y: Any) -> Any:
            return law.step(law.state, law.params, k, y, x1, x2, x3), 0
        return compiled_plugin

    def python_plugin(law: Any, variant: Any, k: Any, x1: Any, x2: Any, x3: Any,
                      y: Any) -> Any:
        return law.step(k, y, x1, x2, x3), 0
    return python_plugin


def _keyed(digest: str) -> Callable[..., None]:
    """_loop behind a closure over the sources' digest: numba's cache key holds the closure's
    values, so an edit of a core compiles anew instead of loading a stale loop."""

    def loop(k0: int, k1: int, te: float, pk: PlantK, law: LawImage, variant: int,
             obs: ObserverImage, use_observer: bool, draws: Array, st: Array, cnt: Array,
             line: Array, xs: Array, zs: Array, us: Array, uas: Array, base: int, ms: Array
             ) -> None:
        if len(digest) > 0:  # a closure holds only the names its body uses
            _loop(k0, k1, te, pk, law, variant, obs, use_observer, draws, st, cnt, line,
                  xs, zs, us, uas, base, ms)

    return loop


@functools.cache
def compiled_loop() -> Callable[..., None] | None:
    """The compiled loop (cached on disk), or None, with one warning, when HYDRO_COMPILED=0 or
    numba is not installed: the caller then runs the Python cores.

    Returns:
        The numba dispatcher of the loop, or None.
    """
    numba = register(*JITTED, _loop)
    if numba is None:
        return None
    _overload_law_sample(numba)
    # nogil: the composed rig's recording thread runs while a block is computed
    keyed = _keyed(digest(CORES, __file__, plugins.__file__))
    loop: Callable[..., None] = numba.njit(cache=True, nogil=True)(keyed)
    return loop


def cache_misses(dispatcher: Any) -> int:
    """How many signatures a numba ``dispatcher`` compiled in this process rather than load
    from its disk cache (0 for anything else).

    Args:
        dispatcher: A numba dispatcher, or anything.

    Returns:
        The number of signatures compiled here, 0 when none or not a dispatcher.
    """
    misses = getattr(getattr(dispatcher, "stats", None), "cache_misses", None)
    return sum(misses.values()) if misses else 0


@functools.cache
def _overload_law_sample(numba: Any) -> None:
    from numba.extending import overload

    overload(law_sample)(_law_sample_overload)


def available() -> bool:
    """Whether the direct engine runs compiled (warns once when it cannot).

    Returns:
        True when numba is there and HYDRO_COMPILED is not 0.
    """
    return compiled_loop() is not None


def supports(scenario: Scenario) -> bool:
    """Whether the scenario's cores are the ones compiled here: the Controller protocol admits
    any object with a `command` (a test's law switching mid-run, say), run as Python.

    Args:
        scenario: The scenario.

    Returns:
        True when its law, observer, plant and disturbance have a compiled form.
    """
    return (type(scenario.controller) in LAW_VARIANTS
            and type(scenario.observer) is smo.SlidingModeObserver
            and type(scenario.plant) is model.Plant
            and type(scenario.plant.disturbance) in (Constant, Step, Sine, Piecewise))


def plant_of(scenario: Scenario, index: tuple[int, ...], shape: tuple[int, ...]) -> PlantK:
    """The compiled image of the scenario's plant and faults for one run of a batch.

    Args:
        scenario: The scenario.
        index: The run's index in the batch.
        shape: The batch's shape.

    Returns:
        The plant's image.

    Raises:
        TypeError: The disturbance has no compiled form.
    """
    plant, f = scenario.plant, scenario.faults
    return PlantK(
        servo_of(plant.servo, index, shape), scalar_at(plant.dk_l, index, shape),
        plant.substeps, dist_of(plant.disturbance, index, shape),
        float(plant.current_limit), float(limits.stroke(plant.servo)), f.coil_open_at,
        f.sensor_active, f.bias, f.noise_std, f.quantization, f.delay_samples,
        f.drop_probability, f.pressure_noise_std, valve_bandwidth=float(plant.valve_bandwidth),
    )


def sensor_draws(scenario: Scenario, n: int) -> Array:
    """SensorChain's random numbers for samples 0..n-1, from its streams (one draw per sample
    and enabled fault, as SensorChain.measure takes them).

    Args:
        scenario: The scenario (its fault configuration).
        n: The number of samples.

    Returns:
        Shape (n, 3): position noise, pressure noise (standard normal) and drop draws in
        [0, 1); the columns of faults that are off stay 0.
    """
    f = scenario.faults
    draws = np.zeros((n, 3))
    if f.noise_std > 0.0:
        draws[:, 0] = fault_stream(f.seed, STREAM_POSITION_NOISE).standard_normal(n)
    if f.pressure_noise_std > 0.0:
        draws[:, 1] = fault_stream(f.seed, STREAM_PRESSURE_NOISE).standard_normal(n)
    if f.drop_probability > 0.0:
        draws[:, 2] = fault_stream(f.seed, STREAM_DROP).random(n)
    return draws


def simulate(
    scenario: Scenario,
    batch_shape: tuple[int, ...] = (),
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Array]:
    """engine.simulate's closed loop compiled, one call per run (per chunk with `progress`).

    Args:
        scenario, batch_shape, progress: as for :func:`hydro_bringup.closed_loop.engine.simulate`.

    Returns:
        The Trajectory's arrays by name, all but ``t``.

    Raises:
        RuntimeError: the compiled cores are not available (:func:`available`).
    """
    loop = compiled_loop()
    if loop is None:
        raise RuntimeError("the compiled cores are not available")
    te, n = scenario.te, scenario.samples
    runs = list(np.ndindex(batch_shape))
    x0 = np.broadcast_to(scenario.x0, (*batch_shape, 3)).astype(np.float64)
    z0 = np.broadcast_to(scenario.z0, (*batch_shape, 3)).astype(np.float64)
    out = {"x": np.empty((n, *batch_shape, 3)), "z_hat": np.empty((n, *batch_shape, 3)),
           "u": np.empty((n, *batch_shape)), "u_applied": np.empty((n, *batch_shape)),
           "x_final": np.empty((*batch_shape, 3))}
    flat = {name: out[name].reshape(n, len(runs), -1) for name in ("x", "z_hat", "u", "u_applied")}
    counts = np.empty((*batch_shape, 5), dtype=np.int64)
    obs = observer_of(scenario.observer)
    draws = sensor_draws(scenario, n) if scenario.faults.sensor_active else np.zeros((1, 3))
    line = np.zeros((n if scenario.faults.sensor_active else 1, 2))
    use_observer = scenario.state_source == "observer"
    chunk = n if progress is None or runs != [()] else PROGRESS_CHUNK
    per_block = max(1, min(len(runs), BLOCK_BYTES // (n * 8 * 8 + 1)))
    # A block of runs, each contiguous in time, then copied into the time-first arrays at once:
    # run by run, each sample would be a strided write to its own cache line.
    xs, zs = np.empty((per_block, n, 3)), np.empty((per_block, n, 3))
    us, uas = np.empty((per_block, n)), np.empty((per_block, n))
    plugin: tuple[PluginImage, PythonStep | None] | None = None
    if scenario.law is not None:
        if batch_shape:
            raise ValueError(f"a law plugin ({scenario.law.name}) runs one run at a time, "
                             "not a batch")
        plugin = plugins.image(scenario.law, scenario.law.make(te))
    for r0 in range(0, len(runs), per_block):
        block = runs[r0:r0 + per_block]
        for j, index in enumerate(block):
            law: Any
            law, variant = law_of(scenario.controller, index, batch_shape)
            if plugin is not None:
                law = plugin[0]
            pk = plant_of(scenario, index, batch_shape)
            x, z = x0[index], z0[index]
            y = x[2] if not pk.sensors else z[2]  # no measurement yet: z3(0), as the nodes
            zt = scenario.observer.estimate(scenario.observer.start(z), float(y))
            st = np.array([*x, *z, 0.0, y, x[0], 0.0, *zt, 0.0], dtype=np.float64)
            cnt = np.array([0, 0, 0, 0, -1], dtype=np.int64)
            for k0 in range(0, n, chunk):
                k1 = min(n, k0 + chunk)
                loop(k0, k1, te, pk, law, variant, obs, use_observer, draws, st, cnt, line,
                     xs[j], zs[j], us[j], uas[j], 0, NO_ROWS)
                if plugin is not None and plugin[1] is not None:
                    plugin[1].check()
                if progress is not None and chunk < n:
                    progress(k1, n)
            out["x_final"][index] = st[:3]
            counts[index] = cnt
        r1 = r0 + len(block)
        m = len(block)
        flat["x"][:, r0:r1] = xs[:m].swapaxes(0, 1)
        flat["z_hat"][:, r0:r1] = zs[:m].swapaxes(0, 1)
        flat["u"][:, r0:r1, 0], flat["u_applied"][:, r0:r1, 0] = us[:m].T, uas[:m].T
        if progress is not None and chunk == n:
            progress(n * r1 // len(runs), n)
    return {**out, "plant_guards": counts[..., 0], "observer_guards": counts[..., 1],
            "controller_guards": counts[..., 2], "saturated": counts[..., 3],
            "diverged_at": counts[..., 4]}
