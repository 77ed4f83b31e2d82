"""Elementwise functions that take a float or an array and keep its kind: a float goes to `math`,
an array to numpy (docs/design.md, "One code path for one run and a batch"). tanh may differ
from numpy's in the last bit, so a batch and a single run agree bit for bit only for sign() laws.
"""

from __future__ import annotations

import math
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray

Array = NDArray[Any]  # float64 in practice; numpy's results type as floating[Any]


@overload
def sign(x: float) -> float: ...
@overload
def sign(x: Array) -> Array: ...
def sign(x: float | Array) -> float | Array:
    """sign(x) with sign(0) = 0 (and sign(nan) = nan), as numpy's.

    Args:
        x: A float or an array.

    Returns:
        -1, 0 or 1 (nan for nan), of the kind of ``x``.
    """
    if isinstance(x, float):
        return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else x * 0.0)
    return np.sign(x)


@overload
def sqrt(x: float) -> float: ...
@overload
def sqrt(x: Array) -> Array: ...
def sqrt(x: float | Array) -> float | Array:
    """Square root of a non-negative argument.

    Args:
        x: A float or an array, >= 0.

    Returns:
        sqrt(x), of the kind of ``x`` (a negative float raises ValueError, an array gives nan).
    """
    if isinstance(x, float):
        return math.sqrt(x)
    return np.sqrt(x)


@overload
def tanh(x: float) -> float: ...
@overload
def tanh(x: Array) -> Array: ...
def tanh(x: float | Array) -> float | Array:
    """Hyperbolic tangent.

    Args:
        x: A float or an array.

    Returns:
        tanh(x), of the kind of ``x``.
    """
    if isinstance(x, float):
        return math.tanh(x)
    return np.tanh(x)


@overload
def absolute(x: float) -> float: ...
@overload
def absolute(x: Array) -> Array: ...
def absolute(x: float | Array) -> float | Array:
    """|x|.

    Args:
        x: A float or an array.

    Returns:
        |x|, of the kind of ``x``.
    """
    if isinstance(x, float):
        return abs(x)
    return np.abs(x)


def clamped(x: float | Array, bound: float) -> tuple[float | Array, bool | NDArray[np.bool_]]:
    """(x clipped to +-bound, whether the clip acted); x within comes back bit for bit.

    Args:
        x: A float or an array.
        bound: The bound, >= 0.

    Returns:
        The clipped value and whether the clip acted (a bool array for an array).
    """
    if isinstance(x, float):
        return (bound, True) if x > bound else ((-bound, True) if x < -bound else (x, False))
    return np.clip(x, -bound, bound), np.abs(x) > bound


def negative_part_clamped(arg: float | Array) -> tuple[float | Array, bool | NDArray[np.bool_]]:
    """(max(arg, 0), arg < 0): the square-root guard.

    Args:
        arg: The argument of a square root, a float or an array.

    Returns:
        The argument raised to 0 where negative, and where it was (a bool array for an array).
    """
    if isinstance(arg, float):
        return (0.0, True) if arg < 0.0 else (arg, False)
    return np.maximum(arg, 0.0), arg < 0.0
