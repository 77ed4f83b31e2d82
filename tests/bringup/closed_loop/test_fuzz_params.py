"""Property-based tests over parameter files: whatever a file or a ``-p``
holds, checking it (hydro_bringup.closed_loop.strict, what ``hydro run`` does before any node
starts) either
refuses it with our one-line error or accepts only values every node would declare: known
names, rcl's types, finite, in the descriptors' ranges, and a run of at least one sample with
the reference and the initial states inside the cylinder.

Pure validation, no DDS; bounded examples (a few seconds). A longer soak: HYPOTHESIS_EXAMPLES.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from hydro_bringup.cli import parse_param
from hydro_bringup.closed_loop.plugins import PluginError
from hydro_bringup.closed_loop.strict import ROS_OWN, checked_scenario, rig_specs
from hydro_msgs_py.scenario import ScenarioError, Value, load_params_file, matches
from hydro_plant.limits import MeasurementRanges
from hydro_plant.params import ParameterError

CONFIG = Path(__file__).resolve().parents[3] / "config"
BASE = load_params_file(CONFIG / "fig7.yaml")
SPECS = rig_specs()
NAMES = sorted(set().union(*SPECS.values()))
ERRORS = (ScenarioError, ParameterError, PluginError)  # each one line
FUZZ = settings(max_examples=int(os.environ.get("HYPOTHESIS_EXAMPLES", "150")), deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

floats = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from(
    [1e300, -1e300, 5e-324, 1e-15, 0.0, -0.0, 0.3, 0.30000000000000004, 1e6])
scalars = floats | st.integers(-(2**70), 2**70) | st.booleans() | st.text(max_size=6)
values = (scalars | st.lists(floats, min_size=0, max_size=4)
          | st.lists(scalars, min_size=1, max_size=3)
          | st.dictionaries(st.sampled_from(["a", "b", "timeout"]), scalars, max_size=2))
sections = st.sampled_from(["/**", "hydro_plant", "hydro_observer", "hydro_controller",
                            "hydro_observr", "*", "rig1/hydro_plant", "/**/hydro_controller",
                            "hydro_recorder"])
keys = st.sampled_from(NAMES) | st.text("abcdefghijklmnopqrstuvwxyz_.", min_size=1, max_size=12)
mutations = st.lists(st.tuples(st.sampled_from(["set", "set", "set", "drop_key",
                                                "drop_section"]), sections, keys, values),
                     min_size=1, max_size=4)


def _mutated(changes: list[tuple[str, str, str, Any]]) -> dict[str, dict[str, Any]]:
    per_node: dict[str, dict[str, Any]] = {k.strip("/") or "/": dict(v) for k, v in BASE.items()}
    for action, section, key, value in changes:
        if action == "drop_section":
            per_node.pop(section, None)
        elif action == "drop_key":
            per_node.get(section, {}).pop(key, None)
        else:
            per_node.setdefault(section, {})[key] = value
    return per_node


def _write(path: Path, per_node: dict[str, dict[str, Any]]) -> None:
    """As a parameter file, each parameter a dotted key (a mapping value nests below it)."""
    document = {name: {"ros__parameters": params} for name, params in per_node.items()}
    path.write_text(yaml.safe_dump(document, sort_keys=False), encoding="utf-8")


def _one_line(exc: BaseException) -> None:
    text = str(exc)
    assert text and "\n" not in text and "Traceback" not in text, repr(text)


def _finite(value: Any) -> bool:
    items = value if isinstance(value, list) else [value]
    return all(math.isfinite(v) for v in items if isinstance(v, float))


def _accepted_only_what_nodes_declare(file_params: dict[str, dict[str, Value]],
                                      overrides: dict[str, Any]) -> None:
    """The oracle: each name known where it goes, each value of its spec's type, finite and
    in the spec's range."""
    for pattern, params in file_params.items():
        applies = [fqn for fqn in SPECS if matches(pattern, fqn)]
        assert applies, pattern
        for key, value in params.items():
            specs = [SPECS[fqn][key] for fqn in applies if key in SPECS[fqn]]
            assert specs or key in ROS_OWN, (pattern, key)
            for spec in specs:
                _of_spec(spec, value)
    for name, value in overrides.items():
        specs = [s[name] for s in SPECS.values() if name in s]
        assert specs or name in ROS_OWN, name
        for spec in specs:
            _of_spec(spec, value)


def _of_spec(spec: Any, value: Any) -> None:
    kind = spec.type.name
    assert isinstance(value, list) == kind.endswith("_ARRAY"), (spec.name, value)
    want = {"BOOL": bool, "INTEGER": int, "DOUBLE": float, "STRING": str}[
        kind.removesuffix("_ARRAY")]
    items = value if isinstance(value, list) else [value]
    assert all(type(v) is want for v in items), (spec.name, value)
    assert _finite(value), (spec.name, value)
    if want in (int, float):
        assert all((spec.low is None or v >= spec.low) and (spec.high is None or v <= spec.high)
                   for v in items), (spec.name, value)
    if spec.choices:
        assert value in spec.choices, (spec.name, value)


def _check(path: Path, overrides: dict[str, Any]) -> None:
    """Load and check as hydro run does; refused: one line; accepted: the properties."""
    try:
        per_node = load_params_file(path)
        loaded = {k: dict(v) for k, v in per_node.items()}
        scenario = checked_scenario(path, per_node, overrides)
    except ERRORS as exc:
        _one_line(exc)
        event(f"refused: {type(exc).__name__}")
        return
    event("accepted")
    _accepted_only_what_nodes_declare(loaded, overrides)
    assert scenario.te >= 1e-9 and scenario.samples >= 1
    ranges = MeasurementRanges.of(scenario.plant.servo)
    assert abs(scenario.controller.x3_ref) <= ranges.stroke
    for state in (scenario.x0, scenario.z0):
        assert abs(state[2]) <= ranges.stroke and abs(state[0]) <= ranges.pressure
    for params in scenario.params.values():
        assert all(_finite(v) for v in params.values())


@FUZZ
@given(changes=mutations)
def test_a_mutated_scenario_is_refused_in_one_line_or_holds_only_valid_values(
    changes: list[tuple[str, str, str, Any]], tmp_path: Path
) -> None:
    path = tmp_path / "fuzz.yaml"
    _write(path, _mutated(changes))
    _check(path, {})


@FUZZ
@given(key=keys, value=values)
def test_a_p_override_is_refused_in_one_line_or_valid(key: str, value: Any,
                                                       tmp_path: Path) -> None:
    """``-p key:=value`` typed as rcl types it (cli.parse_param), then checked with fig7."""
    text = yaml.safe_dump(value, default_flow_style=True, width=1_000_000).strip()
    text = text.removesuffix("...").strip()
    try:
        name, typed = parse_param(f"{key}:={text}")
    except ValueError as exc:
        _one_line(exc)
        return
    _check(CONFIG / "fig7.yaml", {name: typed})


@FUZZ
@given(text=st.text(max_size=200))
def test_any_text_is_a_parameter_file_or_a_one_line_error(text: str, tmp_path: Path) -> None:
    path = tmp_path / "text.yaml"
    path.write_text(text, encoding="utf-8")
    _check(path, {})


@FUZZ
@given(raw=st.binary(max_size=64))
def test_bytes_that_are_no_utf8_are_a_one_line_error(raw: bytes, tmp_path: Path) -> None:
    path = tmp_path / "raw.yaml"
    path.write_bytes(FIG7_BYTES[:200] + raw)
    _check(path, {})


FIG7_BYTES = (CONFIG / "fig7.yaml").read_bytes()
