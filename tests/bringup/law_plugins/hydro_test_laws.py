"""Law plugins for the tests (tests/support/law_plugins.py installs them): a PD position
law u = -kp (y - x3_ref) - kd z~2, clipped to +-u_max, as Python and compiled, and laws
that are too slow, that raise, and that refuse their parameters."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

KP, KD, REF, U_MAX, LAST_K = 0, 1, 2, 3, 0


def pd_step(state: Any, params: Any, k: int, y: float, z1: float, z2: float, z3: float
            ) -> float:
    """One sample: the command, and state[0] = k (a law that keeps state between calls)."""
    if k <= state[LAST_K]:  # called out of order: a command the plant would refuse
        return np.nan
    state[LAST_K] = k
    u = -params[KP] * (y - params[REF]) - params[KD] * z2
    if params[U_MAX] > 0.0:
        u = min(max(u, -params[U_MAX]), params[U_MAX])
    return u


class PdLaw:
    """The PD law, called from Python."""

    NODE_NAME = "pd_test_controller"
    PARAMETERS: Mapping[str, float] = {"kp": 0.05, "kd": 0.002, "x3_ref": 0.2, "u_max": 0.01}

    def __init__(self, parameters: Mapping[str, float], te: float) -> None:
        if parameters["kp"] < 0.0:
            raise ValueError(f"kp = {parameters['kp']}: a gain >= 0")
        self.params = np.array([parameters[n] for n in ("kp", "kd", "x3_ref", "u_max")])
        self.state = np.array([-1.0])
        self.te = te
        self.calls: list[tuple[int, float, float, float, float]] = []

    def command(self, k: int, y: float, z1: float, z2: float, z3: float) -> float:
        self.calls.append((k, y, z1, z2, z3))
        return float(pd_step(self.state, self.params, k, y, z1, z2, z3))


class PdLawCompiled(PdLaw):
    """The same law with its compiled form."""

    def compiled(self) -> tuple[Any, Any, Any]:
        import numba

        return numba.njit(cache=True)(pd_step), self.state.copy(), self.params.copy()


class SlowLaw(PdLaw):
    """The PD law that takes 200 us a call (a busy wait)."""

    def command(self, k: int, y: float, z1: float, z2: float, z3: float) -> float:
        end = time.perf_counter() + 2e-4
        while time.perf_counter() < end:
            pass
        return super().command(k, y, z1, z2, z3)


class BrokenLaw(PdLaw):
    """A law whose command raises at sample 100."""

    def command(self, k: int, y: float, z1: float, z2: float, z3: float) -> float:
        if k == 100:
            raise ZeroDivisionError("float division by zero")
        return super().command(k, y, z1, z2, z3)


class NotALaw:
    """An entry point without the interface."""
