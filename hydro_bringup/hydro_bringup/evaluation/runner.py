"""One case of the battery for one contestant, on the compiled loop (closed_loop.blocks):
:func:`run_case`; the cases in docs/analysis.md, "Scorecard".
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from hydro_bringup.closed_loop.blocks import BlockLoop, copy_block, join_blocks
from hydro_bringup.closed_loop.plugins import LawPlugin
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_bringup.evaluation.battery import DURATION, Case
from hydro_bringup.evaluation.contestants import Contestant
from hydro_plant.params import Array

REFERENCE_BLOCK = 5
"""Samples per step of a built-in law's staircase reference (0.1 ms at T_e = 20 us)."""


@dataclass(frozen=True)
class Record:
    """One run: the samples the scorecard reads, and the loop's counters."""

    te: float
    t: Array
    x3: Array
    reference: Array  # x3ref(t_k)
    u: Array  # commanded
    u_applied: Array  # what the valve got
    plant_guards: int
    observer_guards: int
    controller_guards: int
    saturated: int
    diverged_at: int


def shifted(law: Any, shift: Callable[[int], float]) -> type:
    """A plugin class whose instances run ``law`` on y - shift(k) and z3 - shift(k)."""

    class Shifted:
        NODE_NAME = law.NODE_NAME
        PARAMETERS = law.PARAMETERS

        def __init__(self, parameters: Mapping[str, float], te: float) -> None:
            self.inner = law(parameters, te)

        def command(self, k: int, y: float, z1: float, z2: float, z3: float) -> float:
            s = shift(k)
            return float(self.inner.command(k, y - s, z1, z2, z3 - s))

    return Shifted


@contextlib.contextmanager
def conditions_quiet() -> Iterator[None]:
    """Within: no warning for a violated gain condition when a scenario is built (the
    scorecard and the sweep report the conditions themselves); the logger as it was after."""
    log = logging.getLogger("hydro.engine")
    was, log.disabled = log.disabled, True
    try:
        yield
    finally:
        log.disabled = was


def scenario_of(contestant: Contestant, case: Case, per_node: Mapping[str, Any],
                duration: float) -> Scenario:
    """The run's scenario: the case's file with the contestant's controller (a plugin commands
    from the observer's estimate, as the composed rig feeds it)."""
    with conditions_quiet():  # the conditions' warnings: scored
        scenario = Scenario.from_params(per_node, duration)
    plugin = contestant.law(per_node)
    if plugin is None:
        return scenario
    values = dict(plugin.values)
    if "x3_ref" in values:
        values["x3_ref"] = float(scenario.controller.x3_ref)
    law: LawPlugin = dataclasses.replace(plugin, values=values)
    if case.sine is not None:
        te, sine = scenario.te, case.sine
        law = dataclasses.replace(law, law=shifted(
            plugin.law, lambda k: sine.at(k * te) - sine.offset))
    return dataclasses.replace(scenario, law=law, state_source="observer")


def run_case(contestant: Contestant, case: Case, base: Mapping[str, Any],
             duration: float = DURATION) -> Record:
    """Run ``case`` (applied to the battery's ``base`` file) with ``contestant``.

    The events a parameter file cannot state are applied between blocks: a step of dk_l (the
    plant's stiffness replaced at a sample boundary) and a sinusoidal reference, which a
    built-in law takes by block (REFERENCE_BLOCK samples: its x3_ref replaced, the laws keep
    no state) and a plugin through :func:`shifted`.
    """
    per_node = contestant.params(case.apply(base))
    scenario = scenario_of(contestant, case, per_node, duration)
    n, te = scenario.samples, scenario.te
    loop = BlockLoop(scenario, capacity=n)
    marks = {0, n}
    if case.dk_step is not None:
        marks.add(min(n, int(round(case.dk_step[0] / te))))
    staircase = case.sine is not None and not contestant.is_plugin
    if staircase:
        marks.update(range(0, n, REFERENCE_BLOCK))
    blocks = []
    for k0, k1 in zip(sorted(marks)[:-1], sorted(marks)[1:], strict=True):
        if case.dk_step is not None and k0 == int(round(case.dk_step[0] / te)):
            loop.set_stiffness(case.dk_step[1])
        if staircase and case.sine is not None:
            loop.set_controller(dataclasses.replace(
                scenario.controller, x3_ref=case.sine.at(k0 * te)))  # type: ignore[type-var]
        blocks.append(copy_block(loop.step(k1 - k0)))
    run = join_blocks(blocks)
    t = np.arange(n) * te
    if case.sine is not None:  # scored against the sine itself, not the staircase
        reference = np.array([case.sine.at(k * te) for k in range(n)])
    else:
        reference = np.full(n, float(scenario.controller.x3_ref))
    c = loop.counts
    return Record(te, t, run.x[:, 2].copy(), reference, run.u.copy(), run.u_applied.copy(),
                  int(c[0]), int(c[1]), int(c[2]), int(c[3]), int(c[4]))
