"""The observer's cores compiled (numba), from their own source: (37)-(40) for one sample.

`ObserverStep` gives a node one sample's estimate and advance, compiled where numba is and the
Python functions of hydro_observer.smo where it is not, bit for bit the same (docs/design.md,
"Compiled from the same source").
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

from hydro_observer import smo
from hydro_plant import compiled as plant_compiled
from hydro_plant.compiled import SERVO_SIZE, Servo, digest, flat, register, servo_at, servo_of
from hydro_plant.params import Array

CORES = (*plant_compiled.CORES, plant_compiled, smo)
"""The modules whose functions the kernels run, but this one (their sources key the cache)."""
JITTED = (smo.smo_gate, smo.smo_switch3, smo.smo_corrected, smo.smo_valve_flow, smo.smo_rates,
          smo.smo_filtered,
          smo.smo_advance, smo.smo_estimate)


class ObserverImage(NamedTuple):
    """SlidingModeObserver's fields."""

    servo: Servo
    L1: float
    L2: float
    L3: float
    gate_tolerance: float
    output_filter_tau: float
    phi1: float
    phi2: float
    phi3: float
    valve_blend: float


def observer_of(o: smo.SlidingModeObserver) -> ObserverImage:
    """The compiled image of an observer.

    Args:
        o: The observer (gains and servo parameters floats, not arrays).

    Returns:
        Its servo and gains as floats.
    """
    return ObserverImage(servo_of(o.servo),
                         *(float(getattr(o, n)) for n in ObserverImage._fields[1:]))


def observer_at(a: Array) -> ObserverImage:
    """The ObserverImage stored in a (flat's inverse, in a kernel).

    Args:
        a: The kernel's parameter array.

    Returns:
        The observer's image.
    """
    i = SERVO_SIZE
    return ObserverImage(servo_at(a, 0), a[i], a[i + 1], a[i + 2], a[i + 3], a[i + 4],
                         a[i + 5], a[i + 6], a[i + 7], a[i + 8])


def _kernels(digest: str) -> tuple[Any, Any]:
    """estimate and advance behind a closure over the sources' digest (the cache key)."""

    def estimate(a: Array, z1: float, z2: float, z3: float, s_filtered: float, y: float
                 ) -> Any:
        if len(digest) == 0:  # a closure holds only the names its body uses
            return z1, z2, z3
        zt1, zt2, zt3 = smo.smo_estimate(observer_at(a), z1, z2, z3, s_filtered, y)
        return zt1, zt2, zt3

    def advance(a: Array, z1: float, z2: float, z3: float, s_filtered: float, u: float,
                y: float, te: float) -> Any:
        if len(digest) == 0:
            return z1, z2, z3, s_filtered, 0
        n1, n2, n3, s_next, guarded = smo.smo_advance(observer_at(a), z1, z2, z3, s_filtered,
                                                      u, y, te)
        return n1, n2, n3, s_next, int(guarded)

    return estimate, advance


@functools.cache
def observer_kernels() -> tuple[Any, Any] | None:
    """The compiled (estimate, advance) (cached on disk), or None without numba.

    Returns:
        The numba dispatchers of (estimate, advance), or None.
    """
    numba = register(*JITTED, observer_at)
    if numba is None:
        return None
    jit = numba.njit(cache=True, nogil=True)
    estimate, advance = _kernels(digest(CORES, __file__))
    return jit(estimate), jit(advance)


class ObserverStep:
    """SlidingModeObserver.estimate and .advance on floats for one run (the state z1, z2, z3
    and the filtered injection sign), compiled where numba is."""

    def __init__(self, observer: smo.SlidingModeObserver) -> None:
        self.observer = observer
        kernels = observer_kernels()
        self.array = flat(observer_of(observer))
        self._estimate: Any = None if kernels is None else kernels[0]
        self._advance: Any = None if kernels is None else kernels[1]
        if kernels is not None:  # compiled now, not at the first sample (PlantStep)
            kernels[0](self.array, 0.0, 0.0, 0.0, 0.0, 0.0)
            kernels[1](self.array, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e-5)

    def estimate(self, z1: float, z2: float, z3: float, s_filtered: float, y: float
                 ) -> tuple[float, float, float]:
        """z~ = (z~1, z~2, z3), eqs. (40) and (44).

        Args:
            z1: The observer's z1 [Pa].
            z2: z2 [m/s].
            z3: z3 [m].
            s_filtered: The output filter's value (the filtered injection of (39)).
            y: The measured position [m].

        Returns:
            z~1 [Pa], z~2 [m/s], z3 [m].
        """
        if self._estimate is None:
            zt: Any = smo.smo_estimate(self.observer, z1, z2, z3, s_filtered, y)
            return zt[0], zt[1], zt[2]
        out: tuple[float, float, float] = self._estimate(self.array, z1, z2, z3, s_filtered, y)
        return out

    def advance(self, z1: float, z2: float, z3: float, s_filtered: float, u: float, y: float,
                te: float) -> tuple[float, float, float, float, int]:
        """From sample k to k+1 with u_k and y_k held over T_e: (z1, z2, z3, s_filtered,
        guard hits), as SlidingModeObserver.advance (forward Euler).

        Args:
            z1: The observer's z1 [Pa].
            z2: z2 [m/s].
            z3: z3 [m].
            s_filtered: The output filter's value (the filtered injection of (39)).
            u: The valve current applied [A].
            y: The measured position [m].
            te: The sample period T_e [s].

        Returns:
            z1 [Pa], z2 [m/s], z3 [m], s_filtered at k+1 and the guard hits.
        """
        if self._advance is None:
            n: Any = smo.smo_advance(self.observer, z1, z2, z3, s_filtered, u, y, te)
            return n[0], n[1], n[2], n[3], int(n[4])
        out: tuple[float, float, float, float, int] = self._advance(
            self.array, z1, z2, z3, s_filtered, u, y, te)
        return out
