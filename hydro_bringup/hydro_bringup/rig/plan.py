"""What a run starts, for either runner: its checked arguments (:class:`RunPlan`,
:func:`plan_run`), the rig's node names, and per node the parameters the runner adds to the
scenario's file and the topics it records (:class:`Topology`; TAPPED: taken in-process in one
process); docs/design.md, "Start-up without sleeping"."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from hydro_bringup.cli_support import NODE_TOKEN
from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT, Scenario
from hydro_bringup.closed_loop.strict import checked_scenario, rig_specs, split_scoped
from hydro_bringup.rig.verdict import DEFAULT_MAX_MISSED
from hydro_controller.conditions import check_conditions
from hydro_msgs_py import topics
from hydro_msgs_py.arbitration import INACTIVE
from hydro_msgs_py.qos import LOCKSTEP, TIMINGS
from hydro_msgs_py.scenario import load_params_file
from hydro_plant.params import DesignBounds, GainCondition, ParameterError

NODE_MODULES = {PLANT: "hydro_plant.node", OBSERVER: "hydro_observer.node",
                CONTROLLER: "hydro_controller.node"}
RECORDER = "hydro_recorder"
"""The recorder node's name (running.recorder), which no further node may take."""


TAPPED: dict[str, tuple[str, str]] = {
    topics.POSITION: (PLANT, "expected_subscribers.position"),
    topics.TRUTH: (PLANT, "expected_subscribers.truth"),
    topics.CLOCK: (PLANT, "expected_subscribers.clock"),
    topics.ESTIMATE: (OBSERVER, "expected_subscribers.estimate"),
}
"""The rig topics a recorder in the nodes' process takes in-process (RigNode.taps), with the
node and parameter that count its subscribers: what the nodes publish as CDR bytes and no
node needs to see the recorder take (the command stays a subscription: the recorder
arbitrates every sender's commands as the plant does; the pressure difference is a message
object)."""


@dataclass(frozen=True)
class Topology:
    """What the runner starts for a scenario: per node the parameters it adds to the file's,
    the topics it records, and of those the ones it takes in-process (``tapped``)."""

    timing: str
    overrides: dict[str, dict[str, Any]]
    recorded: dict[str, str]  # topic -> type
    tapped: tuple[str, ...] = ()

    def in_process(self) -> Topology:
        """This topology with the recorder in the nodes' process: TAPPED taken in-process, the
        recorder no longer among those topics' expected subscribers."""
        overrides = {node: dict(values) for node, values in self.overrides.items()}
        tapped = tuple(t for t in self.recorded if t in TAPPED)
        for topic in tapped:
            node, key = TAPPED[topic]
            overrides[node][key] -= 1
        return replace(self, overrides=overrides, tapped=tapped)


def topology(scenario: Scenario, timing: str, params: Mapping[str, Any] | None = None,
             standby: int = 0, external: int = 0, active: str = CONTROLLER) -> Topology:
    """Expected subscriptions per published topic: each consumer of the standard graph, the
    recorder, the ``standby`` controllers (each takes the active controller's inputs, and
    its commands: counted short, a gate would open before the plant or the active controller
    had matched) and the ``external`` controllers (the inputs ours take, not the commands:
    docs/controllers.md); a recorder in the nodes' process: :meth:`Topology.in_process`.
    ``active``: the controller that drives the valve; ours starts inactive when it is another."""
    plant_p = scenario.params[PLANT]
    observer_fb = scenario.state_source == "observer"
    pressure = bool(plant_p.get("publish_pressure", False) or plant_p.get("ideal_state_sensor",
                                                                          False))
    truth = bool(plant_p.get("publish_truth", True))
    recorded = [topics.POSITION, topics.ESTIMATE, topics.COMMAND]
    recorded += [topics.TRUTH] if truth else []
    recorded += [topics.PRESSURE_DIFFERENCE] if pressure else []
    recorded += [topics.CLOCK] if timing == LOCKSTEP else []
    plain, scoped = split_scoped(params or {})
    common = {**plain, "duration": float(scenario.duration), "timing": timing}
    # lockstep with the observer beside the loop (the controller does not wait for it): the
    # plant waits for its estimates too, or it falls behind and loses samples
    paced = timing == LOCKSTEP and not observer_fb
    overrides = {
        PLANT: {**common, "lockstep.await_estimate": paced,
                # observer, controller, recorder, standbys, external controllers
                "expected_subscribers.position": 3 + standby + external,
                "expected_subscribers.pressure_difference":
                    (1 + (not observer_fb) * (1 + standby + external)) if pressure else 0,
                "expected_subscribers.truth": 1 if truth else 0,
                "expected_subscribers.clock": 1 if timing == LOCKSTEP else 0},
        OBSERVER: {**common, "expected_subscribers.estimate":
                   1 + observer_fb * (1 + standby + external) + paced},
        # plant, observer, recorder, standbys
        CONTROLLER: {**common, "expected_subscribers.command": 3 + standby,
                     **({} if active == CONTROLLER else {"lifecycle.start": INACTIVE})},
    }
    declared = rig_specs()  # a node's own section holds only its own parameters (strict)
    # a node-scoped -p wins over a plain one (as in rcl); the runner's own values over both
    def own(node: str, given: bool) -> dict[str, Any]:
        return {k: v for k, v in overrides[node].items()
                if (k in plain) == given and k in declared[f"/{node}"]}

    overrides = {node: {**own(node, True), **scoped.get(node, {}), **own(node, False)}
                 for node in overrides}
    order = [t for t in topics.ALL_TOPICS if t in recorded]
    return Topology(timing, overrides, {t: topics.MESSAGE_TYPES[t] for t in order})


