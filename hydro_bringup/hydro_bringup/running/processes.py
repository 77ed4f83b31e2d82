"""The rig as node processes (``processes=True``), seen from the runner: which processes it
starts (hydro_bringup.running.children runs them), the parameters it fetches from them, the
plant process's answers (:class:`ChildPlant`) and its release from sample 0
(:class:`PlantRelease`) once the plant follows its controllers.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rclpy.parameter import Parameter
from rclpy.task import Future

from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT
from hydro_bringup.rig.plan import NODE_MODULES, RunPlan
from hydro_bringup.running.children import Children, ChildSpec
from hydro_bringup.running.param_fetch import PARAM_RETRY_S, ParameterFetch
from hydro_bringup.running.plant_view import PlantView
from hydro_bringup.running.recorder import Recorder
from hydro_bringup.running.switch import Switch

PAIRED_MODULE = "hydro_bringup.running.observer_controller"  # observer + controller


class ProcessRig:
    """One run's node processes. ``controllers()``: the controllers still running (the
    runner's, without those it killed); ``parameters``: what the runner has fetched so far."""

    def __init__(self, plan: RunPlan, recorder: Recorder, fetch: ParameterFetch,
                 children: Children, controllers: Callable[[], list[str]],
                 parameters: dict[str, dict[str, Any]], paired: bool = False) -> None:
        self.plan = plan
        self.paired = paired
        self.recorder = recorder
        self.fetch = fetch
        self.children = children
        self.controllers = controllers
        self.parameters = parameters
        self.plant: PlantView = ChildPlant(children, recorder)
        self.release = PlantRelease(recorder, fetch, f"{plan.namespace}/{PLANT}",
                                    self.announcing, self.must_be)
        self._switches: dict[str, Switch] = {}  # external controller -> its start-up switch

    @property
    def log_dir(self) -> Path | None:
        """The children's ROS_LOG_DIR and output files."""
        return self.children.log_dir

    def specs(self) -> list[ChildSpec]:
        """The plant (holding sample 0 until released), the observer, the controller (or both
        in one process, ``paired``) and the standby controllers."""
        overrides = self.plan.topology.overrides
        specs = [ChildSpec(name, module, {**overrides[name],
                                          **({"start.hold": True} if name == PLANT else {})})
                 for name, module in NODE_MODULES.items()
                 if not (self.paired and name in (OBSERVER, CONTROLLER))]
        if self.paired:  # an observer-fed controller takes the estimate in-process
            observer = dict(overrides[OBSERVER])
            if self.plan.scenario.state_source == "observer":
                observer["expected_subscribers.estimate"] -= 1
            specs.append(ChildSpec(OBSERVER, PAIRED_MODULE, observer,
                                   partners=((CONTROLLER, overrides[CONTROLLER]),)))
        # the plant, the observer, the recorder, the standbys (ours in standby too)
        watching = 3 + len(self.plan.standby) + (self.plan.active != CONTROLLER)
        common = {**{k: v for k, v in overrides[CONTROLLER].items()
                     if k in ("Te", "duration", "timing")},
                  "expected_subscribers.command": watching}
        return specs + [ChildSpec(name, NODE_MODULES[CONTROLLER],
                                  self.plan.standby_overrides(name), rename=True)
                        for name in self.plan.standby] + [
            ChildSpec(name, "", common, rename=True, executable=command)
            for name, command in self.plan.external]

    def start(self) -> None:
        for spec in self.specs():
            self.children.spawn(spec)
            for name in spec.nodes:
                self.fetch.add(name)

    def announcing(self) -> list[str]:
        """The controllers started here that announce their state (one that starts
        unconfigured announces nothing), fully qualified: the plant confirms them before
        sample 0."""
        outside = {name for name, _ in self.plan.external}  # announce nothing
        return [f"{self.plan.namespace}/{n}" for n in self.controllers()
                if n in self.children.procs and n not in outside
                and self.parameters.get(n, {}).get("lifecycle.start") != "unconfigured"]

    def each_tick(self) -> None:
        self._activate()
        self.release.poll()

    def _activate(self) -> None:
        """The external controllers, once their parameters are in and before the plant is
        released: each configured through its lifecycle services (a standby), the one that
        drives the valve from sample 0 activated too."""
        ns = self.plan.namespace
        for name, _ in self.plan.external:
            if name in self._switches or name not in self.parameters:
                continue
            self._switches[name] = Switch(
                self.recorder, f"{ns}/{name}", [f"{ns}/{c}" for c in self.controllers()],
                timeout_s=30.0, standby_only=name != self.plan.active)

    def must_be(self) -> dict[str, str]:
        """The external controllers (which announce nothing) and the state the plant must
        have confirmed each in before sample 0, fully qualified."""
        ns, plan = self.plan.namespace, self.plan
        return {f"{ns}/{n}": "active" if n == plan.active else "inactive"
                for n, _ in plan.external}

    def waiting(self) -> str:
        """What sample 0 still waits for."""
        failed = [f"{n}: {j.result.error}" for n, j in self._switches.items()
                  if j.done.done() and not j.result.ok]
        if failed:
            return "; starting the external controllers failed: " + "; ".join(failed)
        unconfirmed = self.release.unconfirmed()
        if unconfirmed:
            return f"; the plant has not confirmed the state of {', '.join(unconfirmed)}"
        return ""


