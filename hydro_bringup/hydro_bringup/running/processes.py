"""The rig as node processes (``processes=True``), seen from the runner: which processes it
starts (hydro_bringup.running.children runs them), the parameters it fetches from them, and
the plant's release from sample 0 once the plant follows its controllers.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT
from hydro_bringup.rig.plan import NODE_MODULES, RunPlan
from hydro_bringup.running.children import Children, ChildSpec
from hydro_bringup.running.param_fetch import ParameterFetch
from hydro_bringup.running.plant_view import ChildPlant, PlantRelease, PlantView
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


__all__ = ["ProcessRig"]
