"""The servo's physical limits, whatever arrives: the valve's rated current, the stroke and the
pressure range of a measurement (docs/safety.md, "Physical limits, whatever arrives").

No rclpy: the plant, the observer and the controller nodes call these on what they receive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from hydro_plant.params import ServoParams

RATED_CURRENT: Final = 1.0
"""The valve's physical current limit [A]: 8.6 x the largest current the paper's laws command
(116 mA, fig3), far above a real two-stage valve's +-10 mA (model.SUGGESTED_RATED_CURRENT)."""


def rated(u: Any) -> Any:
    """u limited to +-RATED_CURRENT: what the valve can get, whatever was commanded.

    Args:
        u: the current [A], a float or an array.

    Returns:
        The limited current, of u's kind; bit for bit u within the limit.
    """
    if isinstance(u, float):
        return min(max(u, -RATED_CURRENT), RATED_CURRENT)
    return np.clip(u, -RATED_CURRENT, RATED_CURRENT)


def stroke(servo: ServoParams) -> Any:
    """Half stroke V_t / (2 S): the rod positions where both chamber volumes are >= 0.

    Args:
        servo: the nominal parameters.

    Returns:
        The half stroke [m].
    """
    return servo.Vt / (2.0 * servo.S)


def physical(x1: float, x2: float, x3: float, half_stroke: float) -> bool:
    """Whether one run's state is finite with the rod within the stroke.

    Args:
        x1: the pressure difference [Pa].
        x2: the rod velocity [m/s].
        x3: the rod position [m].
        half_stroke: as :func:`stroke` gives it [m].

    Returns:
        True for a physical state.
    """
    return (math.isfinite(x1) and math.isfinite(x2) and math.isfinite(x3)
            and abs(x3) <= half_stroke)


def physical_state(x: Any, servo: ServoParams) -> Any:
    """Whether each state is finite with the rod within the stroke.

    Args:
        x: the state x[..., 3].
        servo: the nominal parameters.

    Returns:
        A bool per run (a bool for one run).
    """
    x = np.asarray(x)
    if x.ndim == 1:  # one run: math on floats, faster than numpy on a scalar
        x1, x2, x3 = x.tolist()
        return physical(x1, x2, x3, stroke(servo))
    with np.errstate(invalid="ignore"):
        return np.all(np.isfinite(x), axis=-1) & (np.abs(x[..., 2]) <= stroke(servo))


def state_fault(x: Any, servo: ServoParams) -> str | None:
    """Why a single run's state is not physical.

    Args:
        x: the state [x1, x2, x3].
        servo: the nominal parameters.

    Returns:
        One phrase, or None for a physical state.
    """
    values = [float(v) for v in np.asarray(x, dtype=np.float64).reshape(3)]
    if not all(math.isfinite(v) for v in values):
        return "the plant state is not finite"
    half = float(stroke(servo))
    if abs(values[2]) > half:
        return f"the rod left the stroke (|x3| = {abs(values[2]):.6g} m > {half:.6g} m)"
    return None


@dataclass(frozen=True)
class MeasurementRanges:
    """The physical ranges of the measurements a node receives: |x3| <= stroke, |x1| <= P_s."""

    stroke: float
    pressure: float

    @classmethod
    def of(cls, servo: ServoParams) -> MeasurementRanges:
        """The ranges of the servo ``servo``.

        Args:
            servo: The servo parameters.

        Returns:
            The half stroke [m] and the supply pressure P_s [Pa] as floats.
        """
        return cls(float(stroke(servo)), float(servo.Ps))

    def position_error(self, x3: float) -> str | None:
        """Why a measured rod position is impossible.

        Args:
            x3: the position [m].

        Returns:
            One phrase, or None within the stroke.
        """
        if abs(x3) <= self.stroke:
            return None
        return f"rod position {x3:.6g} m outside the stroke [-{self.stroke:g}, {self.stroke:g}] m"

    def pressure_error(self, x1: float) -> str | None:
        """Why a measured pressure difference is impossible.

        Args:
            x1: the pressure difference [Pa].

        Returns:
            One phrase, or None within +-P_s.
        """
        if abs(x1) <= self.pressure:
            return None
        return (f"pressure difference {x1:.6g} Pa beyond +-P_s = +-{self.pressure:g} Pa")


__all__ = ["RATED_CURRENT", "MeasurementRanges", "physical", "physical_state", "rated",
           "state_fault", "stroke"]
