"""The plant's watch on missing commands: the realtime command watchdog and the lockstep
no-answer policy, with their settings (docs/safety.md, "Command watchdog (realtime)" and
"Lockstep no-answer policy").

Pure: wall times come in as floats, so the plant node and a composed rig's loop share it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from hydro_plant.limits import RATED_CURRENT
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
    no_controller_timeout: float = 5.0  # lockstep 'wait' [s of wall time]; 0 = wait for ever

    @property
    def lockstep_waits(self) -> bool:
        """'wait': no sample is ever integrated on a timeout, so a lockstep run stays
        bit-exact."""
        return self.on_timeout == ON_TIMEOUT_WAIT

    @property
    def lockstep_poll_period(self) -> float:
        """How often an unanswered sample is looked at [s]: a quarter of the timeout, within
        [1 ms, 100 ms]."""
        return min(max(self.lockstep_timeout / 4.0, 1e-3), 0.1)

    def lockstep_expired(self, published_at: float, now: float) -> bool:
        """Whether a sample published at wall time ``published_at`` has waited out the
        timeout at ``now``.

        Args:
            published_at: The wall time the sample was published [s].
            now: The wall time [s].

        Returns:
            True once ``now - published_at`` has reached ``lockstep_timeout``.
        """
        return not now - published_at < self.lockstep_timeout

    def unanswered_current(self, held: float) -> float:
        """The current an expired, unanswered sample is integrated under: 'failsafe' the
        fail-safe current, 'hold' the last command received (``held``).

        Args:
            held: The last command received [A].

        Returns:
            The valve current [A] to integrate the sample under.
        """
        return self.failsafe_current if self.on_timeout == ON_TIMEOUT_FAILSAFE else held


def safety_from_params(values: Mapping[str, Any]) -> Safety:
    """The plant's safety settings from its parameters.

    Args:
        values: flat parameters watchdog.*, lockstep.*; missing ones keep the defaults.

    Returns:
        The settings.

    Raises:
        ParameterError: a value out of its range (docs/safety.md), in one line.
    """
    d = Safety()
    watchdog = float(values.get("watchdog.timeout", d.watchdog_timeout))
    if not (math.isfinite(watchdog) and watchdog >= 0.0):
        raise ParameterError("watchdog.timeout", watchdog, "a finite number >= 0")
    failsafe = float(values.get("watchdog.failsafe_current", d.failsafe_current))
    rated = min(float(values.get("rated_current", RATED_CURRENT)), RATED_CURRENT)
    if not (math.isfinite(failsafe) and abs(failsafe) <= rated):
        raise ParameterError("watchdog.failsafe_current", failsafe,
                             f"a finite number in [-{rated:g}, {rated:g}] (within the valve's "
                             "rated_current)")
    on_timeout = values.get("lockstep.on_timeout", d.on_timeout)
    if on_timeout not in ON_TIMEOUT:
        raise ParameterError("lockstep.on_timeout", on_timeout, f"one of {list(ON_TIMEOUT)}")
    timeout = float(values.get("lockstep.timeout", d.lockstep_timeout))
    if not (math.isfinite(timeout) and timeout > 0.0):
        raise ParameterError("lockstep.timeout", timeout, "a finite number > 0")
    alone = float(values.get("lockstep.no_controller_timeout", d.no_controller_timeout))
    if not (math.isfinite(alone) and alone >= 0.0):
        raise ParameterError("lockstep.no_controller_timeout", alone, "a finite number >= 0")
    return Safety(watchdog, failsafe, on_timeout, timeout, alone)


REOFFER_S = 0.1
"""Lockstep: how long a controller activated while a sample waits may take to answer it
before the plant publishes that sample's measurement again (for a controller that answers
only what arrives once it is active)."""


@dataclass
class LockstepSupervision:
    """Lockstep, while a sample waits for its command: when to re-offer it to a controller
    activated meanwhile, and when no controller has been active for too long.

    The caller tells it each change of the confirmed active controllers (:meth:`active`) and
    asks it at a steady period (:meth:`due`) with the sample waiting, if any.
    """

    no_controller_timeout: float  # [s]; 0 = never give up
    since: float | None = None  # wall time since which no controller is active
    reoffer: tuple[int, float] | None = None  # (sample, wall time it is re-offered at)

    def active(self, now: float, any_active: bool, activated: bool, waiting: int | None) -> None:
        """The confirmed active controllers changed at ``now``: ``any_active`` whether one is
        active, ``activated`` whether one became active, ``waiting`` the sample waiting for
        its command (None: none).

        Args:
            now: The wall time [s].
            any_active: Whether a controller is confirmed active now.
            activated: Whether one became active with this change.
            waiting: The sample waiting for its command, None when none is.
        """
        self.since = None if any_active else (now if self.since is None else self.since)
        if activated and waiting is not None:
            self.reoffer = (waiting, now + REOFFER_S)

    def due(self, now: float, waiting: int | None) -> tuple[int | None, float]:
        """At ``now`` with sample ``waiting`` unanswered (None: none): (the sample to publish
        again now, or None; for how long no controller has been active once that reached the
        timeout, else 0).

        Args:
            now: The wall time [s].
            waiting: The sample waiting for its command, None when none is.

        Returns:
            ``(again, alone)``: the sample to publish again now (None: none) and how long no
            controller has been active [s] once that reached ``no_controller_timeout`` (else 0).
        """
        again = None
        if self.reoffer is not None:
            k, at = self.reoffer
            if waiting != k:
                self.reoffer = None
            elif now >= at:
                again, self.reoffer = k, None
        alone = 0.0 if waiting is None or self.since is None else now - self.since
        return again, alone if 0 < self.no_controller_timeout <= alone else 0.0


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
        """A fresh command at wall time ``now``; True when it cleared a trip.

        Args:
            now: The wall time the command came [s].

        Returns:
            True when the watchdog was tripped and this feed cleared it.
        """
        self.fed = now
        recovered, self.tripped = self.tripped, False
        if recovered:
            self.recovered_samples.append(self.clock.sample_at(now))
        return recovered

    def report(self) -> dict[str, Any]:
        """The watchdog's keys of the plant's /diagnostics status (docs/safety.md).

        Returns:
            ``watchdog_tripped`` (bool) and the trip, fed and recovered samples, each as
            space-separated sample numbers.
        """
        return {"watchdog_tripped": self.tripped,
                "watchdog_trip_samples": " ".join(map(str, self.trip_samples)),
                "watchdog_fed_samples": " ".join(map(str, self.fed_samples)),
                "watchdog_recovered_samples": " ".join(map(str, self.recovered_samples))}

    def check(self, now: float, k: int, timeout: float) -> Verdict:
        """A tick at wall time ``now`` with sample ``k`` published last; ``timeout`` <= 0
        disables the watchdog (and clears a trip, as a feed would).

        Args:
            now: The wall time of the tick [s].
            k: The sample published last.
            timeout: The watchdog timeout [s]; <= 0 disables it.

        Returns:
            The sample from which the fail-safe current applies (None: not tripped), whether this
            check tripped it and whether it cleared a trip.
        """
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
    held command otherwise.

    Args:
        k: The sample integrated.
        held: The held command [A].
        failsafe: The fail-safe current [A].
        failsafe_from: The watchdog's trip sample, None when not tripped.
        conflict: Whether two controllers conflict or one is impersonated.

    Returns:
        The valve current [A] for sample ``k``.
    """
    if conflict or (failsafe_from is not None and k >= failsafe_from):
        return failsafe
    return held
