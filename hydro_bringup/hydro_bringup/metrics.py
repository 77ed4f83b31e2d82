"""Run metrics a control engineer reads first, from sampled signals (pure numpy).

Definitions (also in docs/analysis.md):
- steady-state error: mean of x3 - x3ref over the last `tail` fraction of the run (default 10 %);
- settling time (2 %, 5 %): first time after which |x3 - x3ref| stays within that fraction of the
  step |x3ref - x3(0)|; NaN if it never settles;
- overshoot: max(0, max over the run of (x3 - x3ref) sign(step)) / |step|, in percent;
- chattering index: mean |u_k - u_{k-1}| over the tail divided by the tail's RMS current, i.e. the
  relative sample-to-sample current jump (0 for a smooth current, 2 for a full-amplitude
  bang-bang at every sample);
- time in saturation: samples with the valve saturated, times Te.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from hydro_plant.params import Array


@dataclass(frozen=True)
class RunMetrics:
    """One run's figures, SI units (settling in s, overshoot in %)."""

    steady_state_error: float
    settling_time_2pct: float
    settling_time_5pct: float
    overshoot_pct: float
    rms_current: float
    peak_current: float
    chattering_index: float
    time_in_saturation: float
    final_position: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def settling_time(t: Array, x3: Array, x3_ref: float, band: float) -> float:
    """First t after which |x3 - x3ref| <= band |x3ref - x3(0)| for good; NaN if never."""
    step = abs(x3_ref - x3[0])
    if step == 0.0:
        return 0.0
    outside = np.flatnonzero(np.abs(x3 - x3_ref) > band * step)
    if outside.size == 0:
        return float(t[0])
    last = int(outside[-1])
    return float("nan") if last + 1 >= t.size else float(t[last + 1])


def run_metrics(
    t: Array, x3: Array, u: Array, x3_ref: float, te: float,
    saturated_samples: int = 0, tail: float = 0.1,
) -> RunMetrics:
    """Metrics of one run from its time base, position and commanded current."""
    n_tail = max(2, int(round(tail * t.size)))
    e_tail = x3[-n_tail:] - x3_ref
    u_tail = u[-n_tail:]
    step = x3_ref - x3[0]
    over = np.max((x3 - x3_ref) * np.sign(step)) if step != 0.0 else 0.0
    rms_tail = float(np.sqrt(np.mean(u_tail**2)))
    chatter = float(np.mean(np.abs(np.diff(u_tail))) / rms_tail) if rms_tail > 0 else 0.0
    return RunMetrics(
        steady_state_error=float(np.mean(e_tail)),
        settling_time_2pct=settling_time(t, x3, x3_ref, 0.02),
        settling_time_5pct=settling_time(t, x3, x3_ref, 0.05),
        overshoot_pct=float(max(0.0, over) / abs(step) * 100.0) if step != 0.0 else 0.0,
        rms_current=float(np.sqrt(np.mean(u**2))),
        peak_current=float(np.max(np.abs(u))),
        chattering_index=chatter,
        time_in_saturation=saturated_samples * te,
        final_position=float(x3[-1]),
    )
