"""Tests of hydro_msgs_py.scenario, checked against what rcl itself gives a node."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from rclpy.context import Context

from hydro_msgs_py.scenario import (
    ScenarioError,
    dump_params_file,
    load_params_file,
    params_for,
)
from hydro_node_common import ROS_OWN_PARAMETERS, plain

SCENARIO = """\
/**:
  ros__parameters:
    Te: 1.0e-4
    x3_ref: 0.05
    duration: 2.0
    model:
      B: 1.0e+9
      S: 1.1309733552923255e-3
hydro_plant:
  ros__parameters:
    initial_state: [0.0, 0.0, 0.0]
    timing: lockstep
    disturbance: {kind: step, value: 100.0}
    Te: 2.0e-4
/hydro_controller:
  ros__parameters:
    variant: nested_smc
    nested_smc:
      W: 1.0
"""

TRICKY_SCALARS = [
    "y",
    "Y",
    "n",
    "on",
    "Off",
    "True",
    "tRue",
    "010",
    "08",
    "+5",
    "-0x10",
    "0x",
    "1e5",
    "1e-4",
    "5.",
    ".5",
    "+.5e-3",
    "inf",
    "-Infinity",
    "nan",
    ".nan",
    ".NaN",
    "-.inf",
    "0x1p3",
    "1e400",
    "1e-400",
    "99999999999999999999",
    "9223372036854775807",
    "9223372036854775808",
    "1_000",
    '"5"',
    "'true'",
    "!!str 5",
    "0b11",
    "0o7",
    "1 2",
    "null",
    "~",
    "-0",
    "0.0e0",
    "abc",
]


def rcl_parameters(path: Path, node_name: str, namespace: str = "/") -> dict[str, Any]:
    """The parameters rcl gives a node started with ``--ros-args --params-file path``."""
    context = Context()
    rclpy.init(context=context, args=["test", "--ros-args", "--params-file", str(path)])
    try:
        node = rclpy.create_node(
            node_name,
            namespace=namespace,
            context=context,
            automatically_declare_parameters_from_overrides=True,
            start_parameter_services=False,
            enable_rosout=False,
        )
        try:
            names = node.list_parameters([], 0).names
            values = {name: node.get_parameter(name).value for name in names}
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    for builtin in ROS_OWN_PARAMETERS:
        values.pop(builtin, None)
    return {k: plain(v) for k, v in values.items()}


def typed(params: dict[str, Any]) -> dict[str, Any]:
    """Comparable form: (type, value) so that True != 1, NaN == NaN and -0.0 != 0.0."""

    def key(v: Any) -> Any:
        if isinstance(v, list):
            return tuple(key(x) for x in v)
        if isinstance(v, float):
            return ("float", "nan" if math.isnan(v) else v.hex())
        return (type(v).__name__, v)

    return {k: key(v) for k, v in params.items()}


def write(tmp_path: Path, text: str, name: str = "scenario.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# --- reading ----------------------------------------------------------------------------


def test_load_flattens_nested_names_and_qualifies_nodes(tmp_path: Path) -> None:
    params = load_params_file(write(tmp_path, SCENARIO))
    assert list(params) == ["/**", "/hydro_plant", "/hydro_controller"]
    assert params["/**"] == {
        "Te": 1.0e-4,
        "x3_ref": 0.05,
        "duration": 2.0,
        "model.B": 1.0e9,
        "model.S": 1.1309733552923255e-3,
    }
    assert params["/hydro_plant"]["disturbance.kind"] == "step"
    assert params["/hydro_plant"]["initial_state"] == [0.0, 0.0, 0.0]
    assert params["/hydro_controller"] == {"variant": "nested_smc", "nested_smc.W": 1.0}


def test_params_for_merges_wildcard_then_node(tmp_path: Path) -> None:
    params = load_params_file(write(tmp_path, SCENARIO))
    plant = params_for("hydro_plant", params)
    assert plant["Te"] == 2.0e-4  # the node's own value wins over /**
    assert plant["model.B"] == 1.0e9  # inherited from /**
    assert params_for("/hydro_plant", params) == plant
    observer = params_for("hydro_observer", params)
    assert observer == params["/**"]
    observer["model.B"] = 0.0
    assert params["/**"]["model.B"] == 1.0e9  # a merged copy, not a view


def test_params_for_is_what_rcl_gives_each_node(tmp_path: Path, ros_env: None) -> None:
    path = write(tmp_path, SCENARIO)
    params = load_params_file(path)
    for node in ("hydro_plant", "hydro_observer", "hydro_controller"):
        assert typed(params_for(node, params)) == typed(rcl_parameters(path, node))


def test_later_section_wins_as_in_rcl(tmp_path: Path, ros_env: None) -> None:
    # rcl applies matching sections in file order: a /** after the node's section overrides it.
    path = write(
        tmp_path,
        "hydro_plant:\n  ros__parameters:\n    a: 1\n    b: 1\n"
        "/**:\n  ros__parameters:\n    a: 2\n"
        "/hydro_plant:\n  ros__parameters:\n    b: 3\n",
    )
    mine = params_for("hydro_plant", load_params_file(path))
    assert mine == {"a": 2, "b": 3}
    assert typed(mine) == typed(rcl_parameters(path, "hydro_plant"))


def test_scalars_are_typed_as_rcl_types_them(tmp_path: Path, ros_env: None) -> None:
    body = "".join(f"    p{i}: {text}\n" for i, text in enumerate(TRICKY_SCALARS))
    path = write(tmp_path, f"hydro_plant:\n  ros__parameters:\n{body}")
    mine = params_for("hydro_plant", load_params_file(path))
    assert typed(mine) == typed(rcl_parameters(path, "hydro_plant"))
    assert mine["p13"] == 1e-4 and mine["p29"] == "1_000" and mine["p37"] == "~"


@pytest.mark.parametrize(
    ("pattern", "node", "namespace", "applies"),
    [
        ("/**", "hydro_plant", "/a/b", True),
        ("/**/hydro_plant", "hydro_plant", "/", True),
        ("/**/hydro_plant", "hydro_plant", "/a/b", True),
        ("/*", "hydro_plant", "/", True),
        ("/*", "hydro_plant", "/ns", False),
        ("/ns/*", "hydro_plant", "/ns", True),
        ("/*/hydro_plant", "hydro_plant", "/", False),
        ("ns/hydro_plant", "hydro_plant", "/ns", True),
        ("/ns/**", "hydro_plant", "/a/ns", False),
    ],
)
def test_wildcards_match_as_in_rcl(
    tmp_path: Path, ros_env: None, pattern: str, node: str, namespace: str, applies: bool
) -> None:
    path = write(tmp_path, f"'{pattern}':\n  ros__parameters:\n    a: 1\n")
    fqn = f"{namespace.rstrip('/')}/{node}"
    assert (params_for(fqn, load_params_file(path)) == {"a": 1}) is applies
    assert ("a" in rcl_parameters(path, node, namespace)) is applies


