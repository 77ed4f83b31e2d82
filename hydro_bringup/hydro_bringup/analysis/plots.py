"""PNG plots of one run or several overlaid (matplotlib, Agg backend: no display needed).

Units as the paper plots them (cm, bar, mA, m/s, s); one run: truth solid, estimate dashed;
several: one colour per run. Each ``*_plot`` writes one PNG and returns its path, or None when
no run has the data it needs. The files a report holds: docs/analysis.md, "Reading a report".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from hydro_bringup.analysis.bagdata import Array, RunData  # noqa: E402
from hydro_bringup.analysis.metrics import PA_PER_BAR  # noqa: E402

CM, MA = 100.0, 1000.0
DPI = 110
ZOOM_FRACTION = 0.4
"""The position plot's inset shows the last 40 % of the run: the steady state."""


def _colour(i: int) -> str:
    return f"C{i % 10}"


def _label(run: RunData, what: str, several: bool) -> str:
    return f"{run.name}: {what}" if several else what


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def zoom_inset(ax: Axes, runs: Sequence[RunData], fraction: float = ZOOM_FRACTION) -> Axes | None:
    """An inset of the position over the last ``fraction`` of the longest run: the steady state.

    Its y range spans the positions in that window (at least +-0.2 mm), so that the residual
    error and the chattering show; the reference is drawn when it falls in the range.
    """
    longest = max(runs, key=lambda r: r.samples)
    if longest.samples < 10:
        return None
    t0 = float(longest.t[int((1.0 - fraction) * longest.samples)])
    inset = ax.inset_axes((0.45, 0.12, 0.52, 0.45))
    low, high = math.inf, -math.inf
    for i, run in enumerate(runs):
        keep = run.t >= t0
        x3 = run.position[keep]
        inset.plot(run.t[keep], x3 * CM, color=_colour(i), lw=0.9)
        finite = x3[np.isfinite(x3)]
        if finite.size:
            low, high = min(low, float(finite.min())), max(high, float(finite.max()))
    if not math.isfinite(low):
        inset.remove()
        return None
    pad = max(0.15 * (high - low), 2e-4)
    low, high = low - pad, high + pad
    for ref in sorted({r.x3_ref for r in runs}):
        if low <= ref <= high:
            inset.axhline(ref * CM, color="k", lw=0.6, ls=":")
    inset.set_xlim(t0, float(longest.t[-1]))
    inset.set_ylim(low * CM, high * CM)
    inset.tick_params(labelsize=7)
    inset.set_title(f"last {fraction * 100:g} % (zoom)", fontsize=7)
    ax.indicate_inset_zoom(inset, edgecolor="0.4")
    return inset


TAIL_FRACTION = 0.1
"""The steady-state plots show the report's tail window, the last 10 % of the run."""


def series_inset(
    ax: Axes, t: Array, series: Sequence[tuple[Array, str]], min_span: float,
    fraction: float = TAIL_FRACTION, bounds: tuple[float, float, float, float] = (
        0.5, 0.12, 0.47, 0.42),
) -> Axes | None:
    """An inset of (values, colour) series over the last ``fraction`` of t, its y range fitted
    to them (at least ``min_span``), so that a band or a drift in the steady state shows;
    ``bounds``: where in ``ax`` (axes fractions x, y, width, height)."""
    if t.size < 10:
        return None
    start = int((1.0 - fraction) * t.size)
    inset = ax.inset_axes(bounds)
    low, high = math.inf, -math.inf
    for values, colour in series:
        window = values[start:]
        inset.plot(t[start:], window, color=colour, lw=0.7)
        finite = window[np.isfinite(window)]
        if finite.size:
            low, high = min(low, float(finite.min())), max(high, float(finite.max()))
    if not math.isfinite(low):
        inset.remove()
        return None
    middle, half = 0.5 * (low + high), max(0.6 * (high - low), 0.5 * min_span)
    inset.set_xlim(float(t[start]), float(t[-1]))
    inset.set_ylim(middle - half, middle + half)
    inset.ticklabel_format(useOffset=False)
    inset.tick_params(labelsize=7)
    inset.set_title(f"last {fraction * 100:g} % (zoom)", fontsize=7)
    return inset


