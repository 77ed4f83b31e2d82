"""The sweep's pictures: per pair of axes, the worst point over the other axes as a heat map
(matplotlib PNG): the tail's max error, the tail current's peak to peak, and the outcome."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

OUTCOMES = ("fails", "holds", "holds_smooth")
SHOWN = (("tail_error_max", 1e3, "max |x3 - x3ref| over the tail [mm] (log10)"),
         ("tail_current_peak_to_peak", 1e3, "tail current peak to peak [mA] (log10)"),
         ("outcome", 1.0, "worst outcome: 0 fails, 1 holds, 2 holds and smooth"))


def _worst(rows: Sequence[dict[str, Any]], key: str) -> float:
    if key == "outcome":
        return float(min(OUTCOMES.index(r["outcome"]) for r in rows))
    values = [float(r[key]) for r in rows]
    return max(values) if values else math.nan


def heat_maps(rows: Sequence[dict[str, Any]], axes: Sequence[str], out: Path) -> list[Path]:
    """One PNG per pair of axes with more than one value (none for a single axis)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    varied = [a for a in axes if len({r[a] for r in rows}) > 1]
    written = []
    for a, b in itertools.combinations(varied, 2):
        xs, ys = sorted({r[a] for r in rows}), sorted({r[b] for r in rows})
        fig, panels = plt.subplots(1, len(SHOWN), figsize=(5 * len(SHOWN), 4))
        for ax, (key, scale, label) in zip(panels, SHOWN, strict=True):
            grid = np.full((len(ys), len(xs)), math.nan)
            for i, y in enumerate(ys):
                for j, x in enumerate(xs):
                    here = [r for r in rows if r[a] == x and r[b] == y]
                    if here:
                        grid[i, j] = _worst(here, key) * scale
            if key != "outcome":
                with np.errstate(divide="ignore"):
                    grid = np.log10(np.maximum(grid, 1e-6))
            image = ax.imshow(grid, origin="lower", aspect="auto",
                              cmap="RdYlGn" if key == "outcome" else "viridis")
            feasible = np.array([[all(r["feasible"] for r in rows if r[a] == x and r[b] == y)
                                  for x in xs] for y in ys])
            for i, j in zip(*np.nonzero(~feasible), strict=True):
                ax.text(j, i, "infeasible", ha="center", va="center", fontsize=6, color="w")
            ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs], fontsize=7)
            ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys], fontsize=7)
            ax.set_xlabel(a)
            ax.set_ylabel(b)
            ax.set_title(label, fontsize=8)
            fig.colorbar(image, ax=ax)
        fig.tight_layout()
        path = out / f"sweep_{a}_{b}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written
