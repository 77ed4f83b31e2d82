"""The plant's watch on missing commands: the realtime command watchdog and the lockstep
no-answer policy (docs/safety.md), with the settings (watchdog.*, lockstep.*) they take.

Pure: the caller passes wall times as floats and applies the currents it is told; nothing here
reads a clock, logs or talks to DDS, so the plant node and a composed rig's loop share it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from hydro_plant.pacing import SampleClock
from hydro_plant.params import ParameterError

ON_TIMEOUT_WAIT, ON_TIMEOUT_HOLD, ON_TIMEOUT_FAILSAFE = "wait", "hold", "failsafe"
ON_TIMEOUT: tuple[str, ...] = (ON_TIMEOUT_WAIT, ON_TIMEOUT_HOLD, ON_TIMEOUT_FAILSAFE)


@dataclass(frozen=True)
class Safety:
    """The plant's safety settings (watchdog.*, lockstep.*), checked, and the lockstep
    no-answer policy they make."""

    watchdog_timeout: float = 0.05  # [s of wall time]; 0 = no watchdog
    failsafe_current: float = 0.0  # [A]
    on_timeout: str = ON_TIMEOUT_WAIT
    lockstep_timeout: float = 1.0  # [s of wall time]

    @property
    def lockstep_waits(self) -> bool:
        """'wait': no timer and no wall clock, so a lockstep run stays bit-exact."""
        return self.on_timeout == ON_TIMEOUT_WAIT

    @property
    def lockstep_poll_period(self) -> float:
        """How often an unanswered sample is looked at [s]: a quarter of the timeout, within
        [1 ms, 100 ms]."""
        return min(max(self.lockstep_timeout / 4.0, 1e-3), 0.1)

    def lockstep_expired(self, published_at: float, now: float) -> bool:
        """Whether a sample published at wall time ``published_at`` has waited out the
        timeout at ``now``."""
        return not now - published_at < self.lockstep_timeout

    def unanswered_current(self, held: float) -> float:
        """The current an expired, unanswered sample is integrated under: 'failsafe' the
        fail-safe current, 'hold' the last command received (``held``)."""
        return self.failsafe_current if self.on_timeout == ON_TIMEOUT_FAILSAFE else held


def safety_from_params(values: Mapping[str, Any]) -> Safety:
    """Safety from the parameter values (ParameterError: one line)."""
    d = Safety()
    watchdog = float(values.get("watchdog.timeout", d.watchdog_timeout))
    if not (math.isfinite(watchdog) and watchdog >= 0.0):
        raise ParameterError("watchdog.timeout", watchdog, "a finite number >= 0")
    failsafe = float(values.get("watchdog.failsafe_current", d.failsafe_current))
    if not math.isfinite(failsafe):
        raise ParameterError("watchdog.failsafe_current", failsafe, "a finite number")
    on_timeout = values.get("lockstep.on_timeout", d.on_timeout)
    if on_timeout not in ON_TIMEOUT:
        raise ParameterError("lockstep.on_timeout", on_timeout, f"one of {list(ON_TIMEOUT)}")
    timeout = float(values.get("lockstep.timeout", d.lockstep_timeout))
    if not (math.isfinite(timeout) and timeout > 0.0):
        raise ParameterError("lockstep.timeout", timeout, "a finite number > 0")
    return Safety(watchdog, failsafe, on_timeout, timeout)


@dataclass(frozen=True)
class Verdict:
    """What the watchdog says at a tick."""

    failsafe_from: int | None  # the sample from which the fail-safe current applies (None: not
    # tripped)
    tripped: bool = False  # this check tripped it: a new trip record
    recovered: bool = False  # this check cleared a trip (the watchdog was disabled meanwhile)


@dataclass
class CommandWatchdog:
    """The realtime command watchdog: trips once no fresh command has come for ``timeout``
    seconds of wall time (counted from the start of the run before the first command), and
    clears at the next fresh command.

    The trip is placed on the sample clock, not at the tick that notices it: its sample is the
    one in which the timeout ran out after the last feed, so that a tick that comes late under
    load integrates the samples it missed under the fail-safe current from there on. Every
    trip is recorded (``trip_samples``) with the sample of its last feed (``fed_samples``) and
    the sample at which a fresh command cleared it (``recovered_samples``; one per trip but
    the last, which may last to the end of the run).
    """

    clock: SampleClock
    fed: float = -math.inf  # wall time of the last fresh command
    tripped: bool = False
    trip_samples: list[int] = field(default_factory=list)
    fed_samples: list[int] = field(default_factory=list)
    recovered_samples: list[int] = field(default_factory=list)

    def feed(self, now: float) -> bool:
        """A fresh command at wall time ``now``; True when it cleared a trip."""
        self.fed = now
        recovered, self.tripped = self.tripped, False
        if recovered:
            self.recovered_samples.append(self.clock.sample_at(now))
        return recovered

    def report(self) -> dict[str, Any]:
        """The watchdog's keys of the plant's /diagnostics status (docs/safety.md)."""
        return {"watchdog_tripped": self.tripped,
                "watchdog_trip_samples": " ".join(map(str, self.trip_samples)),
                "watchdog_fed_samples": " ".join(map(str, self.fed_samples)),
                "watchdog_recovered_samples": " ".join(map(str, self.recovered_samples))}

    def check(self, now: float, k: int, timeout: float) -> Verdict:
        """A tick at wall time ``now`` with sample ``k`` published last; ``timeout`` <= 0
        disables the watchdog (and clears a trip, as a feed would)."""
        if timeout <= 0.0:
            return Verdict(None, recovered=self.feed(now) if self.tripped else False)
        fed = max(self.fed, self.clock.start)
        tripped = not self.tripped and now - fed > timeout
        if tripped:
            self.tripped = True
            run_out = self.clock.sample_at(fed + timeout)
            self.trip_samples.append(min(max(run_out, k), self.clock.sample_at(now)))
            self.fed_samples.append(self.clock.sample_at(fed))
        return Verdict(self.trip_samples[-1] if self.tripped else None, tripped=tripped)


def realtime_current(k: int, held: float, failsafe: float, failsafe_from: int | None,
                     conflict: bool) -> float:
    """The current realtime sample ``k`` is integrated under: the fail-safe current while two
    controllers conflict (or one is impersonated) and from the watchdog's trip sample on, the
    held command otherwise."""
    if conflict or (failsafe_from is not None and k >= failsafe_from):
        return failsafe
    return held
