"""The fault-injection core: identity when off, each sensor fault, determinism, coil, parameters."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from hydro_plant.faults import (
    ActuatorChain,
    FaultConfig,
    Measurement,
    SensorChain,
    faults_from_params,
    is_active,
    quantize,
)
from hydro_plant.params import ParameterError

N = 100_000  # samples for the statistical tests


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


def run(config: FaultConfig, x3: list[float], x1: list[float] | None = None
        ) -> list[Measurement | None]:
    chain = SensorChain(config)
    pressures = x1 if x1 is not None else [1e6] * len(x3)
    return [chain.measure(k, a, b) for k, (a, b) in enumerate(zip(x3, pressures, strict=True))]


def published(ms: list[Measurement | None]) -> list[Measurement]:
    return [m for m in ms if m is not None]


def test_all_off_is_identity_bit_for_bit() -> None:
    rng = np.random.default_rng(1)
    values = [0.0, -0.0, 5e-324, -2.2250738585072014e-308, 1e308, math.nan, math.inf,
              0.1, 0.2 + 1e-17, *rng.normal(0.0, 0.3, 1000).tolist()]
    chain = SensorChain(faults_from_params({}))
    for k, v in enumerate(values):
        p = -v * 1e7
        m = chain.measure(k, v, p)
        assert m is not None
        assert m.position is v and m.pressure is p  # the same objects: no float op applied
        assert bits(m.position) == bits(v) and bits(m.pressure) == bits(p)
        assert (m.sample, m.origin) == (k, k)
    assert not is_active(FaultConfig())
    assert FaultConfig().describe() == "faults: off"


def test_quantization_to_one_micrometre_rounds_to_nearest() -> None:
    q = 1e-6
    cfg = FaultConfig(quantization=q)
    # (value, nearest multiple index): floor would give 123456 and -2 for the 2nd and 4th.
    cases = [(0.1234564, 123456), (0.1234566, 123457), (-0.0000014, -1), (-0.0000016, -2),
             (0.2, 200000), (0.0000004, 0)]
    ms = published(run(cfg, [v for v, _ in cases]))
    for (_, n), m in zip(cases, ms, strict=True):
        assert m.position == q * n
    # Any value: the output is within q/2 of the input (plus the product's rounding, ~1 ulp)
    # and is an integer multiple of q to the precision of the division.
    values = np.random.default_rng(2).uniform(-0.3, 0.3, 10_000)
    for v in values.tolist():
        r = quantize(v, q)
        assert abs(r - v) <= 0.5 * q + 1e-16
        assert abs(r / q - round(r / q)) < 1e-6


def test_bias_adds_before_quantization() -> None:
    m = published(run(FaultConfig(bias=2.5e-3), [0.1, -0.05]))
    assert [x.position for x in m] == [0.1 + 2.5e-3, -0.05 + 2.5e-3]
    assert [x.pressure for x in m] == [1e6, 1e6]  # bias is a position fault only
    # Order bias -> quantization: 0.1234562 + 0.4 um = 0.1234566 -> 123457 um; quantizing
    # first would give 123456 um + 0.4 um.
    (m2,) = published(run(FaultConfig(bias=0.4e-6, quantization=1e-6), [0.1234562]))
    assert m2.position == 1e-6 * 123457


@pytest.mark.parametrize("which", ["position", "pressure"])
def test_noise_has_configured_std(which: str) -> None:
    """Sample std of N draws: its standard error is sigma / sqrt(2 (N - 1)) for Gaussian noise
    (0.22 % for N = 1e5); 3 of them bound it. The mean's bound is 4 sigma / sqrt(N)."""
    sigma, x3, x1 = (1e-6, 0.1, 1e6) if which == "position" else (2e3, 0.1, 1e6)
    cfg = FaultConfig(seed=7, noise_std=sigma) if which == "position" \
        else FaultConfig(seed=7, pressure_noise_std=sigma)
    ms = published(run(cfg, [x3] * N, [x1] * N))
    got = np.array([m.position for m in ms]) - x3 if which == "position" \
        else np.array([m.pressure for m in ms]) - x1
    other = [m.pressure for m in ms] if which == "position" else [m.position for m in ms]
    assert len(got) == N
    assert abs(got.std(ddof=1) - sigma) < 3.0 * sigma / math.sqrt(2.0 * (N - 1))
    assert abs(got.mean()) < 4.0 * sigma / math.sqrt(N)
    assert set(other) == {x1 if which == "position" else x3}  # the other channel is untouched


