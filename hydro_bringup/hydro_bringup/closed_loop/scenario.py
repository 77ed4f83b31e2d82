"""A scenario: everything one run needs (plant, observer, controller, faults, Te, duration),
built from a ROS 2 parameter file, and the rig's node names; docs/design.md, "The layers".
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydro_bringup.closed_loop.plugins import LawPlugin
from hydro_controller.conditions import check_conditions
from hydro_controller.laws import Controller, make_controller, state_source
from hydro_msgs_py.parameters import sample_period
from hydro_msgs_py.scenario import load_params_file, params_for
from hydro_observer.smo import SlidingModeObserver, observer_from_params
from hydro_plant.faults import FaultConfig, faults_from_params
from hydro_plant.model import Plant, initial_state, plant_from_params
from hydro_plant.params import Array, DesignBounds, ParameterError, require_positive

PLANT, OBSERVER, CONTROLLER = "hydro_plant", "hydro_observer", "hydro_controller"
LOG = logging.getLogger("hydro.engine")


@dataclass(frozen=True)
class Scenario:
    """Everything a run needs, built from a ROS 2 parameter file (config/*.yaml)."""

    te: float
    duration: float
    plant: Plant
    x0: Array
    observer: SlidingModeObserver
    z0: Array
    controller: Controller
    state_source: str
    params: Mapping[str, Mapping[str, Any]]
    faults: FaultConfig = dataclasses.field(default_factory=FaultConfig)
    law: LawPlugin | None = None
    """A law plugin that commands in place of ``controller`` (closed_loop.plugins)."""

    @property
    def samples(self) -> int:
        """Number of control samples in the run, round(duration / T_e)."""
        return int(round(self.duration / self.te))

    @classmethod
    def from_params(
        cls, per_node: Mapping[str, Mapping[str, Any]], duration: float | None = None
    ) -> Scenario:
        """Build the cores of a run from a loaded parameter file.

        A design condition of the law that does not hold is logged as a warning, never refused.

        Args:
            per_node: node name -> parameters as a params file holds them ('/**' merged in).
            duration: the run's length [s]; None: the plant's ``duration`` (default 0.5 s).

        Returns:
            The scenario (its ``law`` None: :mod:`hydro_bringup.closed_loop.strict` adds a
            plugin).

        Raises:
            ParameterError: a value a core refuses, a duration not > 0, or an observer's or
                controller's Te other than the plant's.
        """
        plant_p = params_for(PLANT, per_node)
        obs_p = params_for(OBSERVER, per_node)
        ctrl_p = params_for(CONTROLLER, per_node)
        source = state_source(ctrl_p)
        te = sample_period(plant_p)
        for name, p in ((OBSERVER, obs_p), (CONTROLLER, ctrl_p)):
            if sample_period(p) != te:
                raise ParameterError(f"{name}.Te", p.get("Te"), f"the plant's Te = {te}")
        run_time = duration if duration is not None else plant_p.get("duration", 0.5)
        controller = make_controller(ctrl_p)
        observer = observer_from_params(obs_p)
        for condition in check_conditions(controller, DesignBounds.from_params(ctrl_p),
                                          observer_fed=source == "observer",
                                          observer=observer, te=te):
            if not condition.holds:  # a warning, never silence: the rig exists to break them
                LOG.warning("%s: %s", type(controller).__name__, condition.describe())
        return cls(
            te=te,
            duration=float(require_positive("duration", run_time)),
            plant=plant_from_params(plant_p),
            x0=initial_state(plant_p),
            observer=observer,
            z0=initial_state(obs_p),
            controller=controller,
            state_source=source,
            params={PLANT: plant_p, OBSERVER: obs_p, CONTROLLER: ctrl_p},
            faults=faults_from_params(plant_p),
        )

    @classmethod
    def from_file(cls, path: str | Path, duration: float | None = None) -> Scenario:
        """Load a scenario file (config/<name>.yaml) unchecked; :func:`strict.load_scenario`
        checks it first.

        Args:
            path: the parameter file.
            duration: as for :meth:`from_params`.

        Returns:
            The scenario.

        Raises:
            ScenarioError: the file cannot be read or parsed (one line).
            ParameterError: as for :meth:`from_params`.
        """
        return cls.from_params(load_params_file(path), duration)
