"""Run metrics from sampled signals (pure numpy): steady-state error, settling time, overshoot,
chattering index, time in saturation, tail variation; definitions in docs/analysis.md,
"Metric definitions".
"""

from __future__ import annotations

import math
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
    n_tail = tail_length(t.size, tail)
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


def tail_length(samples: int, tail: float = 0.1) -> int:
    """Samples in the tail window, as run_metrics counts them: max(2, round(tail * samples))."""
    return max(2, int(round(tail * samples)))


def saturated_samples(u: Array, u_max: float) -> int:
    """Samples whose commanded current the valve clips to +-u_max (0 when u_max <= 0: off).

    The same test as the plant's saturation: the applied current clip(u, -u_max, u_max)
    differs from u.
    """
    if u_max <= 0.0:
        return 0
    return int(np.count_nonzero(np.clip(u, -u_max, u_max) != u))


def tail_variation(signal: Array, tail: float = 0.1) -> dict[str, float]:
    """How still a signal is over the tail: its mean and peak to peak, and the peak to peak and
    RMS of its sample-to-sample change s_k - s_{k-1} (a band that switches every sample has a
    step peak to peak of twice its width; a smooth signal's is ~0). Missing samples (NaN) are
    left out; NaN where nothing is left."""
    s = np.asarray(signal, dtype=np.float64)
    s_tail = s[-tail_length(s.size, tail):]
    steps = np.diff(s_tail)
    kept, moved = s_tail[np.isfinite(s_tail)], steps[np.isfinite(steps)]
    nan = math.nan
    return {
        "mean": float(np.mean(kept)) if kept.size else nan,
        "peak_to_peak": float(np.ptp(kept)) if kept.size else nan,
        "step_peak_to_peak": float(np.ptp(moved)) if moved.size else nan,
        "step_rms": float(np.sqrt(np.mean(moved**2))) if moved.size else nan,
    }


PA_PER_BAR = 1.0e5


@dataclass(frozen=True)
class ObserverMetrics:
    """Estimation errors of the observer against the plant's truth, over the tail window.

    e3 = z3 - x3, e2 = z~2 - x2, e1 = z~1 - x1 (z~ of eq. (40), the estimate the controller
    gets). Section 4 of the paper predicts z3 -> x3, z~2 -> x2 + d (so the mean e2 is the
    perturbation d) and z~1 -> x1 with a constant offset (33 bar in Figure 6).
    """

    position_error_mean_abs: float  # mean |e3| [m]
    position_error_max_abs: float  # max |e3| [m]
    velocity_error_mean: float  # mean e2 [m/s]
    pressure_error_mean_bar: float  # mean e1 [bar]
    position_error_max_abs_run: float  # max |e3| over the whole run [m]

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def observer_metrics(x: Array, z_hat: Array, tail: float = 0.1) -> ObserverMetrics:
    """Observer errors from the truth x[k] = [x1, x2, x3] and the estimate z~[k] = [z~1, z~2, z3].
    """
    e = np.asarray(z_hat, dtype=np.float64) - np.asarray(x, dtype=np.float64)
    n_tail = tail_length(e.shape[0], tail)
    e_tail = e[-n_tail:]
    return ObserverMetrics(
        position_error_mean_abs=float(np.mean(np.abs(e_tail[:, 2]))),
        position_error_max_abs=float(np.max(np.abs(e_tail[:, 2]))),
        velocity_error_mean=float(np.mean(e_tail[:, 1])),
        pressure_error_mean_bar=float(np.mean(e_tail[:, 0]) / PA_PER_BAR),
        position_error_max_abs_run=float(np.max(np.abs(e[:, 2]))),
    )


def current_metrics(u: Array, tail: float = 0.1) -> dict[str, float]:
    """RMS and peak current [A] and the chattering index of a current alone (as run_metrics)."""
    u = np.asarray(u, dtype=np.float64)
    u_tail = u[-tail_length(u.size, tail):]
    rms_tail = float(np.sqrt(np.mean(u_tail**2)))
    chatter = float(np.mean(np.abs(np.diff(u_tail))) / rms_tail) if rms_tail > 0 else 0.0
    return {
        "rms_current": float(np.sqrt(np.mean(u**2))),
        "peak_current": float(np.max(np.abs(u))),
        "chattering_index": chatter,
    }