def noisy_dropping(seed: int) -> FaultConfig:
    return FaultConfig(seed=seed, noise_std=1e-5, pressure_noise_std=1e3, drop_probability=0.2)


def as_tuples(ms: list[Measurement | None]) -> list[tuple[float, float] | None]:
    return [None if m is None else (m.position, m.pressure) for m in ms]


def test_same_seed_same_sequence_different_seed_different() -> None:
    x3 = np.linspace(0.0, 0.2, 2000).tolist()
    a = as_tuples(run(noisy_dropping(42), x3))
    b = as_tuples(run(noisy_dropping(42), x3))
    c = as_tuples(run(noisy_dropping(43), x3))
    assert a == b  # exact equality, including which samples are dropped
    assert a != c
    assert [m is None for m in a] != [m is None for m in c]
    chain = SensorChain(noisy_dropping(42))
    first = [chain.measure(k, v, 1e6) for k, v in enumerate(x3)]
    chain.reset()
    again = [chain.measure(k, v, 1e6) for k, v in enumerate(x3)]
    assert as_tuples(first) == as_tuples(again) == a


def test_streams_are_independent_of_other_faults() -> None:
    """The position noise stream draws once per sample whatever else is on or dropped."""
    x3 = [0.1] * 500
    alone = as_tuples(run(FaultConfig(seed=3, noise_std=1e-5), x3))
    mixed = as_tuples(run(noisy_dropping(3), x3))
    assert any(m is None for m in mixed)
    for a, m in zip(alone, mixed, strict=True):
        if m is not None:
            assert a is not None and m[0] == a[0]


def test_streams_follow_the_documented_derivation_and_are_uncorrelated() -> None:
    """Stream i is default_rng(SeedSequence(seed, spawn_key=(i,))), one draw per sample; the
    position and pressure noises are independent: sample correlation of n pairs has std
    1 / sqrt(n), bounded by 4 of them."""
    n, seed = 10_000, 21
    ms = published(run(FaultConfig(seed=seed, noise_std=1.0, pressure_noise_std=1.0),
                       [0.0] * n, [0.0] * n))
    pos = np.array([m.position for m in ms])
    prs = np.array([m.pressure for m in ms])
    for index, got in ((0, pos), (1, prs)):
        ref = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))
        assert np.array_equal(got, ref.standard_normal(n))
    assert abs(np.corrcoef(pos, prs)[0, 1]) < 4.0 / math.sqrt(n)


def test_delay_returns_sample_k_minus_d_and_first_sample_before() -> None:
    d = 3
    x3 = [0.01 * k for k in range(20)]
    x1 = [1e5 * k for k in range(20)]
    ms = published(run(FaultConfig(delay_samples=d), x3, x1))
    assert len(ms) == 20
    for k, m in enumerate(ms):
        origin = max(0, k - d)  # before d samples exist, sample 0 is repeated
        assert (m.sample, m.origin) == (k, origin)
        assert m.position == x3[origin] and m.pressure == x1[origin]


def test_dropped_samples_still_enter_the_delay_line() -> None:
    x3 = [float(k) for k in range(2000)]
    ms = run(FaultConfig(seed=5, delay_samples=3, drop_probability=0.3), x3)
    assert any(m is None for m in ms)
    for k, m in enumerate(ms):
        if m is not None:
            assert m.position == float(max(0, k - 3))


