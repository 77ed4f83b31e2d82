"""Fault injection: sensor faults on the published measurement, a coil fault on the valve current.

Pure, seeded and deterministic, so the plant node and the direct engine apply the same code and
give the same samples bit for bit (docs/safety.md, "Fault injection").
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, fields
from numbers import Integral
from typing import Any

import numpy as np

from hydro_plant.params import ParameterError, Scalar, as_scalar

PREFIX = "faults."
MAX_DELAY_SAMPLES = 1_000_000  # 20 s at T_e = 20 us; bounds the delay line's memory
STREAM_POSITION_NOISE, STREAM_PRESSURE_NOISE, STREAM_DROP = 0, 1, 2


@dataclass(frozen=True)
class FaultConfig:
    """The fault parameters, checked; the defaults turn every fault off."""

    seed: int = 0
    bias: float = 0.0  # [m]
    noise_std: float = 0.0  # [m]
    quantization: float = 0.0  # [m], 0 = off
    delay_samples: int = 0
    drop_probability: float = 0.0
    coil_open_at: float = -1.0  # [s], < 0 = never
    pressure_noise_std: float = 0.0  # [Pa]

    def __post_init__(self) -> None:
        object.__setattr__(self, "seed", _integer("faults.seed", self.seed, 0, 2**63 - 1))
        object.__setattr__(self, "delay_samples", _integer(
            "faults.delay_samples", self.delay_samples, 0, MAX_DELAY_SAMPLES))
        object.__setattr__(self, "bias", _real("faults.bias", self.bias))
        object.__setattr__(self, "coil_open_at", _real("faults.coil_open_at", self.coil_open_at))
        for name in ("noise_std", "quantization", "pressure_noise_std"):
            value = _real(PREFIX + name, getattr(self, name))
            if not value >= 0.0:
                raise ParameterError(PREFIX + name, getattr(self, name), "a finite number >= 0")
            object.__setattr__(self, name, value)
        p = _real("faults.drop_probability", self.drop_probability)
        if not 0.0 <= p <= 1.0:
            raise ParameterError("faults.drop_probability", self.drop_probability,
                                 "a probability in [0, 1]")
        object.__setattr__(self, "drop_probability", p)

    @property
    def sensor_active(self) -> bool:
        """Whether any fault acts on the measurement."""
        return (self.bias != 0.0 or self.noise_std > 0.0 or self.quantization > 0.0
                or self.delay_samples > 0 or self.drop_probability > 0.0
                or self.pressure_noise_std > 0.0)

    @property
    def actuator_active(self) -> bool:
        """Whether the coil fault is scheduled."""
        return self.coil_open_at >= 0.0

    @property
    def random(self) -> bool:
        """Whether any fault draws random numbers (only then does the seed matter)."""
        return self.noise_std > 0.0 or self.pressure_noise_std > 0.0 \
            or self.drop_probability > 0.0

    def describe(self) -> str:
        """One line for a log or the bag metadata: 'faults: off' or the active faults.

        Returns:
            'faults: off', or 'faults: ' and the active faults with their units.
        """
        if not is_active(self):
            return "faults: off"
        parts = [f"seed={self.seed}"] if self.random else []
        if self.bias != 0.0:
            parts.append(f"bias={self.bias:g} m")
        if self.noise_std > 0.0:
            parts.append(f"noise_std={self.noise_std:g} m")
        if self.quantization > 0.0:
            parts.append(f"quantization={self.quantization:g} m")
        if self.delay_samples > 0:
            parts.append(f"delay={self.delay_samples} samples")
        if self.drop_probability > 0.0:
            parts.append(f"drop_probability={self.drop_probability:g}")
        if self.pressure_noise_std > 0.0:
            parts.append(f"pressure_noise_std={self.pressure_noise_std:g} Pa")
        if self.actuator_active:
            parts.append(f"coil_open_at={self.coil_open_at:g} s")
        return "faults: " + ", ".join(parts)

    def as_params(self) -> dict[str, Any]:
        """The flattened parameters 'faults.seed', ... (all of them); the inverse of
        `faults_from_params`, for the bag metadata.

        Returns:
            Every field under its 'faults.' name, mapped to its value.
        """
        return {PREFIX + f.name: getattr(self, f.name) for f in fields(self)}


def _integer(name: str, value: Any, lo: int, hi: int) -> int:
    """An integer in [lo, hi]: bools and floats (even 3.0, a ROS double) are rejected."""
    if isinstance(value, bool) or not isinstance(value, Integral) or not lo <= int(value) <= hi:
        raise ParameterError(name, value, f"an integer in [{lo}, {hi}]")
    return int(value)


def _real(name: str, value: Any) -> float:
    """One finite real number."""
    v = as_scalar(name, value)
    if np.ndim(v) != 0:
        raise ParameterError(name, value, "one finite real number")
    return float(v)


def faults_from_params(params: Mapping[str, Any]) -> FaultConfig:
    """Build the fault configuration from the plant's flattened parameters 'faults.*'.

    Args:
        params: flat parameters; missing 'faults.*' keep their defaults (fault off).

    Returns:
        The configuration.

    Raises:
        ParameterError: an unknown 'faults.' name or a value out of its range.
    """
    names = {f.name for f in fields(FaultConfig)}
    given = {key[len(PREFIX):]: value for key, value in params.items()
             if key.startswith(PREFIX)}
    unknown = sorted(set(given) - names)
    if unknown:
        name = PREFIX + unknown[0]
        raise ParameterError(name, params[name], f"one of {sorted(PREFIX + n for n in names)}")
    return FaultConfig(**given)


def is_active(config: FaultConfig) -> bool:
    """Whether any fault is on; False means the rig is the fault-free one.

    Args:
        config: The fault configuration.

    Returns:
        True when a sensor or an actuator fault is on.
    """
    return config.sensor_active or config.actuator_active


@dataclass(frozen=True, slots=True)
class Measurement:
    """What the plant publishes for sample k: position [m] and pressure difference x1 [Pa].

    `sample` is k; `origin` is the sample whose true values it carries, max(0, k - d).
    """

    position: float
    pressure: float
    sample: int
    origin: int


def _stream(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))


class SensorChain:
    """The faulted position (and pressure) sensor: bias -> noise -> quantization -> delay -> drop.

    State: the three random streams, the delay line and the next expected sample index; all of
    it is reset by `reset()`. `measure` must be called once per sample, k = 0, 1, 2, ...
    """

    def __init__(self, config: FaultConfig) -> None:
        self.config = config
        self._identity = not config.sensor_active
        self.reset()

    def reset(self) -> None:
        """Back to the state before sample 0: streams re-seeded, delay line empty."""
        seed = self.config.seed
        self._pos_rng = _stream(seed, STREAM_POSITION_NOISE)
        self._prs_rng = _stream(seed, STREAM_PRESSURE_NOISE)
        self._drop_rng = _stream(seed, STREAM_DROP)
        self._line: deque[tuple[float, float, int]] = deque(
            maxlen=self.config.delay_samples + 1)
        self._next = 0

    @property
    def next_sample(self) -> int:
        """The k that the next call of `measure` must pass."""
        return self._next

    def measure(self, k: int, x3: float, x1: float) -> Measurement | None:
        """The measurement published for sample k (docs/safety.md, "Fault injection").

        Args:
            k: the sample index; must be :attr:`next_sample`.
            x3: the true position x3(t_k) [m].
            x1: the true pressure difference x1(t_k) [Pa].

        Returns:
            The measurement, or None when the sample is dropped.

        Raises:
            ValueError: k out of order (call once per sample from k = 0, or reset()).
        """
        if k != self._next:
            raise ValueError(f"SensorChain.measure: sample {k} out of order, expected "
                             f"{self._next} (call once per sample from k = 0, or reset())")
        self._next = k + 1
        if self._identity:
            return Measurement(x3, x1, k, k)
        c = self.config
        n_pos = float(self._pos_rng.standard_normal()) if c.noise_std > 0.0 else 0.0
        n_prs = float(self._prs_rng.standard_normal()) if c.pressure_noise_std > 0.0 else 0.0
        position, pressure = sensor_reading(c, x3, x1, n_pos, n_prs)
        dropped = c.drop_probability > 0.0 and \
            float(self._drop_rng.random()) < c.drop_probability
        self._line.append((position, pressure, k))
        position, pressure, origin = self._line[0]  # k - d, or sample 0 while k < d
        return None if dropped else Measurement(position, pressure, k, origin)


def sensor_reading(
    c: Any, x3: float, x1: float, n_pos: float, n_prs: float
) -> tuple[float, float]:
    """Steps 2-4 of the sensor chain: bias, noise, quantization.

    Args:
        c: the FaultConfig (or the compiled loop's image of it, same field names).
        x3: the true position [m].
        x1: the true pressure difference [Pa].
        n_pos: the position stream's standard normal draw (ignored with that noise off).
        n_prs: the pressure stream's standard normal draw (ignored with that noise off).

    Returns:
        (position [m], pressure difference [Pa]).
    """
    position, pressure = x3, x1
    if c.bias != 0.0:
        position = position + c.bias
    if c.noise_std > 0.0:
        position = position + c.noise_std * n_pos
    if c.pressure_noise_std > 0.0:
        pressure = pressure + c.pressure_noise_std * n_prs
    if c.quantization > 0.0:
        position = quantize(position, c.quantization)
    return position, pressure


def quantize(value: float, q: float) -> float:
    """The multiple of q nearest to value (ties to even), as an encoder of resolution q reads.

    Args:
        value: the reading.
        q: the resolution, > 0.

    Returns:
        The quantized reading.
    """
    return q * round(value / q)


@dataclass(frozen=True)
class ActuatorChain:
    """The valve coil: open circuit from t = coil_open_at on (never if < 0), current 0 then."""

    config: FaultConfig

    def apply(self, t: float, u: Scalar) -> tuple[Scalar, bool]:
        """The current the valve gets at time t for the command u.

        Args:
            t: t_k = k * T_e, computed as the engine and the node do, so both switch at one sample.
            u: the current after the saturations [A].

        Returns:
            (the current, whether the coil is open); u unchanged with the fault off.
        """
        at = self.config.coil_open_at
        if at < 0.0 or t < at:
            return u, False
        return (0.0 if isinstance(u, float) else np.zeros_like(u)), True
