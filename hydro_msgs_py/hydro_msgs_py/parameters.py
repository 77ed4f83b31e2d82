"""A parameter's value refused in one line: ParameterError, and the numeric checks behind it.

Every layer refuses a bad value with the same exception and the same line, ``parameter 'Te' =
-1.0 is invalid: allowed a finite number > 0``: the cores when they are built, the node runtime
when it declares a parameter, the strict loading of a scenario before a run. It sits in the
contract, below all of them, so that each raises the one type the command line catches.

A value may be a float or a numpy array (one value per run of a batch).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[Any]  # float64 in practice; numpy's results type as floating[Any]
Scalar = float | Array

DEFAULT_TE = 2e-5
"""The paper's control period T_e = 20 us."""


class ParameterError(ValueError):
    """A parameter with a bad value; the message is one line naming it and what is allowed."""

    def __init__(self, name: str, value: object, allowed: str) -> None:
        super().__init__(f"parameter '{name}' = {value!r} is invalid: allowed {allowed}")
        self.name = name
        self.value = value
        self.allowed = allowed


def as_scalar(name: str, value: Any) -> Scalar:
    """Convert a parameter value to a float (or float array), rejecting non-numbers."""
    if isinstance(value, bool):
        raise ParameterError(name, value, "a real number")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "a real number") from None
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, value, "a finite real number")
    return float(arr) if arr.ndim == 0 else arr


def require_positive(name: str, value: Any) -> Scalar:
    """A finite number > 0 (all elements, for a batch)."""
    v = as_scalar(name, value)
    if not np.all(np.asarray(v) > 0.0):
        raise ParameterError(name, value, "a finite number > 0")
    return v


def require_nonnegative(name: str, value: Any) -> Scalar:
    """A finite number >= 0 (all elements, for a batch)."""
    v = as_scalar(name, value)
    if not np.all(np.asarray(v) >= 0.0):
        raise ParameterError(name, value, "a finite number >= 0")
    return v


def sample_period(params: Mapping[str, Any]) -> float:
    """The control period T_e [s] (20 us in the paper), checked."""
    te = require_positive("Te", params.get("Te", DEFAULT_TE))
    if np.ndim(te) != 0:
        raise ParameterError("Te", te, "one number shared by all runs")
    return float(te)
