"""The parameters every node of a run takes (the '/**' section of a scenario file): Te, the
duration, the timing mode, the nominal model ``model.*`` and each publisher's
``expected_subscribers.*`` start gate (docs/interfaces.md, "Parameters"). The model's fields
come from the node (``common_specs(ServoParams)``): the runtime does not import hydro_plant.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, Self, cast

from hydro_msgs_py.parameters import DEFAULT_TE, ParameterError, require_positive, sample_period
from hydro_msgs_py.qos import LOCKSTEP, TIMINGS
from hydro_node_common.specs import Spec

DEFAULT_DURATION = 0.5  # hydro_bringup.closed_loop.scenario.Scenario's default


def common_specs(nominal_model: Any) -> list[Spec]:
    """The parameters every node takes (the '/**' section): Te, duration, timing, and model.*
    for each field of the ``nominal_model`` dataclass (hydro_plant.params.ServoParams)."""
    specs = [
        Spec("Te", DEFAULT_TE, "control/sample period T_e [s] (20 us in the paper)",
             read_only=True, low=0.0, low_open=True),
        Spec("duration", DEFAULT_DURATION, "run length in simulated time [s]",
             read_only=True, low=0.0, low_open=True),
        Spec("timing", LOCKSTEP, "lockstep: the plant waits for each command (deterministic); "
             "realtime: the plant steps on the wall clock", read_only=True, choices=TIMINGS),
    ]
    for f in fields(nominal_model):
        specs.append(Spec(f"model.{f.name}", float(cast(float, f.default)),
                          f"nominal model parameter {f.name} of eqs. (1)-(3), SI units",
                          read_only=True, low=0.0, low_open=True))
    return specs


def expected_subscribers_spec(short: str, default: int) -> Spec:
    """How many matched subscriptions a publisher waits for before its first message."""
    return Spec(f"expected_subscribers.{short}", default,
                f"hold the first message on this node's {short} topic until this many "
                "subscriptions are matched (lockstep needs every consumer matched before "
                "sample 0; the graph runner sets it, a recorder included; the default is the "
                "standard graph's consumers)", read_only=True, low=0, high=1000)


@dataclass(frozen=True)
class RunSettings:
    """What every node of a run shares ('/**'), checked: Te [s], the number of samples of
    ``duration`` and the timing mode. A node's setup (the core objects it builds from its
    parameters) extends it with its own fields (:meth:`of`)."""

    te: float
    samples: int
    timing: str

    @classmethod
    def of(cls, run: RunSettings, **own: Any) -> Self:
        """This setup from the checked settings ``run`` and the node's ``own`` fields."""
        return cls(te=run.te, samples=run.samples, timing=run.timing, **own)


def run_settings(values: Mapping[str, Any]) -> RunSettings:
    """Te, the number of samples of `duration` and the timing mode, checked: what every node
    of a run shares ('/**' in the scenario files)."""
    te = sample_period(values)
    duration = float(require_positive("duration", values.get("duration", DEFAULT_DURATION)))
    timing = values.get("timing", LOCKSTEP)
    if timing not in TIMINGS:
        raise ParameterError("timing", timing, f"one of {list(TIMINGS)}")
    return RunSettings(te, int(round(duration / te)), timing)