def test_drop_probability_drops_about_that_fraction() -> None:
    """Dropped count ~ Binomial(N, p): mean N p = 10000, std sqrt(N p (1 - p)) = 94.9;
    4 std bound it."""
    p = 0.1
    ms = run(FaultConfig(seed=11, drop_probability=p), [0.1] * N)
    dropped = sum(m is None for m in ms)
    assert abs(dropped - N * p) < 4.0 * math.sqrt(N * p * (1.0 - p))
    assert all(m.position == 0.1 for m in published(ms))  # kept samples are unchanged
    assert published(run(FaultConfig(drop_probability=1.0), [0.1] * 100)) == []


def test_measure_must_be_called_in_sample_order() -> None:
    chain = SensorChain(FaultConfig(noise_std=1e-6))
    chain.measure(0, 0.0, 0.0)
    with pytest.raises(ValueError, match="sample 2 out of order, expected 1"):
        chain.measure(2, 0.0, 0.0)
    assert chain.next_sample == 1


def test_coil_open_zeroes_current_from_the_given_time() -> None:
    te, at = 2e-5, 0.01
    coil = ActuatorChain(FaultConfig(coil_open_at=at))
    k_open = next(k for k in range(10_000) if k * te >= at)
    for k in range(k_open - 5, k_open + 5):
        u = 3e-3
        applied, is_open = coil.apply(k * te, u)
        if k < k_open:
            assert applied is u and not is_open
        else:
            assert applied == 0.0 and is_open
    batch, is_open = coil.apply(at, np.array([1e-3, -2e-3]))
    assert is_open and np.array_equal(batch, [0.0, 0.0])
    never = ActuatorChain(FaultConfig())
    u = -1e-3
    assert never.apply(1e9, u) == (u, False) and never.apply(1e9, u)[0] is u


def test_parameters_from_ros_and_back() -> None:
    params = {"faults.seed": 9, "faults.noise_std": 1e-6, "faults.quantization": 1e-6,
              "faults.bias": -1e-5, "faults.delay_samples": 2, "faults.drop_probability": 0.05,
              "faults.coil_open_at": 0.3, "faults.pressure_noise_std": 500.0, "Te": 2e-5}
    cfg = faults_from_params(params)
    assert cfg == FaultConfig(9, -1e-5, 1e-6, 1e-6, 2, 0.05, 0.3, 500.0)
    assert faults_from_params(cfg.as_params()) == cfg
    assert is_active(cfg)
    line = cfg.describe()
    assert "\n" not in line
    for part in ("seed=9", "noise_std=1e-06 m", "quantization=1e-06 m", "bias=-1e-05 m",
                 "delay=2 samples", "drop_probability=0.05", "coil_open_at=0.3 s",
                 "pressure_noise_std=500 Pa"):
        assert part in line
    assert FaultConfig(bias=1e-3).describe() == "faults: bias=0.001 m"  # no seed: nothing random
    for one in ({"faults.bias": 1e-3}, {"faults.delay_samples": 1},
                {"faults.coil_open_at": 0.0}, {"faults.pressure_noise_std": 1.0}):
        assert is_active(faults_from_params(one))


@pytest.mark.parametrize(("name", "value"), [
    ("faults.noise_std", -1e-6),
    ("faults.pressure_noise_std", -1.0),
    ("faults.quantization", -1e-6),
    ("faults.drop_probability", 1.5),
    ("faults.drop_probability", -0.1),
    ("faults.delay_samples", 2.5),
    ("faults.delay_samples", 3.0),  # a ROS double, not an integer parameter
    ("faults.delay_samples", -1),
    ("faults.delay_samples", True),
    ("faults.seed", -1),
    ("faults.seed", 1.5),
    ("faults.bias", math.nan),
    ("faults.bias", [1e-3, 2e-3]),
    ("faults.coil_open_at", "soon"),
    ("faults.noise_sdt", 1e-6),  # misspelt: unknown names are errors, not silently ignored
])
def test_bad_parameters_raise_naming_the_parameter(name: str, value: object) -> None:
    with pytest.raises(ParameterError) as info:
        faults_from_params({name: value})
    assert info.value.name == name
    message = str(info.value)
    assert f"'{name}'" in message and "\n" not in message
