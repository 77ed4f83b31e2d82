"""composed/series.py: the summary of a realtime run, deferred to the loop's slack (tidy), is the
summary taken as the samples come, and waits for tidy no longer than its limit."""

from __future__ import annotations

import numpy as np

from hydro_bringup.closed_loop.blocks import Block
from hydro_bringup.composed.series import DEFERRED_LIMIT, TIDY_SAMPLES, SampleSeries
from hydro_bringup.rig.verdict import WINDOW

TE = 2e-5
X3_REF = 0.2


def _blocks(samples: int, size: int) -> list[Block]:
    """A step response with noise and a dropped sample now and then, in blocks of ``size``."""
    rng = np.random.default_rng(7)
    k = np.arange(samples)
    x3 = X3_REF * (1 - np.exp(-k / 20000.0)) + 1e-5 * rng.standard_normal(samples)
    u = 0.01 * np.exp(-k / 30000.0) * np.sin(k / 50.0)
    x = np.column_stack([np.zeros(samples), np.zeros(samples), x3])
    measured = np.column_stack([x3, np.zeros(samples), (k % 997 != 3).astype(float),
                                np.ones(samples)])
    return [Block(k0, x[k0:k0 + size], x[k0:k0 + size], u[k0:k0 + size], u[k0:k0 + size],
                  measured[k0:k0 + size]) for k0 in range(0, samples, size)]


def test_a_deferred_summary_is_the_summary() -> None:
    samples = WINDOW + 40_000  # beyond the window: the running summary serves the metrics
    now, later = SampleSeries(samples, X3_REF, TE), SampleSeries(samples, X3_REF, TE, True)
    for i, block in enumerate(_blocks(samples, 50)):
        now.add(block, from_truth=False)
        later.add(block, from_truth=False)
        if i % 3 == 0:  # the loop found slack at one tick in three
            later.tidy()
    assert later.summary is not None and later.summary.count > 0
    deferred, direct = later.metrics(0).as_dict(), now.metrics(0).as_dict()
    assert deferred.keys() == direct.keys()
    for name, value in direct.items():  # sums grouped otherwise: equal to rounding
        np.testing.assert_allclose(deferred[name], value, rtol=1e-12, err_msg=name)
    for a, b in zip(later.window(), now.window(), strict=True):
        np.testing.assert_array_equal(a, b)


def test_add_alone_never_summarises_a_deferred_series_below_tidy() -> None:
    samples = WINDOW + DEFERRED_LIMIT + 10_000
    series = SampleSeries(samples, X3_REF, TE, defer=True)
    assert series.summary is not None
    for block in _blocks(samples, 50)[: TIDY_SAMPLES // 50 + 1]:
        series.add(block, from_truth=True)
    assert series.summary.count == 0  # waits for the loop's slack
    series.tidy()
    assert series.summary.count > TIDY_SAMPLES
    for block in _blocks(samples, 50)[TIDY_SAMPLES // 50 + 1:]:  # the loop never tidies again
        series.add(block, from_truth=True)
    assert samples - DEFERRED_LIMIT <= series.summary.count  # bounded by the limit
