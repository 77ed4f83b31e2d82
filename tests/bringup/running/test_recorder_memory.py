"""The recorder's per-sample bookkeeping takes constant memory: a window of numpy ring buffers
(no Python object per sample), the series and latency figures a dict of the same samples would
give, and a longer run summarised on the way to the metrics run_metrics gives on all of it."""

from __future__ import annotations

import math
import random
import tracemalloc
from typing import Any

import numpy as np

from hydro_bringup.analysis.metrics import RunningMetrics, run_metrics
from hydro_bringup.running.recorder import Recorder
from hydro_msgs_py import cdr, topics
from hydro_msgs_py.arbitration import ACTIVE, Announcement
from hydro_msgs_py.qos import LOCKSTEP

TE = 2e-5
TE_NS = 20_000
SAMPLES = 20_000
WINDOW = 1_000
X3_REF = 0.2


def _recorder(ros_context: Any, samples: int, window: int) -> Recorder:
    types = {t: topics.MESSAGE_TYPES[t] for t in (topics.TRUTH, topics.COMMAND)}
    return Recorder(None, types, LOCKSTEP, TE, context=ros_context, samples=samples,
                    window=window, x3_ref=X3_REF)


def _x3(k: int) -> float:
    return X3_REF * (1.0 - math.exp(-k / 2000.0))


def _u(k: int) -> float:
    return 0.01 * math.cos(k / 7.0)


def test_a_long_run_takes_constant_memory_and_keeps_its_metrics(ros_context: Any) -> None:
    recorder = _recorder(ros_context, SAMPLES, WINDOW)
    try:
        on_truth = recorder._callback(topics.TRUTH, topics.TRUTH)
        on_command = recorder._callback(topics.COMMAND, topics.COMMAND)
        truth = [cdr.TRUTH.encode(k, TE_NS, (_x3(k), 0.0, 1.0)) for k in range(SAMPLES)]
        command = [cdr.command_cdr(k, TE_NS, _u(k)) for k in range(SAMPLES)]
        # the commands' sender is the active controller (hydro_msgs_py.arbitration)
        recorder.arbitration.arbiter.announce(Announcement(topics.DEFAULT_CONTROLLER, ACTIVE))
        for k in range(2 * WINDOW):  # the window is full and the summary started
            on_truth(truth[k])
            on_command(command[k])
        tracemalloc.start(10)  # frames enough to tell the conftest's shm watch thread
        before = tracemalloc.take_snapshot()
        for k in range(2 * WINDOW, SAMPLES):
            on_truth(truth[k])
            on_command(command[k])
        after = tracemalloc.take_snapshot()
        tracemalloc.stop()
        # what the conftest's ShmWatch thread reads from /proc meanwhile is not the recorder's
        watch = [tracemalloc.Filter(False, "*/support/ros.py", all_frames=True)]
        after, before = after.filter_traces(watch), before.filter_traces(watch)
        grown = sum(s.size_diff for s in after.compare_to(before, "filename"))
        # a dict entry per sample and series was ~500 bytes per sample: 9 MB here
        assert grown < 16 * 1024, f"{grown} bytes for {SAMPLES - 2 * WINDOW} samples"
        assert recorder.window.x3.size == WINDOW
        k, x3, u = recorder.series(SAMPLES)
        assert k.tolist() == list(range(SAMPLES - WINDOW, SAMPLES))  # the last WINDOW
        assert x3.tolist() == [_x3(j) for j in k] and u.tolist() == [_u(j) for j in k]
        assert recorder.evicted_contiguous == SAMPLES - WINDOW
        summary = recorder.summary
        assert summary is not None and summary.count == SAMPLES - WINDOW
        summary.extend(k, x3, u)
        t = np.arange(SAMPLES) * TE
        every = run_metrics(t, np.array([_x3(j) for j in range(SAMPLES)]),
                            np.array([_u(j) for j in range(SAMPLES)]), X3_REF, TE, 3)
        got = summary.result(3)
        for name, value in every.as_dict().items():  # sums in another order: rounding only
            assert math.isclose(getattr(got, name), value, rel_tol=1e-9, abs_tol=1e-15), name
    finally:
        recorder.destroy_node()