def test_namespaces_nest_above_nodes(tmp_path: Path, ros_env: None) -> None:
    path = write(tmp_path, "ns:\n  hydro_plant:\n    ros__parameters:\n      c: 1\n")
    assert load_params_file(path) == {"/ns/hydro_plant": {"c": 1}}
    assert rcl_parameters(path, "hydro_plant", "/ns") == {"c": 1}


@pytest.mark.parametrize(
    ("text", "where", "what"),
    [
        ("hydro_plant:\n  Te: 1.0\n", "/hydro_plant", "missing 'ros__parameters'"),
        ("hydro_plant: 3\n", "/hydro_plant", "expected a mapping"),
        ("- a\n- b\n", "", "expected a mapping"),
        ("hydro_plant:\n  other: 1\n  ros__parameters: {a: 1}\n", "/hydro_plant", "beside"),
        ("hydro_plant:\n  ros__parameters:\n", "/hydro_plant", "expected a mapping"),
        ("hydro_plant:\n  ros__parameters:\n    x: [1, 2.0]\n", "x", "mixes float and int"),
        ("hydro_plant:\n  ros__parameters:\n    x: []\n", "x", "empty array"),
        ("hydro_plant:\n  ros__parameters:\n    x: [[1]]\n", "x[0]", "nested structure"),
        ("hydro_plant:\n  ros__parameters:\n    x: 1\n    x: 2\n", "x", "key given twice"),
        ("hydro_plant:\n  ros__parameters:\n    m: {B: 1}\n    m.B: 2\n", "m.B", "given twice"),
        ("hydro_plant:\n  ros__parameters:\n    x: !!float 1\n", "x", "tag"),
        ("hydro_*:\n  ros__parameters: {a: 1}\n", "/hydro_*", "node name tokens"),
        ("hydro_plant:\n  ros__parameters: {a: 1\n", "", "not valid YAML"),
        ("", "top level", "empty"),
    ],
)
def test_malformed_files_raise_scenario_error_naming_file_and_key(
    tmp_path: Path, text: str, where: str, what: str
) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_params_file(path)
    message = str(info.value)
    assert message.startswith(str(path)) and where in message and what in message
    assert isinstance(info.value, ValueError) and "\n" not in message


