"""x3_k and u_k of a composed run for its result and summary, in constant memory."""

from __future__ import annotations

from typing import Any

import numpy as np

from hydro_bringup.analysis.metrics import RunningMetrics, run_metrics
from hydro_bringup.closed_loop.blocks import Block
from hydro_bringup.rig.verdict import WINDOW

SUMMARY_SAMPLES = 8192  # samples the running summary takes at once (beyond WINDOW)
TIDY_SAMPLES = 2048  # deferred summary: the samples one tidy takes at least (~0.3 ms here)
DEFERRED_LIMIT = WINDOW // 2
"""Deferred summary (realtime): :meth:`SampleSeries.add` summarises itself beyond this many
waiting samples, should the loop never find the time (it does at every tick it has slack)."""


class SampleSeries:
    """x3_k and u_k of the run for its summary: the last WINDOW samples in ring buffers, and a
    running summary of them all beyond WINDOW (the recorder's rule: flat memory)."""

    def __init__(self, samples: int, x3_ref: float, te: float, defer: bool = False) -> None:
        """``defer``: the summary waits for :meth:`tidy` (a realtime loop calls it in the slack
        after a tick's samples, where summarising 8192 samples at once, ~1 ms, made that
        tick's samples late)."""
        self.x3_ref, self.te = x3_ref, te
        self.defer = defer
        self.keep = max(1, min(samples, WINDOW))
        self.k = np.full(self.keep, -1, dtype=np.int64)
        self.x3, self.u = np.zeros(self.keep), np.zeros(self.keep)
        self.summary = RunningMetrics(samples, x3_ref, te) if samples > WINDOW else None
        self.dropped = 0
        self.last = -1
        self._pending: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # not summarised
        self._pending_n = 0

    def add(self, block: Block, from_truth: bool) -> None:
        if block.n == 0:
            return
        fresh = block.measured[:, 2] != 0.0
        self.dropped += int(block.n - fresh.sum())
        k = np.arange(block.k0, block.k0 + block.n, dtype=np.int64)
        x3 = block.x[:, 2] if from_truth else block.measured[:, 0]
        u = block.u
        if not from_truth and not fresh.all():  # x3 from the measurements, which have gaps
            k, x3, u = k[fresh], x3[fresh], u[fresh]
        if self.summary is not None:  # a few numpy calls per SUMMARY_SAMPLES, not per tick
            self._pending.append((k, x3.copy(), u.copy()))
            self._pending_n += k.size
            if self._pending_n >= (DEFERRED_LIMIT if self.defer else SUMMARY_SAMPLES):
                self._summarise()
        k, x3, u = k[-self.keep:], x3[-self.keep:], u[-self.keep:]
        slots = k % self.keep
        self.k[slots], self.x3[slots], self.u[slots] = k, x3, u
        self.last = block.k0 + block.n - 1

    def tidy(self) -> None:
        """Summarise what waits (deferred summary), once there are TIDY_SAMPLES of it."""
        if self._pending_n >= TIDY_SAMPLES:
            self._summarise()

    def _summarise(self) -> None:
        if self.summary is not None and self._pending:
            parts, self._pending, self._pending_n = self._pending, [], 0
            self.summary.extend(*(np.concatenate(column) for column in zip(*parts, strict=True)))

    def window(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The samples kept, in order."""
        valid = self.k > self.last - self.keep
        order = np.argsort(self.k[valid], kind="stable")
        return self.k[valid][order], self.x3[valid][order], self.u[valid][order]

    def metrics(self, saturated: int) -> Any:
        if self.summary is not None:
            self._summarise()
            return self.summary.result(saturated)
        k, x3, u = self.window()
        if k.size < 2:
            return None
        with np.errstate(all="ignore"):
            return run_metrics(k * self.te, x3, u, self.x3_ref, self.te, saturated)