class ChildPlant:
    """The plant process of a run (``children`` has none for a rig this runner did not
    start: hydro_bringup.running.record_command)."""

    def __init__(self, children: Children, recorder: Recorder) -> None:
        self.children = children
        self.recorder = recorder

    def done(self) -> bool:
        return PLANT in self.recorder.finals or self.exit_code() is not None

    def failed(self) -> bool:
        return self.exit_code() == 1

    def exit_code(self) -> int | None:
        return self.children.exit_code(PLANT)

    def waiting(self) -> str:
        return ""


class PlantRelease:
    """Processes: let the plant publish sample 0 (``start.hold`` false) once the recorder's
    subscriptions have matched their publishers (their side of the match too: a reliable sample
    sent before it is retransmitted only on the writer's next heartbeat, or lost past the
    history), every fetched node's parameters are in (a standby's too: its services answer, so
    a switch to it does not wait on its discovery) and the plant has confirmed what each
    controller announces (:meth:`unconfirmed`). ``controllers()``: the fully qualified names of
    the controllers to wait for."""

    def __init__(self, recorder: Recorder, fetch: ParameterFetch, plant: str,
                 controllers: Callable[[], list[str]],
                 states: Callable[[], dict[str, str]] = dict) -> None:
        self.recorder = recorder
        self.fetch = fetch
        self.plant = plant  # the plant's fully qualified name (its confirmations' sender)
        self.controllers = controllers
        self.states = states  # controllers the plant must have confirmed in these states
        self._sent: tuple[Future, float] | None = None

    def unconfirmed(self) -> list[str]:
        """The controllers whose announced state the plant has not confirmed yet (its
        confirmations on the announcements' topic): until it has, it refuses an active
        controller's commands, and in realtime its watchdog trips at the start (a lost
        get_state response costs lifecycle_check.REQUEST_TIMEOUT_S)."""
        confirmed = self.recorder.confirmed.get(self.plant, {})
        announced = self.recorder.announced
        return [n for n in self.controllers() if confirmed.get(n, "") != announced.get(n)] \
            + [n for n, state in self.states().items() if confirmed.get(n, "") != state]

    def poll(self) -> None:
        """Release the plant when it may start; ask again when a request is refused or lost."""
        if self._sent is not None:
            future, sent = self._sent
            failed = future.done() and (future.result() is None
                                        or not all(r.successful for r in future.result().results))
            if failed or (not future.done() and time.monotonic() - sent > PARAM_RETRY_S):
                self._sent = None  # refused or lost: ask again on the next tick
            return
        ready = all(s.get_publisher_count() >= 1
                    for s in self.recorder.subscriptions_by_topic.values())
        if ready and self.fetch.complete() and not self.unconfirmed():
            request = self.fetch.clients[PLANT].set_parameters(
                [Parameter("start.hold", value=False)])
            self._sent = (request, time.monotonic())


__all__ = ["ChildPlant", "PlantRelease", "ProcessRig"]
