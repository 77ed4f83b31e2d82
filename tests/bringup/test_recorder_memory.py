"""The recorder's per-sample bookkeeping is compact: numpy arrays sized by the sample count,
no Python object per sample, and the same series and latency figures as a dict would give."""

from __future__ import annotations

import random
import tracemalloc
from typing import Any

import numpy as np

from hydro_bringup.recorder import Recorder
from hydro_msgs_py import cdr, topics
from hydro_msgs_py.arbitration import ACTIVE, Announcement
from hydro_msgs_py.qos import LOCKSTEP

TE = 2e-5
TE_NS = 20_000
SAMPLES = 20_000


def _recorder(ros_context: Any, samples: int) -> Recorder:
    types = {t: topics.MESSAGE_TYPES[t] for t in (topics.TRUTH, topics.COMMAND)}
    return Recorder(None, types, LOCKSTEP, TE, context=ros_context, samples=samples)


def test_tracking_a_long_run_allocates_nothing_per_sample(ros_context: Any) -> None:
    recorder = _recorder(ros_context, SAMPLES)
    try:
        on_truth = recorder._callback(topics.TRUTH, topics.TRUTH)
        on_command = recorder._callback(topics.COMMAND, topics.COMMAND)
        truth = [cdr.TRUTH.encode(k, TE_NS, (k * 1e-6, 0.0, 1.0)) for k in range(SAMPLES)]
        command = [cdr.command_cdr(k, TE_NS, -k * 1e-7) for k in range(SAMPLES)]
        # the commands' sender is the active controller (hydro_msgs_py.arbitration)
        recorder.arbitration.arbiter.announce(Announcement(topics.DEFAULT_CONTROLLER, ACTIVE))
        tracemalloc.start()
        before = tracemalloc.take_snapshot()
        for k in range(SAMPLES):
            on_truth(truth[k])
            on_command(command[k])
        after = tracemalloc.take_snapshot()
        tracemalloc.stop()
        grown = sum(s.size_diff for s in after.compare_to(before, "filename"))
        # A dict entry per sample and series (x3, u and their receive times) was ~500 bytes
        # per sample, 10 MB here; preallocated arrays grow by nothing.
        assert grown < 64 * 1024, f"{grown} bytes for {SAMPLES} samples"
        for track in (recorder.x3, recorder.u):
            assert isinstance(track.value, np.ndarray) and track.value.size == SAMPLES + 1
            assert isinstance(track.received, np.ndarray)
            assert len(track) == SAMPLES
        k, x3, u = recorder.series(SAMPLES)
        assert np.array_equal(k, np.arange(SAMPLES))
        assert np.array_equal(x3, np.arange(SAMPLES) * 1e-6)
        assert np.array_equal(u, -np.arange(SAMPLES) * 1e-7)
    finally:
        recorder.destroy_node()


def test_series_and_latency_equal_a_dict_of_the_same_samples(ros_context: Any) -> None:
    """Gaps, duplicates, commands without x3, samples past the preallocated count: the same
    (k, x3, u) and latency percentiles as the per-sample dicts the recorder kept before."""
    rng = random.Random(6)
    n = 50
    recorder = _recorder(ros_context, n)
    x3: dict[int, float] = {}
    u: dict[int, float] = {}
    t_x3: dict[int, float] = {}
    t_u: dict[int, float] = {}
    try:
        for _ in range(400):
            k = rng.randrange(0, 3 * n)  # up to 3x the preallocation: the arrays grow
            value, at = rng.uniform(-1, 1), rng.uniform(0, 10)
            if rng.random() < 0.5:
                recorder.x3.put(k, value, at)
                x3[k], t_x3[k] = value, at
            elif rng.random() < 0.8:
                recorder.u.put(k, value, at)
                u[k], t_u[k] = value, at
            else:  # the fallback decoder: a value without a receive time
                recorder.u.put(k, value)
                u[k] = value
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
    finally:
        recorder.destroy_node()
