"""The parameters every node of a run takes (the '/**' section of a scenario file): the sample
period Te, the duration, the timing mode and the nominal model ``model.*`` (eqs. (1)-(3)), and
each publisher's ``expected_subscribers.*`` start gate.

They live in the plant's package because they are the plant's: the nominal model is
:class:`hydro_plant.params.ServoParams` and Te is checked by its ``sample_period``; the observer
and the controller, which depend on the plant's parameters anyway, import them from here and
never from the plant's node module. (In the node runtime, hydro_node_common, they would tie it
to hydro_plant, whose node depends on the runtime: a circle between packages.)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields
from typing import Any, cast

from hydro_msgs_py.qos import LOCKSTEP, TIMINGS
from hydro_node_common import POSITIVE, Spec
from hydro_plant.params import ParameterError, ServoParams, require_positive, sample_period

DEFAULT_TE = 2e-5  # hydro_plant.params.sample_period's default
DEFAULT_DURATION = 0.5  # hydro_bringup.closed_loop.engine.Scenario's default


def common_specs() -> list[Spec]:
    """The parameters every node takes (the '/**' section): Te, duration, timing, model.*."""
    specs = [
        Spec("Te", DEFAULT_TE, "control/sample period T_e [s] (20 us in the paper)",
             POSITIVE, read_only=True, low=0.0),
        Spec("duration", DEFAULT_DURATION, "run length in simulated time [s]",
             POSITIVE, read_only=True, low=0.0),
        Spec("timing", LOCKSTEP, "lockstep: the plant waits for each command (deterministic); "
             "realtime: the plant steps on the wall clock", read_only=True, choices=TIMINGS),
    ]
    for f in fields(ServoParams):
        specs.append(Spec(f"model.{f.name}", float(cast(float, f.default)),
                          f"nominal model parameter {f.name} of eqs. (1)-(3), SI units",
                          POSITIVE, read_only=True, low=0.0))
    return specs


def expected_subscribers_spec(short: str, default: int) -> Spec:
    """How many matched subscriptions a publisher waits for before its first message."""
    return Spec(f"expected_subscribers.{short}", default,
                f"hold the first message on this node's {short} topic until this many "
                "subscriptions are matched (lockstep needs every consumer matched before "
                "sample 0; the graph runner sets it, a recorder included; the default is the "
                "standard graph's consumers)", "an integer in [0, 1000]",
                read_only=True, low=0, high=1000)


def run_settings(values: Mapping[str, Any]) -> tuple[float, int, str]:
    """Te, the number of samples of `duration` and the timing mode, checked: what every node
    of a run shares ('/**' in the scenario files)."""
    te = sample_period(values)
    duration = float(require_positive("duration", values.get("duration", DEFAULT_DURATION)))
    timing = values.get("timing", LOCKSTEP)
    if timing not in TIMINGS:
        raise ParameterError("timing", timing, f"one of {list(TIMINGS)}")
    return te, int(round(duration / te)), timing