def test_series_and_latency_equal_a_dict_of_the_same_samples(ros_context: Any) -> None:
    """Gaps, repeats (the last x3 wins, the first command: what the plant applies), commands
    without x3, values without a receive time: within the window, the same (k, x3, u) and
    latency percentiles as per-sample dicts."""
    rng = random.Random(6)
    n = 50
    recorder = _recorder(ros_context, 3 * n, 4 * n)  # room for every k: nothing leaves
    x3: dict[int, float] = {}
    u: dict[int, float] = {}
    t_x3: dict[int, float] = {}
    t_u: dict[int, float] = {}
    w = recorder.window
    try:
        for _ in range(400):
            k = rng.randrange(0, 3 * n)
            value, at = rng.uniform(-1, 1), rng.uniform(0, 10)
            if rng.random() < 0.5:
                w.put_x3(k, value, at)
                x3[k], t_x3[k] = value, at
            elif rng.random() < 0.8:
                w.put_u(k, value, at)
                if k not in u:
                    u[k], t_u[k] = value, at
            else:  # the fallback decoder: a value without a receive time
                w.put_u(k, value)
                u.setdefault(k, value)
        for samples in (0, 1, n, 3 * n):
            ks = sorted(k for k in x3 if k < samples)
            held, expected_u = 0.0, []
            for k in ks:
                held = u.get(k, held)
                expected_u.append(held)
            got_k, got_x3, got_u = recorder.series(samples)
            assert got_k.dtype == np.int64 and got_k.tolist() == ks
            assert got_x3.tolist() == [x3[k] for k in ks]
            assert got_u.tolist() == expected_u
        lat = np.asarray([t_u[k] - t_x3[k] for k in t_u.keys() & t_x3.keys()])
        assert recorder.latency_s() == {"p50": float(np.percentile(lat, 50)),
                                        "p99": float(np.percentile(lat, 99)),
                                        "max": float(lat.max())}
        assert recorder.summary is None  # nothing left the window
    finally:
        recorder.destroy_node()


def test_the_held_current_carries_over_the_window_start(ros_context: Any) -> None:
    """A sample without a command right after the window's start holds the last command of
    the samples that left it, as the plant does."""
    recorder = _recorder(ros_context, 100, 10)
    w = recorder.window
    try:
        for k in range(30):
            w.put_x3(k, float(k))
            if k != 20:  # sample 20 (the window's first) has no command
                w.put_u(k, -float(k))
        k, _, u = recorder.series(100)
        assert k.tolist() == list(range(20, 30))
        assert u[0] == -19.0 and u[1] == -21.0
        w.put_u(5, 1.0)  # long gone: refused, counted
        assert w.too_old == 1
    finally:
        recorder.destroy_node()


def test_running_metrics_agree_with_run_metrics_on_a_noisy_step() -> None:
    rng = np.random.default_rng(1)
    n = 5000
    t = np.arange(n) * TE
    x3 = X3_REF * (1 - np.exp(-t / 0.01)) + 1e-4 * rng.standard_normal(n)
    u = 0.01 * np.sign(rng.standard_normal(n))
    every = run_metrics(t, x3, u, X3_REF, TE, 7)
    one_by_one, in_chunks = RunningMetrics(n, X3_REF, TE), RunningMetrics(n, X3_REF, TE)
    for k in range(n):
        one_by_one.add(k, float(x3[k]), float(u[k]))
    for lo in range(0, n, 777):  # chunk edges across the settling and the tail's start
        in_chunks.extend(np.arange(lo, min(n, lo + 777)), x3[lo:lo + 777], u[lo:lo + 777])
    for got in (one_by_one.result(7), in_chunks.result(7)):
        for name, value in every.as_dict().items():
            assert math.isclose(getattr(got, name), value, rel_tol=1e-9, abs_tol=1e-15), name
