"""The sweep's points: a grid (every combination of the axes' values) or a Monte-Carlo sample
(uniform within each axis' range, seeded) over the scenario's parameters (docs/analysis.md,
Sweep)."""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence

import numpy as np

PLANT_AXES = ("d", "dk_l", "B_scale", "Ps_scale")
"""The plant's: d [m/s], dk_l [N/m], and B and Ps as multiples of the nominal model."""
SENSOR_AXES = ("noise_std", "quantization", "seed")
"""The encoder's: noise [m RMS], quantization [m], the noise's seed."""
REFERENCE_AXES = ("x3_ref",)
"""The controller's reference [m]; any other name is a field of the controller (a gain)."""

Point = dict[str, float]


def parse_axis(text: str) -> tuple[str, list[float]]:
    """'NAME=v1,v2,...' or 'NAME=lo:hi:n' (n values from lo to hi) -> (NAME, values).

    Raises:
        ValueError: one line, for text of neither form.
    """
    name, sep, values = text.partition("=")
    name = name.strip()
    try:
        if not sep or not name:
            raise ValueError
        if ":" in values:
            lo, hi, n = values.split(":")
            if int(n) < 1:
                raise ValueError
            out = [float(v) for v in np.linspace(float(lo), float(hi), int(n))]
        else:
            out = [float(v) for v in values.split(",")]
    except ValueError:
        raise ValueError(f"--axis {text!r}: expected NAME=v1,v2,... or NAME=lo:hi:n") from None
    if not all(np.isfinite(out)):
        raise ValueError(f"--axis {text!r}: values must be finite numbers")
    return name, out


def grid(axes: Mapping[str, Sequence[float]]) -> list[Point]:
    """Every combination, the last axis fastest."""
    names = list(axes)
    return [dict(zip(names, values, strict=True))
            for values in itertools.product(*(axes[n] for n in names))]


def monte_carlo(axes: Mapping[str, Sequence[float]], samples: int, seed: int = 0) -> list[Point]:
    """``samples`` points, each axis uniform in [min, max] of its values (a seed axis takes
    integers), from numpy's PCG64 seeded with ``seed``."""
    rng = np.random.default_rng(seed)
    columns = {}
    for name, values in axes.items():
        lo, hi = min(values), max(values)
        if name == "seed":
            columns[name] = rng.integers(int(lo), int(hi) + 1, samples).astype(float)
        else:
            columns[name] = rng.uniform(lo, hi, samples)
    return [{n: float(columns[n][i]) for n in axes} for i in range(samples)]
