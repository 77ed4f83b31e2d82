"""The PI position law with velocity feedback from the observer's estimate, pure (no ROS).

u_k = kp e_k + ki I_k - kv z~2_k with e_k = x3_ref - y_k and I_k the integral of e, held while
the command saturates at +-u_max (anti-windup). The same object is the node's law and the
composed rig's plugin (entry point group hydro_rig.laws; docs/controllers.md).
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Callable, Mapping, MutableSequence, Sequence
from typing import Any, ClassVar, Final

NODE_NAME: Final = "pi_servo_controller"
PARAMETERS: Final[dict[str, float]] = {
    "x3_ref": 0.2,
    "kp": 0.4,
    "ki": 20.0,
    "kv": 0.006,
    "u_max": 0.01,
}
"""Parameter names and defaults: reference [m], gains [A/m, A/(m s), A s/m], limit [A]."""

DESCRIPTIONS: Final[dict[str, str]] = {
    "x3_ref": "position reference x3ref [m]",
    "kp": "proportional gain [A/m]",
    "ki": "integral gain [A/(m s)]",
    "kv": "velocity feedback gain on the observer's z~2 [A s/m]",
    "u_max": "command limit [A] (the valve's rating); the integral holds while it acts",
}

# Indices of the params array of step() (the order compiled() builds it in).
X3_REF, KP, KI, KV, U_MAX, TE = range(6)


def step(state: MutableSequence[float], params: Sequence[float], k: int, y: float, z1: float,
         z2: float, z3: float) -> float:
    """One sample of the law: the command u_k [A]; ``state[0]`` (the integral of e) updated.

    Args:
        state: [integral of the error, m s], changed in place.
        params: [x3_ref, kp, ki, kv, u_max, Te] (the module's indices).
        k: the sample index (unused: the law keeps no clock).
        y: measured rod position [m]; z1, z2, z3: the observer's z~1 [Pa], z~2 [m/s], z3 [m]
            (only z2 is used).

    Returns:
        u_k within [-u_max, u_max].
    """
    e = params[X3_REF] - y
    integral = state[0] + params[TE] * e
    u = params[KP] * e + params[KI] * integral - params[KV] * z2
    limit = params[U_MAX]
    if u > limit or u < -limit:
        # anti-windup: the integral holds while the command saturates
        u = params[KP] * e + params[KI] * state[0] - params[KV] * z2
        return min(max(u, -limit), limit)
    state[0] = integral
    return u


def checked(parameters: Mapping[str, float], te: float) -> list[float]:
    """The params array of :func:`step` from ``parameters`` (missing names take their defaults,
    other names are ignored) and the sample period ``te`` [s].

    Raises:
        ValueError: one line naming the parameter, for a value that is not a finite number, a
            negative gain, u_max <= 0 or te <= 0.
    """
    values = {**PARAMETERS, **{k: v for k, v in parameters.items() if k in PARAMETERS}}
    out: list[float] = []
    for name in PARAMETERS:
        value = values[name]
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value):
            raise ValueError(f"{name} = {value!r}: expected a finite number")
        if name == "u_max" and value <= 0.0:
            raise ValueError(f"u_max = {value!r}: expected a number > 0 [A]")
        if name in ("kp", "ki", "kv") and value < 0.0:
            raise ValueError(f"{name} = {value!r}: expected a gain >= 0")
        out.append(float(value))
    if isinstance(te, bool) or not isinstance(te, int | float) or not math.isfinite(te) \
            or te <= 0.0:
        raise ValueError(f"Te = {te!r}: expected a finite number > 0 [s]")
    return [*out, float(te)]


class PiServoLaw:
    """The law as the plugin interface of docs/controllers.md has it."""

    NODE_NAME: ClassVar[str] = NODE_NAME
    PARAMETERS: ClassVar[Mapping[str, float]] = PARAMETERS

    def __init__(self, parameters: Mapping[str, float], te: float) -> None:
        """Raises ValueError (one line) for a bad parameter or Te (:func:`checked`)."""
        self.params = checked(parameters, te)
        self.state = [0.0]

    def command(self, k: int, y: float, z1: float, z2: float, z3: float) -> float:
        """u_k [A] for sample k (called once per sample, in order)."""
        return step(self.state, self.params, k, y, z1, z2, z3)

    if importlib.util.find_spec("numba") is not None:

        def compiled(self) -> tuple[Callable[..., float], Any, Any]:
            """(step compiled with numba, the initial state, the params) as float64 arrays:
            the same arithmetic as :meth:`command`, so the same commands bit for bit."""
            import numba
            import numpy as np

            return (numba.njit(cache=False)(step), np.array(self.state, dtype=np.float64),
                    np.array(self.params, dtype=np.float64))