def controller_params(per_node: Mapping[str, Mapping[str, Any]], name: str) -> dict[str, Any]:
    """A further controller node's parameters from a params file: the '/**' values, the
    'hydro_controller' section, then the node's own section on top."""
    def section(node: str) -> dict[str, Any]:
        return dict(next((v for k, v in per_node.items() if k.strip("/") == node), {}))

    return {**section("**"), **section(CONTROLLER), **section(name)}


@dataclass(frozen=True)
class RunPlan:
    """A run's checked arguments: the scenario (its parameter file with the runner's ``params``
    in each node's section), the timing, the topology, the standby controllers, the rig's
    namespace and the share of realtime samples that may miss their deadline."""

    config: Path
    per_node: dict[str, dict[str, Any]]
    params: dict[str, Any]
    scenario: Scenario
    timing: str
    topology: Topology
    standby: tuple[str, ...]
    namespace: str
    max_missed: float
    conditions: tuple[GainCondition, ...]
    external: tuple[tuple[str, tuple[str, ...]], ...] = ()  # (node name, command line)
    active: str = CONTROLLER  # the controller that drives the valve from sample 0

    @property
    def controllers(self) -> tuple[str, ...]:
        """Every controller node of the run: ours, the standbys, the external ones."""
        return (CONTROLLER, *self.standby, *(name for name, _ in self.external))

    def standby_overrides(self, name: str) -> dict[str, Any]:
        """A further controller's parameters: the controller's, its own, the runner's; it
        starts inactive (tracking the state), its commands watched by the other standbys but
        not by the active controller."""
        declared = rig_specs()[f"/{CONTROLLER}"]
        own = self.topology.overrides[CONTROLLER]
        return {**{k: v for k, v in controller_params(self.per_node, name).items()
                   if k in declared},
                **own, "expected_subscribers.command": own["expected_subscribers.command"] - 1,
                "lifecycle.start": INACTIVE}


def plan_run(config: Path, *, duration: float | None = None, timing: str | None = None,
             params: Mapping[str, Any] | None = None, standby: Sequence[str] = (),
             namespace: str = "", max_missed: float = DEFAULT_MAX_MISSED,
             external: Sequence[tuple[str, Sequence[str]]] = (),
             active: str = CONTROLLER) -> RunPlan:
    """Load and check a run's arguments (GraphRunner's); ParameterError / ScenarioError: one
    line, ValueError for a malformed namespace or max_missed. ``external``: (node name,
    command line) of controllers that are not ours; ``active``: ours or one of them."""
    namespace = topics.check_namespace(namespace)
    if not 0.0 <= max_missed <= 1.0:
        raise ValueError(f"max_missed = {max_missed!r}: allowed a share in [0, 1]")
    names = tuple(n.strip("/") for n in standby)
    outside = tuple((n.strip("/"), tuple(cmd)) for n, cmd in external)
    every = (*names, *(n for n, _ in outside))
    for kind, name in [*(("standby", n) for n in names), *(("controller-exe", n)
                                                           for n, _ in outside)]:
        if not NODE_TOKEN.fullmatch(name):
            raise ParameterError(kind, name, "a node name: letters, digits and '_', "
                                 "not starting with a digit")
        if name in NODE_MODULES or name == RECORDER or every.count(name) > 1:
            raise ParameterError(kind, name, "distinct node names other than the rig's")
    if any(not cmd for _, cmd in outside):
        raise ParameterError("controller-exe", "", "NAME=COMMAND, with a command")
    active = active.strip("/")
    if active not in (CONTROLLER, *(n for n, _ in outside)):
        raise ParameterError("active", active, f"{CONTROLLER} or the NAME of a --controller-exe")
    per_node = load_params_file(config)
    given = dict(params or {})
    scenario = checked_scenario(config, per_node, given, duration, names)  # fills per_node
    chosen = timing or str(scenario.params[PLANT].get("timing", LOCKSTEP))
    if chosen not in TIMINGS:
        raise ParameterError("timing", chosen, f"one of {list(TIMINGS)}")
    conditions = check_conditions(
        scenario.controller, DesignBounds.from_params(scenario.params[CONTROLLER]),
        observer_fed=scenario.state_source == "observer", observer=scenario.observer,
        te=scenario.te)
    return RunPlan(config, per_node, given, scenario, chosen,
                   topology(scenario, chosen, given, len(names), len(outside), active), names,
                   namespace, max_missed, tuple(conditions), outside, active)


__all__ = ["NODE_MODULES", "RECORDER", "TAPPED", "RunPlan", "Topology", "controller_params",
           "plan_run", "topology"]