def test_missing_file_raises_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read"):
        load_params_file(tmp_path / "absent.yaml")


# --- writing ----------------------------------------------------------------------------


def test_dump_then_load_round_trips_types_and_bits(tmp_path: Path, ros_env: None) -> None:
    rng = np.random.default_rng(3)
    doubles = [float(v) for v in rng.standard_normal(5) * 10.0 ** rng.integers(-300, 300, 5)]
    per_node: dict[str, dict[str, Any]] = {
        "/**": {"Te": 1e-4, "model.B": 1.3e9, "model.S": doubles[0], "duration": 2.0},
        "hydro_plant": {
            "initial_state": doubles[1:4],
            "timing": "lockstep",
            "disturbance.kind": "step",
            "disturbance.times": [0.0, 1.0],
            "publish_truth": True,
            "substeps": 4,
            "tricky": ["y", "1e-4", "010", "~", "", "true", "1_000", ".nan"],
            "negative_zero": -0.0,
            "not_a_number": math.nan,
            "infinite": -math.inf,
        },
    }
    path = tmp_path / "out.yaml"
    dump_params_file(per_node, path)
    loaded = load_params_file(path)
    assert typed(loaded["/**"]) == typed(per_node["/**"])
    assert typed(loaded["/hydro_plant"]) == typed(per_node["hydro_plant"])
    expected = {**per_node["/**"], **per_node["hydro_plant"]}
    assert typed(rcl_parameters(path, "hydro_plant")) == typed(expected)
    assert "model:\n" in path.read_text()  # dotted names are written nested


@pytest.mark.parametrize(
    ("params", "what"),
    [
        ({"a": None}, "not a bool, int64, float or string"),
        ({"a": []}, "non-empty and of one type"),
        ({"a": [1, 2.0]}, "non-empty and of one type"),
        ({"a": 2**63}, "not a bool, int64"),
        ({"a": 1.0, "a.b": 2.0}, "below 'a'"),
        ({"a.b": 1.0, "a": 2.0}, "both a value and a group"),
    ],
)
def test_dump_refuses_what_rcl_could_not_read_back(
    tmp_path: Path, params: dict[str, Any], what: str
) -> None:
    with pytest.raises(ScenarioError, match=what):
        dump_params_file({"hydro_plant": params}, tmp_path / "out.yaml")


def test_dump_accepts_numpy_values(tmp_path: Path) -> None:
    path = tmp_path / "out.yaml"
    dump_params_file(
        {"n": {"a": np.float64(0.1), "b": np.int64(3), "c": np.array([1.0, 2.0])}}, path
    )
    assert load_params_file(path) == {"/n": {"a": 0.1, "b": 3, "c": [1.0, 2.0]}}
