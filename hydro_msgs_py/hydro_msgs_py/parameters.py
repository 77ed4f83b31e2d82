"""A parameter's value refused in one line: ParameterError, and the numeric checks behind it.

The cores, the node runtime and the strict loading of a scenario all raise this one type, which
the command line catches (docs/interfaces.md, "Parameters"). A value may be a float or a numpy
array (one value per run of a batch).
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
    """A parameter with a bad value.

    The message is one line naming it and what is allowed: ``parameter 'Te' = -1.0 is invalid:
    allowed a finite number > 0``.

    Args:
        name: the parameter's name (dotted, as declared).
        value: the value refused.
        allowed: what is allowed, as the line ends ("a finite number > 0").
    """

    def __init__(self, name: str, value: object, allowed: str) -> None:
        super().__init__(f"parameter '{name}' = {value!r} is invalid: allowed {allowed}")
        self.name = name
        self.value = value
        self.allowed = allowed


def as_scalar(name: str, value: Any) -> Scalar:
    """A parameter's value as a float (or a float array, for a batch).

    Args:
        name: the parameter's name, for the error.
        value: the value.

    Returns:
        A float, or a float64 array for an array value.

    Raises:
        ParameterError: a bool, something that is not a number, or a non-finite value.
    """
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
    """A finite number > 0 (every element, for a batch).

    Args:
        name: the parameter's name, for the error.
        value: the value.

    Returns:
        The value as :func:`as_scalar` gives it.

    Raises:
        ParameterError: the value is not a finite number > 0.
    """
    v = as_scalar(name, value)
    if not np.all(np.asarray(v) > 0.0):
        raise ParameterError(name, value, "a finite number > 0")
    return v


def require_nonnegative(name: str, value: Any) -> Scalar:
    """A finite number >= 0 (every element, for a batch).

    Args:
        name: the parameter's name, for the error.
        value: the value.

    Returns:
        The value as :func:`as_scalar` gives it.

    Raises:
        ParameterError: the value is not a finite number >= 0.
    """
    v = as_scalar(name, value)
    if not np.all(np.asarray(v) >= 0.0):
        raise ParameterError(name, value, "a finite number >= 0")
    return v


def sample_period(params: Mapping[str, Any]) -> float:
    """The control period T_e, checked.

    Args:
        params: flat parameters; ``Te`` [s], DEFAULT_TE (the paper's 20 us) when absent.

    Returns:
        T_e [s].

    Raises:
        ParameterError: Te is not a finite number > 0, or an array (one Te serves all runs).
    """
    te = require_positive("Te", params.get("Te", DEFAULT_TE))
    if np.ndim(te) != 0:
        raise ParameterError("Te", te, "one number shared by all runs")
    return float(te)
