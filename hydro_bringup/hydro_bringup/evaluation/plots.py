"""The scorecard's plots: per case, every contestant's position error and current (PNG)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from hydro_bringup.evaluation.runner import Record


def case_plot(case: str, title: str, runs: Mapping[str, Record], path: Path) -> Path:
    """x3 - x3ref [mm] and u [mA] of each contestant over time, one figure for ``case``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_e, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for name, r in runs.items():
        ax_e.plot(r.t, (r.x3 - r.reference) * 1e3, label=name, lw=0.8)
        ax_u.plot(r.t, r.u * 1e3, label=name, lw=0.6)
    ax_e.set_ylabel("x3 - x3ref [mm]")
    ax_e.set_ylim(-20, 20)
    ax_e.grid(True, alpha=0.3)
    ax_u.set_ylabel("u [mA]")
    ax_u.set_xlabel("t [s]")
    ax_u.grid(True, alpha=0.3)
    ax_e.legend(fontsize=7, loc="upper right")
    ax_e.set_title(f"{case}: {title}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
