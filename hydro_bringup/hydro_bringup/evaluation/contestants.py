"""Who runs the battery: the paper's four laws (each with its figure's controller section) and a
law plugin (closed_loop.plugins), as edits of a case's parameter file (docs/analysis.md)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydro_bringup.closed_loop.plugins import LawPlugin, scenario_law, with_values
from hydro_bringup.closed_loop.scenario_files import resolve_scenario
from hydro_bringup.evaluation.battery import CONTROLLER, Params
from hydro_msgs_py.scenario import load_params_file

PAPER_LAWS = (
    ("linear_smc", "fig2", "first-order SMC, linear surface (Fig. 2), full state"),
    ("second_order_smc", "fig3", "second-order SMC (Fig. 3), full state"),
    ("nested_smc", "fig4", "nested SMC, sign() (Fig. 4), full state"),
    ("nested_smc_tanh", "fig7", "nested SMC, tanh, fed by the observer (Fig. 7, (45), (50))"),
)
"""The four laws: name, the scenario whose controller section they take, what they are."""


@dataclass(frozen=True)
class Contestant:
    """A controller of the scorecard: a built-in law (its controller section) or a plugin."""

    name: str
    title: str
    controller: Mapping[str, Any] | None = None  # the built-in law's section
    plugin: LawPlugin | None = None
    plugin_params: Mapping[str, Mapping[str, Any]] | None = None  # the plugin's own file

    @property
    def is_plugin(self) -> bool:
        return self.plugin is not None

    def params(self, case_params: Params) -> Params:
        """The case's parameter file with this contestant's controller in it."""
        out = {k: dict(v) for k, v in case_params.items()}
        if self.controller is not None:
            u_max = out[CONTROLLER].get("u_max", 0.0)
            out[CONTROLLER] = {**self.controller, "u_max": u_max}
        for section, values in (self.plugin_params or {}).items():
            out.setdefault(section, {}).update(values)
        return out

    def law(self, per_node: Mapping[str, Mapping[str, Any]]) -> LawPlugin | None:
        """The plugin with its values read from ``per_node`` (None for a built-in law)."""
        return None if self.plugin is None else with_values(self.plugin, per_node)


def paper_laws() -> list[Contestant]:
    """The paper's four laws, each with its figure file's controller section (gains, state
    source); the battery's case then sets u_max (the law limits itself to the rating)."""
    out = []
    for variant, figure, title in PAPER_LAWS:
        per_node = load_params_file(resolve_scenario(Path(figure)))
        section = dict(per_node[CONTROLLER])
        section["variant"] = variant
        out.append(Contestant(variant, title, controller=section))
    return out


def plugin_contestant(name: str, params_file: Path | None = None) -> Contestant:
    """The law plugin ``name`` (an entry point of group hydro_rig.laws), its parameters from
    ``params_file`` (its node's section) where given, else its defaults; x3_ref from the case.

    Raises:
        PluginError: not installed, does not load, or is no law (one line).
        ScenarioError: a params file that does not load.
    """
    extra = load_params_file(params_file) if params_file is not None else {}
    plugin = scenario_law(extra, {"composed.law": name})
    assert plugin is not None
    title = f"law plugin {name} ({plugin.law.__module__}.{plugin.law.__name__})"
    return Contestant(name, title, plugin=plugin, plugin_params=extra)
