"""The bounded velocity perturbation d(t) of eq. (3): constant, step, sine or piecewise constant."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hydro_plant.params import ParameterError, Scalar, as_scalar, require_nonnegative

DISTURBANCE_KINDS = ("constant", "step", "sine", "piecewise")


class Disturbance(Protocol):
    """d(t) [m/s]; `bound` is d_max with |d(t)| <= d_max, as used by the gain conditions."""

    def value(self, t: float) -> Scalar:
        """d(t), the perturbation at time ``t``.

        Args:
            t: The simulated time [s].

        Returns:
            d(t) [m/s], a float or a 0-d array (the parameters' scalar type).
        """
        ...

    @property
    def bound(self) -> Scalar: ...


@dataclass(frozen=True)
class Constant:
    """d(t) = value (the paper's scenarios use 0.1 m/s)."""

    level: Scalar = 0.1

    def value(self, t: float) -> Scalar:
        """d(t) = level at every time.

        Args:
            t: The simulated time [s] (unused).

        Returns:
            ``level`` [m/s].
        """
        return self.level

    @property
    def bound(self) -> Scalar:
        return np.abs(self.level)


@dataclass(frozen=True)
class Step:
    """d(t) = 0 before t_step, `level` from t_step on."""

    level: Scalar
    t_step: float

    def value(self, t: float) -> Scalar:
        """d(t) = level from ``t_step`` on, 0 before.

        Args:
            t: The simulated time [s].

        Returns:
            d(t) [m/s].
        """
        return self.level if t >= self.t_step else 0.0 * self.level

    @property
    def bound(self) -> Scalar:
        return np.abs(self.level)


@dataclass(frozen=True)
class Sine:
    """d(t) = offset + amplitude sin(2 pi f t), slowly varying for small f."""

    amplitude: Scalar
    frequency: float
    offset: Scalar = 0.0

    def value(self, t: float) -> Scalar:
        """d(t) = offset + amplitude * sin(2 pi frequency t).

        Args:
            t: The simulated time [s].

        Returns:
            d(t) [m/s].
        """
        value: Scalar = self.offset + self.amplitude * np.sin(2.0 * np.pi * self.frequency * t)
        return value

    @property
    def bound(self) -> Scalar:
        return np.abs(self.offset) + np.abs(self.amplitude)


@dataclass(frozen=True)
class Piecewise:
    """d(t) = values[i] for times[i] <= t < times[i+1]; 0 before times[0]."""

    times: tuple[float, ...]
    values: tuple[float, ...]

    def value(self, t: float) -> Scalar:
        """d(t) = the value of the last break time <= ``t``, 0 before the first.

        Args:
            t: The simulated time [s].

        Returns:
            d(t) [m/s].
        """
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        return 0.0 if i < 0 else self.values[i]

    @property
    def bound(self) -> Scalar:
        return float(np.max(np.abs(self.values)))


def disturbance_from_params(params: Mapping[str, Any]) -> Disturbance:
    """Build d(t) from the plant's parameters.

    Args:
        params: flat parameters 'disturbance.kind' (constant, step, sine, piecewise),
            'disturbance.value', ...; missing ones keep their defaults.

    Returns:
        The disturbance.

    Raises:
        ParameterError: an unknown kind or a bad value.
    """
    kind = params.get("disturbance.kind", "constant")
    if kind == "constant":
        return Constant(as_scalar("disturbance.value", params.get("disturbance.value", 0.1)))
    if kind == "step":
        t_step = require_nonnegative("disturbance.t_step", params.get("disturbance.t_step", 0.0))
        return Step(as_scalar("disturbance.value", params.get("disturbance.value", 0.1)),
                    float(t_step))
    if kind == "sine":
        freq = require_nonnegative("disturbance.frequency",
                                   params.get("disturbance.frequency", 1.0))
        return Sine(as_scalar("disturbance.amplitude", params.get("disturbance.amplitude", 0.1)),
                    float(freq),
                    as_scalar("disturbance.offset", params.get("disturbance.offset", 0.0)))
    if kind == "piecewise":
        times = np.atleast_1d(as_scalar("disturbance.times", params.get("disturbance.times", [])))
        values = np.atleast_1d(
            as_scalar("disturbance.values", params.get("disturbance.values", []))
        )
        if times.size == 0 or times.size != values.size or np.any(np.diff(times) <= 0):
            raise ParameterError("disturbance.times", params.get("disturbance.times"),
                                 "a non-empty increasing list as long as disturbance.values")
        return Piecewise(tuple(float(t) for t in times), tuple(float(v) for v in values))
    raise ParameterError("disturbance.kind", kind, f"one of {list(DISTURBANCE_KINDS)}")
