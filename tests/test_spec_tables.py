"""The three nodes' parameter tables (hydro_plant.specs, hydro_observer.specs,
hydro_controller.specs): what the runtime declares, each name once, every default allowed by
its own bounds, the "allowed" prose derived from the bounds except where they cannot say it,
and docs/parameters.md generated from them (scripts/gen_docs.py), never stale.
"""

from __future__ import annotations

import gen_docs
import pytest
from rclpy.parameter import Parameter

from hydro_controller.specs import CONTROLLER_SPECS
from hydro_node_common.overrides import rig_specs
from hydro_node_common.specs import Spec, allowed_text
from hydro_observer.specs import OBSERVER_SPECS
from hydro_plant.specs import PLANT_SPECS

TABLES = {"hydro_plant": PLANT_SPECS, "hydro_observer": OBSERVER_SPECS,
          "hydro_controller": CONTROLLER_SPECS}
# where bounds cannot say it: a bound relative to another parameter, an array's layout
WRITTEN = {"dk_l", "disturbance.times", "disturbance.values", "initial_state",
           "disturbance.value", "disturbance.amplitude", "disturbance.offset"}


def test_the_runtime_declares_each_nodes_table() -> None:
    assert rig_specs() == {node: list(table) for node, table in TABLES.items()}


@pytest.mark.parametrize("node", TABLES)
def test_each_parameter_is_in_a_table_once(node: str) -> None:
    names = [s.name for s in TABLES[node]]
    assert len(names) == len(set(names)), sorted(n for n in names if names.count(n) > 1)


def _rows() -> list[tuple[str, Spec]]:
    return [(node, s) for node, table in TABLES.items() for s in table]


@pytest.mark.parametrize(("node", "spec"), _rows(), ids=[f"{n}:{s.name}" for n, s in _rows()])
def test_the_default_is_allowed_and_the_prose_comes_from_the_bounds(node: str,
                                                                    spec: Spec) -> None:
    if not isinstance(spec.default, Parameter.Type):
        if spec.low is not None:
            assert spec.default > spec.low if spec.low_open else spec.default >= spec.low
        if spec.high is not None:
            assert spec.default <= spec.high
        if spec.choices:
            assert spec.default in spec.choices
    derived = allowed_text(spec.type, spec.low, spec.high, spec.low_open, spec.choices)
    if spec.name in WRITTEN:
        assert spec.allowed and spec.allowed != derived
    else:
        assert spec.allowed == derived


def test_every_parameter_is_described() -> None:
    assert [f"{n}:{s.name}" for n, s in _rows() if not s.description.strip()] == []


def test_the_parameter_reference_is_the_tables() -> None:
    """docs/parameters.md is what scripts/gen_docs.py writes from the tables today."""
    assert gen_docs.PARAMETERS_MD.read_text(encoding="utf-8") == gen_docs.parameters_md(), \
        "docs/parameters.md is stale: run python scripts/gen_docs.py"


def test_the_reference_has_a_row_for_each_parameter_of_each_node() -> None:
    text = gen_docs.parameters_md()
    sections = {title.split("\n", 1)[0]: body for title, body in
                (part.split("\n", 1) for part in text.split("\n## ")[1:])}
    shared = sections.pop("Every node (`/**`)")
    assert list(sections) == list(TABLES)
    for node, table in TABLES.items():
        for spec in table:
            row = f"| `{spec.name}` | {spec.type.name.lower()} | "
            assert (row in sections[node]) != (row in shared), f"{node}:{spec.name}"
            assert sections[node].count(row) + shared.count(row) == 1, f"{node}:{spec.name}"