class RunningMetrics:
    """:func:`run_metrics` in one pass and constant memory, for runs too long to keep.

    Fed the run's series in order (``add(k, x3, u)``: the sample, its position, its current as
    run_metrics gets them); the time base is t = k Te and the tail window is the last
    ``tail_length(samples)`` of the ``samples`` the run was planned for (run_metrics counts the
    recorded ones: the same in lockstep). Sums are accumulated one by one, so the results agree
    with run_metrics to rounding (numpy sums pairwise), not bit for bit.
    """

    def __init__(self, samples: int, x3_ref: float, te: float, tail: float = 0.1) -> None:
        self.x3_ref, self.te = x3_ref, te
        self.tail_from = samples - tail_length(samples, tail)
        self.count = 0
        self.first_k = 0
        self.step = 0.0
        self.final = math.nan
        self.sum_u2, self.peak = 0.0, 0.0
        self.over = -math.inf
        self.tail_n, self.tail_e, self.tail_u2, self.tail_du, self.tail_dn = 0, 0.0, 0.0, 0.0, 0
        self.prev_u: float | None = None
        # per band: (outside now, k of the first sample back inside after the last excursion)
        self.bands = {0.02: [False, -1, False], 0.05: [False, -1, False]}  # [out, k, ever out]

    def add(self, k: int, x3: float, u: float) -> None:
        if self.count == 0:
            self.first_k, self.step = k, self.x3_ref - x3
        self.count += 1
        self.final = x3
        self.sum_u2 += u * u
        self.peak = max(self.peak, abs(u))
        if self.step != 0.0:
            self.over = max(self.over, (x3 - self.x3_ref) * math.copysign(1.0, self.step))
        for band, state in self.bands.items():
            if abs(x3 - self.x3_ref) > band * abs(self.step):
                state[0], state[2] = True, True
            elif state[0]:
                state[0], state[1] = False, k
        if k >= self.tail_from:
            self.tail_n += 1
            self.tail_e += x3 - self.x3_ref
            self.tail_u2 += u * u
            if self.prev_u is not None and self.tail_n > 1:
                self.tail_du += abs(u - self.prev_u)
                self.tail_dn += 1
        self.prev_u = u

    def extend(self, ks: Array, x3s: Array, us: Array) -> None:
        """``add`` for each sample of ordered arrays, in numpy (no Python object per sample)."""
        ks, x3s, us = (np.asarray(a) for a in (ks, x3s, us))
        if not ks.size:
            return
        if self.count == 0:
            self.first_k, self.step = int(ks[0]), self.x3_ref - float(x3s[0])
        self.count += int(ks.size)
        self.final = float(x3s[-1])
        self.sum_u2 += float(np.sum(us * us))
        self.peak = max(self.peak, float(np.max(np.abs(us))))
        e = x3s - self.x3_ref
        if self.step != 0.0:
            self.over = max(self.over, float(np.max(e * math.copysign(1.0, self.step))))
        for band, state in self.bands.items():
            outside = np.flatnonzero(np.abs(e) > band * abs(self.step))
            if outside.size:
                last = int(outside[-1])
                state[2] = True
                state[0] = last == ks.size - 1
                if not state[0]:
                    state[1] = int(ks[last + 1])
            elif state[0]:
                state[0], state[1] = False, int(ks[0])
        tail = ks >= self.tail_from
        if tail.any():
            ut = us[tail]
            prev = self.prev_u if self.tail_n > 0 else None  # the tail is a suffix
            self.tail_n += int(ut.size)
            self.tail_e += float(np.sum(e[tail]))
            self.tail_u2 += float(np.sum(ut * ut))
            steps = np.abs(np.diff(ut if prev is None else np.concatenate((np.array([prev]), ut))))
            self.tail_du += float(np.sum(steps))
            self.tail_dn += int(steps.size)
        self.prev_u = float(us[-1])

    def _settling(self, band: float) -> float:
        out, back, ever = self.bands[band]
        if self.step == 0.0:
            return 0.0
        if not ever:
            return self.first_k * self.te
        return math.nan if out else back * self.te

    def result(self, saturated_samples: int = 0) -> RunMetrics:
        rms_tail = math.sqrt(self.tail_u2 / self.tail_n) if self.tail_n else 0.0
        chatter = (self.tail_du / self.tail_dn / rms_tail) if rms_tail > 0 and self.tail_dn \
            else 0.0
        step = self.step
        return RunMetrics(
            steady_state_error=self.tail_e / self.tail_n if self.tail_n else math.nan,
            settling_time_2pct=self._settling(0.02),
            settling_time_5pct=self._settling(0.05),
            overshoot_pct=max(0.0, self.over) / abs(step) * 100.0 if step != 0.0 else 0.0,
            rms_current=math.sqrt(self.sum_u2 / self.count) if self.count else 0.0,
            peak_current=self.peak,
            chattering_index=chatter,
            time_in_saturation=saturated_samples * self.te,
            final_position=self.final,
        )