def position_axes(
    ax: Axes, runs: Sequence[RunData], zoom: bool = True, estimate: bool = True
) -> None:
    """x3 (and z3 for one run) and the reference, in cm."""
    several = len(runs) > 1
    for i, run in enumerate(runs):
        what = "x3 (truth)" if run.has_truth else "x3 (measured)"
        ax.plot(
            run.t, run.position * CM, color=_colour(i), lw=1.0, label=_label(run, what, several)
        )
        if estimate and run.z_hat is not None and not several:
            ax.plot(run.t, run.z_hat[:, 2] * CM, color="C1", lw=0.9, ls="--", label="z3 (observer)")
    refs = sorted({r.x3_ref for r in runs})
    for ref in refs:
        ax.axhline(ref * CM, color="k", lw=0.7, ls=":", label=f"x3ref = {ref * CM:g} cm")
    ax.set_ylabel("position [cm]")
    ax.set_xlabel("t [s]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    if zoom:
        zoom_inset(ax, runs)


def position_plot(runs: Sequence[RunData], path: Path, zoom: bool = True) -> Path:
    """Position x3 and the reference, with a zoom inset of the steady state."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    position_axes(ax, runs, zoom)
    ax.set_title("Rod position")
    return _save(fig, path)


def current_axes(ax: Axes, runs: Sequence[RunData], zoom: bool = False) -> bool:
    """u commanded (applied, redrive) in mA; ``zoom``: an inset of the tail (one run)."""
    several = len(runs) > 1
    drawn = False
    for i, run in enumerate(runs):
        if run.u is None:
            continue
        drawn = True
        ax.plot(
            run.t, run.u * MA, color=_colour(i), lw=0.7, label=_label(run, "u commanded", several)
        )
        applied = run.applied_current()
        if run.u_max and applied is not None and not several:
            ax.plot(
                run.t,
                applied * MA,
                color="C2",
                lw=2.4,
                alpha=0.5,
                zorder=1,
                label="u applied (saturated)",
            )
        if run.u_max:
            ax.axhline(run.u_max * MA, color=_colour(i), lw=0.6, ls=":")
            ax.axhline(-run.u_max * MA, color=_colour(i), lw=0.6, ls=":")
        if run.u_redrive is not None:
            ax.plot(
                run.t,
                run.u_redrive * MA,
                color="C3" if not several else _colour(i),
                lw=0.7,
                ls="--",
                label=_label(run, "u redrive (not applied)", several),
            )
    ax.set_ylabel("valve current [mA]")
    ax.set_xlabel("t [s]")
    ax.grid(True, alpha=0.3)
    if drawn:
        ax.legend(loc="upper left", fontsize=8)
        u = runs[0].u
        if zoom and not several and u is not None:
            series_inset(ax, runs[0].t, [(u * MA, _colour(0))], min_span=0.01)
    return drawn


def current_plot(runs: Sequence[RunData], path: Path) -> Path | None:
    """Commanded (and, with a saturation, applied) valve current, the tail zoomed."""
    if all(r.u is None for r in runs):
        return None
    fig, ax = plt.subplots(figsize=(8, 4))
    current_axes(ax, runs, zoom=True)
    ax.set_title("Servo-valve current")
    return _save(fig, path)


def _state_axes(
    ax: Axes, runs: Sequence[RunData], index: int, scale: float, truth: str, est: str
) -> bool:
    several = len(runs) > 1
    drawn = False
    for i, run in enumerate(runs):
        values = run.x[:, index]
        if np.any(np.isfinite(values)):
            drawn = True
            ax.plot(
                run.t, values * scale, color=_colour(i), lw=1.0, label=_label(run, truth, several)
            )
        if run.z_hat is not None:
            drawn = True
            ax.plot(
                run.t,
                run.z_hat[:, index] * scale,
                color="C1" if not several else _colour(i),
                lw=0.9,
                ls="--",
                label=_label(run, est, several),
            )
    ax.set_xlabel("t [s]")
    ax.grid(True, alpha=0.3)
    if drawn:
        ax.legend(loc="best", fontsize=8)
    return drawn


def pressure_axes(ax: Axes, runs: Sequence[RunData]) -> bool:
    drawn = _state_axes(ax, runs, 0, 1.0 / PA_PER_BAR, "x1 (truth)", "z~1 (observer)")
    ax.set_ylabel("pressure difference [bar]")
    return drawn


def velocity_axes(ax: Axes, runs: Sequence[RunData]) -> bool:
    drawn = _state_axes(ax, runs, 1, 1.0, "x2 (truth)", "z~2 (observer)")
    ax.set_ylabel("velocity [m/s]")
    return drawn


def pressure_plot(runs: Sequence[RunData], path: Path) -> Path | None:
    """Pressure difference x1 (truth) and its estimate z~1, in bar."""
    fig, ax = plt.subplots(figsize=(8, 4))
    if not pressure_axes(ax, runs):
        plt.close(fig)
        return None
    ax.set_title("Load pressure difference: truth and estimate")
    return _save(fig, path)


def velocity_plot(runs: Sequence[RunData], path: Path) -> Path | None:
    """Rod velocity x2 (truth) and its estimate z~2."""
    fig, ax = plt.subplots(figsize=(8, 4))
    if not velocity_axes(ax, runs):
        plt.close(fig)
        return None
    ax.set_title("Rod velocity: truth and estimate")
    return _save(fig, path)


def estimation_errors(run: RunData) -> Array | None:
    """z~ - x per sample ([e1 Pa, e2 m/s, e3 m]), or None without an estimate or a truth."""
    if run.z_hat is None or not run.has_truth:
        return None
    return np.asarray(run.z_hat - run.x)


def error_plot(runs: Sequence[RunData], path: Path) -> Path | None:
    """Estimation errors z3 - x3 [mm], z~2 - x2 [m/s], z~1 - x1 [bar], one panel each."""
    errors: list[tuple[RunData, Array]] = []
    for run in runs:
        e = estimation_errors(run)
        if e is not None:
            errors.append((run, e))
    if not errors:
        return None
    several = len(runs) > 1
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    panels = (
        (2, 1000.0, "z3 - x3 [mm]"),
        (1, 1.0, "z~2 - x2 [m/s]"),
        (0, 1.0 / PA_PER_BAR, "z~1 - x1 [bar]"),
    )
    for ax, (index, scale, label) in zip(axes, panels, strict=True):
        for i, (run, e) in enumerate(errors):
            ax.plot(
                run.t,
                e[:, index] * scale,
                color=_colour(i),
                lw=0.8,
                label=run.name if several else None,
            )
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    if several:
        axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title("Estimation errors (observer - truth)")
    return _save(fig, path)


def steady_plot(runs: Sequence[RunData], path: Path,
                fraction: float = TAIL_FRACTION) -> Path | None:
    """The tail window alone, each panel on its own scale: x3 - x3ref [um], u [mA] and, with
    an estimate and the truth, z~2 - x2 [m/s] and z~1 - x1 [bar]. A constant reads as a line,
    a band as a band."""
    longest = max(runs, key=lambda r: r.samples)
    if longest.samples < 10:
        return None
    # (label, smallest y span shown: rounding-level wiggles stay flat, (runs' series))
    panels: list[tuple[str, float, list[tuple[RunData, Array]]]] = [
        ("x3 - x3ref [um]", 0.1, [(r, (r.position - r.x3_ref) * 1e6) for r in runs])]
    if any(r.u is not None for r in runs):
        panels.append(("u commanded [mA]", 0.01,
                       [(r, r.u * MA) for r in runs if r.u is not None]))
    errors = [(r, e) for r in runs if (e := estimation_errors(r)) is not None]
    if errors:
        panels.append(("z~2 - x2 [m/s]", 1e-4, [(r, e[:, 1]) for r, e in errors]))
        panels.append(("z~1 - x1 [bar]", 0.01, [(r, e[:, 0] / PA_PER_BAR) for r, e in errors]))
    several = len(runs) > 1
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.1 * len(panels) + 0.6), sharex=True)
    for ax, (label, span, lines) in zip(np.atleast_1d(axes), panels, strict=True):
        low, high = math.inf, -math.inf
        for run, values in lines:
            start = int((1.0 - fraction) * run.samples)
            window = values[start:]
            ax.plot(run.t[start:], window, color=_colour(runs.index(run)), lw=0.7,
                    label=run.name if several else None)
            finite = window[np.isfinite(window)]
            if finite.size:
                low, high = min(low, float(finite.min())), max(high, float(finite.max()))
        if math.isfinite(low):
            middle, half = 0.5 * (low + high), max(0.55 * (high - low), 0.5 * span)
            ax.set_ylim(middle - half, middle + half)
        ax.ticklabel_format(useOffset=False)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, alpha=0.3)
    first = np.atleast_1d(axes)
    if several:
        first[0].legend(fontsize=8)
    first[-1].set_xlabel("t [s]")
    first[0].set_title(f"Steady state: the last {fraction * 100:g} % of the run, sample by sample")
    return _save(fig, path)


PLOTS = {
    "position": position_plot,
    "current": current_plot,
    "pressure": pressure_plot,
    "velocity": velocity_plot,
    "errors": error_plot,
    "steady": steady_plot,
}
"""Plot name -> function, in the order a report shows them."""


def run_plots(runs: Sequence[RunData], out: Path, prefix: str = "") -> dict[str, Path]:
    """Every plot of PLOTS for ``runs``, written as out/<prefix><name>.png; name -> path."""
    written: dict[str, Path] = {}
    for name, plot in PLOTS.items():
        path = plot(runs, out / f"{prefix}{name}.png")
        if path is not None:
            written[name] = path
    return written
