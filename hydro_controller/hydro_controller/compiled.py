"""The four laws compiled (numba), from their own source: one sample's command.

`LawStep` gives a node one sample's command, compiled where numba is and the Python functions of
hydro_controller.laws where it is not, bit for bit the same (docs/design.md, "Compiled from the
same source").
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

from hydro_controller import laws, valve
from hydro_plant import compiled as plant_compiled
from hydro_plant.compiled import (
    SERVO_SIZE,
    Servo,
    digest,
    flat,
    register,
    scalar_at,
    servo_at,
    servo_of,
)
from hydro_plant.model import pack
from hydro_plant.params import Array

CORES = (*plant_compiled.CORES, plant_compiled, valve, laws)
"""The modules whose functions the kernel runs, but this one (their sources key the cache)."""
JITTED = (laws.invert_valve, laws.limit_command, laws.switch, laws.linear_surface,
          laws.linear_command, laws.second_order_sliding, laws.second_order_drift,
          laws.second_order_command, laws.nested_sigma1, laws.nested_surface,
          laws.nested_command)
LINEAR, SECOND_ORDER, NESTED = 0, 1, 2
LAW_VARIANTS: dict[type, int] = {laws.LinearSMC: LINEAR, laws.SecondOrderSMC: SECOND_ORDER,
                                 laws.NestedSMC: NESTED}


class LawImage(NamedTuple):
    """The union of the laws' fields and properties (a law's absent ones are 0)."""

    servo: Servo
    x3_ref: float
    u_max: float
    lam: float
    W: float
    C2: float
    C3: float
    h: float
    W1: float
    W2: float
    K1: float
    K2: float
    W3: float
    mu_e: float
    mu_sigma1: float
    mu_sigma: float


def law_of(c: Any, index: tuple[int, ...] = (), shape: tuple[int, ...] = ()
           ) -> tuple[LawImage, int]:
    """The image of a law (of one run of a batch: ``index`` in ``shape``) and its variant.

    Args:
        c: A LinearSMC, SecondOrderSMC or NestedSMC (gains floats or arrays).
        index: The run's index in the batch.
        shape: The batch's shape.

    Returns:
        The image (gains a law lacks are 0) and the variant number.

    Raises:
        KeyError: ``c`` is none of the three laws.
    """
    values = [scalar_at(getattr(c, name, 0.0), index, shape) for name in LawImage._fields[1:]]
    return LawImage(servo_of(c.servo, index, shape), *values), LAW_VARIANTS[type(c)]


def law_at(a: Array) -> LawImage:
    """The LawImage stored in a (flat's inverse, in a kernel).

    Args:
        a: The kernel's parameter array.

    Returns:
        The law's image.
    """
    i = SERVO_SIZE
    return LawImage(servo_at(a, 0), a[i], a[i + 1], a[i + 2], a[i + 3], a[i + 4], a[i + 5],
                    a[i + 6], a[i + 7], a[i + 8], a[i + 9], a[i + 10], a[i + 11], a[i + 12],
                    a[i + 13], a[i + 14])


def law_command(g: Any, variant: int, x1: Any, x2: Any, x3: Any, y: Any) -> Any:
    """Controller.command of the law `variant` on the feedback (x1, x2, x3) and y.

    Args:
        g: The law or its image.
        variant: LINEAR, SECOND_ORDER or NESTED.
        x1: The pressure difference (estimate) [Pa].
        x2: The velocity (estimate) [m/s].
        x3: The position (estimate) [m].
        y: The measured position [m].

    Returns:
        u [A] and the guard.
    """
    if variant == LINEAR:
        return laws.linear_command(g, x1, x2, x3)
    if variant == SECOND_ORDER:
        return laws.second_order_command(g, x1, x2, x3)
    return laws.nested_command(g, x1, x2, x3, y)


def _kernel(digest: str) -> Any:
    """The command behind a closure over the sources' digest (the cache key)."""

    def command(a: Array, variant: int, x1: float, x2: float, x3: float, y: float
                ) -> tuple[float, int]:
        if len(digest) == 0:  # a closure holds only the names its body uses
            return 0.0, 0
        u, guarded = law_command(law_at(a), variant, x1, x2, x3, y)
        return u, int(guarded)

    return command


@functools.cache
def command_kernel() -> Any:
    """The compiled command (cached on disk), or None without numba.

    Returns:
        The numba dispatcher of the command, or None.
    """
    numba = register(*JITTED, law_at, law_command)
    if numba is None:
        return None
    return numba.njit(cache=True, nogil=True)(_kernel(digest(CORES, __file__)))


class LawStep:
    """Controller.command on floats for one run, compiled where numba is and the law is one of
    the four: ``command(x1, x2, x3, y) -> (u, guard hits)``."""

    def __init__(self, law: laws.Controller) -> None:
        self.law = law
        self.variant = LAW_VARIANTS.get(type(law), -1)
        self.kernel = command_kernel() if self.variant >= 0 else None
        if self.kernel is not None:
            self.array = flat(law_of(law)[0])
            self.kernel(self.array, self.variant, 0.0, 0.0, 0.0, 0.0)  # now (PlantStep)

    def command(self, x1: float, x2: float, x3: float, y: float) -> tuple[float, int]:
        """One sample's command, compiled where numba is.

        Args:
            x1: The pressure difference (estimate) [Pa].
            x2: The velocity (estimate) [m/s].
            x3: The position (estimate) [m].
            y: The measured position [m].

        Returns:
            u [A] and whether the root guard acted (0 or 1).
        """
        if self.kernel is not None:
            out: tuple[float, int] = self.kernel(self.array, self.variant, x1, x2, x3, y)
            return out
        if self.variant >= 0:
            u, guarded = law_command(self.law, self.variant, x1, x2, x3, y)
        else:
            u, guarded = self.law.command(pack(x1, x2, x3), y)
        return float(u), int(guarded)
