"""The plant's cores compiled (numba), from their own source: one sample of Plant.step.

The plain functions of model, limits, faults and numeric compiled as they are (register_jitable)
on named tuples of the dataclasses' fields; HYDRO_COMPILED=0, or numba missing, leaves the
Python cores in use (docs/design.md, "Compiled from the same source").
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
import os
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

from hydro_plant import faults, limits, model, numeric
from hydro_plant.disturbance import Constant, Disturbance, Piecewise, Sine, Step
from hydro_plant.params import Array, ServoParams

LOG = logging.getLogger("hydro.compiled")
CORES: tuple[ModuleType, ...] = (numeric, limits, model, faults)
"""The modules whose functions the plant's kernel runs, but this one (their sources key the
cache)."""
JITTED = (
    numeric.sign, numeric.sqrt, numeric.tanh, numeric.absolute, numeric.clamped,
    numeric.negative_part_clamped,
    faults.sensor_reading, faults.quantize, limits.rated,
    model.valve_root, model.leakage_flow, model.rates, model.saturate, model.valve_current,
    model.rk4_valve, model.rk4,
)
CONSTANT, STEP, SINE, PIECEWISE = 0, 1, 2, 3
NO_TIMES = np.zeros(1)  # the Piecewise arrays of another disturbance


class Servo(NamedTuple):
    """ServoParams' fields and derived constants, as floats."""

    B: float
    Ps: float
    Pr: float
    m: float
    m0: float
    S: float
    Vt: float
    b: float
    kl: float
    k: float
    alpha: float
    gamma: float
    mt: float
    Pd: float
    hydraulic_gain: float


SERVO_SIZE = len(Servo._fields)


class Dist(NamedTuple):
    """d(t) of any hydro_plant.disturbance kind: the kind and its fields (the others 0)."""

    kind: int
    level: float
    t_step: float
    amplitude: float
    frequency: float
    offset: float
    times: Array
    values: Array


class PlantImage(NamedTuple):
    """What model.rk4 reads of a Plant (its field names)."""

    servo: Servo
    dk_l: float
    substeps: int
    disturbance: Dist
    valve_bandwidth: float = 0.0


def scalar_at(value: Any, index: tuple[int, ...] = (), shape: tuple[int, ...] = ()) -> float:
    """One run's value of a parameter that is a float or an array over a batch.

    Args:
        value: A float or an array over the batch.
        index: The run's index in the batch.
        shape: The batch's shape, ``value`` is broadcast to it.

    Returns:
        The run's value as a float.
    """
    if isinstance(value, np.ndarray):
        return float(np.broadcast_to(value, shape)[index])
    return float(value)


def servo_of(p: ServoParams, index: tuple[int, ...] = (), shape: tuple[int, ...] = ()) -> Servo:
    """The compiled image of the servo parameters for one run of a batch.

    Args:
        p: The servo parameters (floats or arrays over the batch).
        index: The run's index in the batch.
        shape: The batch's shape.

    Returns:
        The servo's fields as floats.
    """
    return Servo(*(scalar_at(getattr(p, name), index, shape) for name in Servo._fields))


def dist_of(d: Disturbance, index: tuple[int, ...] = (), shape: tuple[int, ...] = ()) -> Dist:
    """The compiled image of a disturbance (TypeError for a kind it does not know).

    Args:
        d: The disturbance.
        index: The run's index in the batch.
        shape: The batch's shape.

    Returns:
        The kind and the values of the disturbance.

    Raises:
        TypeError: ``d`` is none of Constant, Step, Sine, Piecewise.
    """
    if isinstance(d, Constant):
        return Dist(CONSTANT, scalar_at(d.level, index, shape), 0.0, 0.0, 0.0, 0.0,
                    NO_TIMES, NO_TIMES)
    if isinstance(d, Step):
        return Dist(STEP, scalar_at(d.level, index, shape), d.t_step, 0.0, 0.0, 0.0,
                    NO_TIMES, NO_TIMES)
    if isinstance(d, Sine):
        return Dist(SINE, 0.0, 0.0, scalar_at(d.amplitude, index, shape), d.frequency,
                    scalar_at(d.offset, index, shape), NO_TIMES, NO_TIMES)
    if isinstance(d, Piecewise):
        return Dist(PIECEWISE, 0.0, 0.0, 0.0, 0.0, 0.0, np.array(d.times), np.array(d.values))
    raise TypeError(f"no compiled form of the disturbance {type(d).__name__}")


def disturbance_value(d: Dist, t: float) -> float:
    """model.disturbance_at compiled: Constant, Step, Sine, Piecewise .value.

    Args:
        d: The compiled image of the disturbance.
        t: The simulated time [s].

    Returns:
        d(t) [m/s].
    """
    if d.kind == CONSTANT:
        return d.level
    if d.kind == STEP:
        return d.level if t >= d.t_step else 0.0 * d.level
    if d.kind == SINE:
        return d.offset + d.amplitude * math.sin(2.0 * math.pi * d.frequency * t)
    i = np.searchsorted(d.times, t, side="right") - 1
    return 0.0 if i < 0 else d.values[i]


def _disturbance_at(disturbance, t):  # type: ignore[no-untyped-def]
    """The overload of model.disturbance_at (numba wants its parameters, unannotated)."""
    return disturbance_value(disturbance, t)


def servo_at(a: Array, i: int) -> Servo:
    """The Servo stored at a[i:i + SERVO_SIZE] (the inverse of `flat`, in a kernel).

    Args:
        a: A kernel's parameter array.
        i: Where the servo starts in it.

    Returns:
        The servo parameters.
    """
    return Servo(a[i], a[i + 1], a[i + 2], a[i + 3], a[i + 4], a[i + 5], a[i + 6], a[i + 7],
                 a[i + 8], a[i + 9], a[i + 10], a[i + 11], a[i + 12], a[i + 13], a[i + 14])


