"""The laws' shared ends: the valve inversion u = N / (gain sqrt(P_d -+ x1)) of eqs. (9) and
(34), and the law's own limit to the valve's rating (docs/errata.md, E1 and E16). Pure."""

from __future__ import annotations

import numpy as np

from hydro_plant.model import Guard, valve_root
from hydro_plant.params import Scalar, ServoParams


def limit_command(u: Scalar, u_max: float) -> Scalar:
    """u clipped to +-u_max, the valve's rating.

    Args:
        u: the current [A].
        u_max: the rating [A]; 0: no limit.

    Returns:
        The clipped current (u itself when u_max is 0).
    """
    if u_max <= 0.0:
        return u
    if isinstance(u, float):
        return min(max(u, -u_max), u_max)
    return np.clip(u, -u_max, u_max)


def invert_valve(n: Scalar, x1: Scalar, p: ServoParams) -> tuple[Scalar, Guard]:
    """Solve (4BSk/V_t) sqrt(P_d -+ x1) u = N for u, eqs. (9) and (34).

    The branch follows the sign of N (u has the sign of N): sqrt(P_d - x1) when N >= 0,
    sqrt(P_d + x1) when N < 0. (9) prints "N <= 0" for the first case; see docs/errata.md, E1.

    Args:
        n: N(x).
        x1: the (estimated) pressure difference [Pa].
        p: the nominal parameters.

    Returns:
        (u [A], whether a guard acted: a non-positive root, possible with an estimate, is floored
        at 1 Pa^1/2).
    """
    root, guarded = valve_root(x1, n, p.Pd)
    gain = 4.0 * p.B * p.S * p.k / p.Vt
    if isinstance(root, float):
        small = root < 1.0
        return n / (gain * (1.0 if small else root)), bool(guarded) or small
    small_a = root < 1.0
    return n / (gain * np.where(small_a, 1.0, root)), guarded | small_a


__all__ = ["invert_valve", "limit_command"]