def flat(values: Sequence[Any]) -> Array:
    """A named tuple of floats (named tuples nested in it first, in field order) as one
    float64 array: a kernel's parameters.

    Args:
        values: Floats and named tuples of floats.

    Returns:
        A 1-d float64 array.
    """
    out: list[float] = []
    for v in values:
        out.extend(flat(v).tolist() if isinstance(v, tuple) else [float(v)])
    return np.array(out, dtype=np.float64)


_REGISTERED: set[Any] = set()


@functools.cache
def numba_module() -> ModuleType | None:
    """numba with this package's cores registered as jitable, or None (one warning) when
    HYDRO_COMPILED=0 or numba is not importable: the callers then run the Python cores.

    Returns:
        The numba module, or None.
    """
    if os.environ.get("HYDRO_COMPILED", "1") == "0":
        LOG.warning("HYDRO_COMPILED=0: the engine and the nodes run the Python cores "
                    "(~100x slower)")
        return None
    try:
        import numba
        from numba.extending import overload
    except ImportError as error:
        LOG.warning("numba is not importable (%s): the engine and the nodes run the Python "
                    "cores (~100x slower; pip install -r requirements.txt)", error)
        return None
    _register(*JITTED, disturbance_value, servo_at)
    overload(model.disturbance_at)(lambda disturbance, t: _disturbance_at)
    return numba


def _register(*functions: Any) -> None:
    from numba.extending import register_jitable

    for function in functions:
        if function not in _REGISTERED:
            register_jitable(function)
            _REGISTERED.add(function)


def register(*functions: Any) -> ModuleType | None:
    """numba_module's numba with ``functions`` registered as jitable too (once each), or
    None: the observer's, the laws' and the engine's kernels build on this package's.

    Args:
        functions: Plain Python functions the kernels call.

    Returns:
        The numba module, or None without numba.
    """
    numba = numba_module()
    if numba is not None:
        _register(*functions)
    return numba


def digest(modules: Sequence[ModuleType], *files: str) -> str:
    """sha256 of the modules' and files' sources: a kernel's cache key (numba checks only the
    file of the function it compiles, not those of the functions it calls).

    Args:
        modules: Modules whose source files count.
        files: Further file paths.

    Returns:
        The hex digest.

    Raises:
        OSError: A file cannot be read.
    """
    h = hashlib.sha256()
    for path in (*(str(m.__file__) for m in modules), *files):
        h.update(Path(path).read_bytes())
    return h.hexdigest()


def _plant_step(digest: str) -> Any:
    """The kernel of one sample's step, behind a closure over the sources' digest (numba's
    cache key holds a closure's values: an edit of a core compiles anew)."""

    def step(a: Array, times: Array, values: Array, x1: float, x2: float, x3: float,
             i_v: float, u: float, t: float, te: float) -> Any:
        i = SERVO_SIZE
        plant = PlantImage(servo_at(a, 0), a[i], int(a[i + 1]),
                           Dist(int(a[i + 2]), a[i + 3], a[i + 4], a[i + 5], a[i + 6],
                                a[i + 7], times, values), a[i + 8])
        if len(digest) == 0:  # a closure holds only the names its body uses
            return x1, x2, x3, i_v, 0
        y1, y2, y3, i_next, guards = model.rk4_valve(plant, x1, x2, x3, i_v, u, t, te)
        return y1, y2, y3, i_next, guards

    return step


@functools.cache
def plant_kernel() -> Any:
    """The compiled step (cached on disk), or None without numba.

    Returns:
        The numba dispatcher of the plant's step, or None.
    """
    numba = numba_module()
    if numba is None:
        return None
    return numba.njit(cache=True, nogil=True)(_plant_step(digest(CORES, __file__)))


class PlantStep:
    """Plant.step on floats for one run, compiled where numba is (else model.rk4 itself):
    ``step(x1, x2, x3, u, t, te) -> (x1, x2, x3, guard hits)``, bit for bit the same."""

    def __init__(self, plant: model.Plant) -> None:
        self.plant = plant
        self.i_v = 0.0  # the valve's current (the spool lag's state), 0 at rest
        self.kernel = plant_kernel()
        d = dist_of(plant.disturbance) if self.kernel is not None else None
        if d is None:
            return
        image = PlantImage(servo_of(plant.servo), scalar_at(plant.dk_l), plant.substeps, d)
        self.array = flat((*image[:3], *d[:6], float(plant.valve_bandwidth)))
        self.times, self.values = d.times, d.values
        # compiled (or loaded from the disk cache) now, not at the node's first sample: a
        # first compile takes seconds, and a node that took them then missed its peers' waits
        self.kernel(self.array, self.times, self.values, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e-5)

    def step(self, x1: float, x2: float, x3: float, u: float, t: float, te: float
             ) -> tuple[float, float, float, int]:
        """One sample of the plant; the valve's current carries over to the next call.

        Args:
            x1: The pressure difference at ``t`` [Pa].
            x2: The velocity [m/s].
            x3: The position [m].
            u: The held command [A].
            t: The time at the start of the step [s].
            te: The step [s].

        Returns:
            x1, x2, x3 at ``t + te`` and the number of guard hits.
        """
        if self.kernel is None:
            y: Any = model.rk4_valve(self.plant, x1, x2, x3, self.i_v, u, t, te)
        else:
            y = self.kernel(self.array, self.times, self.values, x1, x2, x3, self.i_v, u, t, te)
        self.i_v = float(y[3])  # the spool lag's current, carried to the next sample
        return y[0], y[1], y[2], int(y[4])
