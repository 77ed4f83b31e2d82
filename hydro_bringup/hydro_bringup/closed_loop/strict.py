"""Strict parameters: a scenario is checked as a whole before any node starts.

Every section must reach a node of the rig, every key and ``-p`` name be a parameter one of
them declares (the error names the closest known one), every value pass its node's checks;
one line, exit 2 (docs/interfaces.md, "Parameters").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np

from hydro_bringup.closed_loop.plugins import LawPlugin, scenario_law, with_values
from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT, Scenario
from hydro_msgs_py.convert import INT32_MAX, NS_PER_S
from hydro_msgs_py.scenario import ScenarioError, Value, load_params_file, matches
from hydro_node_common import ROS_OWN_PARAMETERS, TYPE_WORDS, Spec, unknown_parameter
from hydro_node_common.overrides import rig_specs as node_specs
from hydro_node_common.overrides import scoped_name
from hydro_plant.limits import MeasurementRanges
from hydro_plant.params import ParameterError
from hydro_plant.watchdog import safety_from_params

ROS_OWN: Final = frozenset(ROS_OWN_PARAMETERS)

_PYTHON_TYPES: Final = {"BOOL": bool, "INTEGER": int, "DOUBLE": float, "STRING": str}


def rig_specs(standby: Iterable[str] = (), law: LawPlugin | None = None
              ) -> dict[str, dict[str, Spec]]:
    """Fully qualified node name -> its declared parameters, for the rig's nodes (and the
    standby controllers, which declare the controller's; a law plugin's node its
    PARAMETERS, doubles).

    Args:
        standby: The names of the standby controllers.
        law: The composed rig's law plugin, None for none.

    Returns:
        Fully qualified node name -> parameter name -> its Spec.
    """
    nodes = {f"/{n}": {s.name: s for s in specs} for n, specs in node_specs().items()}
    nodes.update({f"/{name.strip('/')}": nodes[f"/{CONTROLLER}"] for name in standby})
    if law is not None:
        nodes[f"/{law.node}"] = {name: Spec(name, default, f"{law.name}'s parameter")
                                 for name, default in law.defaults.items()}
    return nodes


def _did_you_mean(name: str, known: Collection[str]) -> str:
    """'; did you mean X?' for the closest of ``known`` to ``name`` (difflib), else ''."""
    return unknown_parameter("", name, known).removeprefix(f"{name}: unknown parameter")


def check_names(path: object, file_params: Mapping[str, Mapping[str, Value]],
                nodes: Mapping[str, Collection[str]], overrides: Iterable[str] = ()) -> None:
    """Refuse a section of ``file_params`` (:func:`hydro_msgs_py.scenario.load_params_file`)
    that applies to none of ``nodes`` (fully qualified name -> declared names), a key that no
    node it applies to declares, and an ``overrides`` name (``-p``) that no node declares.

    Args:
        path: The scenario file, for the message.
        file_params: Section pattern -> its ros__parameters, as the file gives them.
        nodes: Fully qualified node name -> its declared parameter names.
        overrides: The names given with ``-p``.

    Raises:
        ScenarioError: A section, key or override name that no node takes (one line, with
            the nearest name where there is one).
    """
    for pattern, params in file_params.items():
        applies = [fqn for fqn in nodes if matches(pattern, fqn)]
        if not applies:
            hint = _did_you_mean(pattern.strip("/"), [n.strip("/") for n in nodes])
            raise ScenarioError(f"{path}: {pattern}: no node of the rig has this name{hint} "
                                f"(the rig's nodes: {', '.join(n.strip('/') for n in nodes)})")
        known = ROS_OWN.union(*(nodes[fqn] for fqn in applies))
        for key in params:
            if key not in known:
                raise ScenarioError(unknown_parameter(f"{path}: {pattern} ", key, known))
    everything = ROS_OWN.union(*nodes.values())
    for name in overrides:
        if name not in everything:
            raise ScenarioError(unknown_parameter("-p ", name, everything))


def check_value(spec: Spec, value: Any) -> None:
    """The checks a node makes when it declares ``spec`` with ``value`` (type, finite, range,
    choices); ParameterError (one line) where it would refuse it. Types are rclpy's: 1.0 is a
    double, 1 an integer; every double of the rig must be finite, so that the direct engine
    never builds from a value a node would refuse.

    Args:
        spec: The parameter's declaration.
        value: The value given (a list for an array type).

    Raises:
        ParameterError: The type, finiteness, range or choice does not fit.
    """
    kind = spec.type.name
    scalar = kind.removesuffix("_ARRAY")
    items = value if isinstance(value, list) else [value]
    expected = _PYTHON_TYPES.get(scalar)
    # type(), not isinstance: a bool is an int in Python, not in rcl
    if expected is None or isinstance(value, list) != kind.endswith("_ARRAY") \
            or any(type(v) is not expected for v in items):
        raise ParameterError(spec.name, value, TYPE_WORDS.get(spec.type, kind.lower()))
    if scalar == "DOUBLE" and not all(math.isfinite(v) for v in items):
        raise ParameterError(spec.name, value, spec.allowed or "a finite number")
    low = -math.inf if spec.low is None else spec.low
    high = math.inf if spec.high is None else spec.high
    if scalar in ("DOUBLE", "INTEGER") and not all(low <= v <= high for v in items):
        raise ParameterError(spec.name, value, spec.allowed or f"in [{low}, {high}]")
    if spec.choices and value not in spec.choices:
        raise ParameterError(spec.name, value, f"one of {list(spec.choices)}")


def check_values(file_params: Mapping[str, Mapping[str, Value]],
                 nodes: Mapping[str, Mapping[str, Spec]],
                 overrides: Mapping[str, Any] | None = None) -> None:
    """Each value of ``file_params`` and ``overrides`` (``-p``, ScenarioError) checked as every
    node it reaches would check it at declaration (:func:`check_value`).

    Args:
        file_params: Section pattern -> its ros__parameters, as the file gives them.
        nodes: Fully qualified node name -> parameter name -> its Spec.
        overrides: The ``-p`` name -> value pairs, None for none.

    Raises:
        ParameterError: A file value a node would refuse.
        ScenarioError: An override a node would refuse.
    """
    for pattern, params in file_params.items():
        for fqn, specs in nodes.items():
            if matches(pattern, fqn):
                for key, value in params.items():
                    if key in specs:
                        check_value(specs[key], value)
    for name, value in (overrides or {}).items():
        for specs in nodes.values():
            if name in specs:
                try:
                    check_value(specs[name], value)
                except ParameterError as exc:
                    raise ScenarioError(f"-p {exc}") from None


def check_sections(path: object, file_params: Mapping[str, Mapping[str, Value]],
                   needed: Sequence[str]) -> None:
    """Refuse a file without its own section for each node in ``needed`` (the rig's nodes):
    a run that would start a node on defaults alone is not the scenario the file describes.

    Args:
        path: The scenario file, for the message.
        file_params: Section pattern -> its ros__parameters, as the file gives them.
        needed: The node names that must have a section.

    Raises:
        ScenarioError: A node of ``needed`` has no section of its own.
    """
    own = {k.strip("/") for k in file_params}
    missing = [n for n in needed if n not in own]
    if missing:
        raise ScenarioError(f"{path}: no section for {', '.join(missing)}: the rig needs "
                            f"its parameters (a '{missing[0]}:' section with ros__parameters)")


def check_file(path: object, file_params: Mapping[str, Mapping[str, Value]],
               overrides: Mapping[str, Any] | None = None, standby: Sequence[str] = (),
               law: LawPlugin | None = None) -> None:
    """Everything :mod:`strict` checks before the cores are built: names, sections, values
    (a law plugin's section as the node it names would take it).

    Args:
        path: The scenario file, for the message.
        file_params: Section pattern -> its ros__parameters, as the file gives them.
        overrides: The ``-p`` name -> value pairs, None for none.
        standby: The names of the standby controllers.
        law: The composed rig's law plugin, None for none.

    Raises:
        ScenarioError: An unknown name, a missing section or a refused override.
        ParameterError: A file value a node would refuse.
    """
    nodes = rig_specs(standby, law)
    check_names(path, file_params, nodes, overrides or {})
    check_sections(path, file_params, (PLANT, OBSERVER, CONTROLLER))
    check_values(file_params, nodes, overrides)


def _state(name: str, state: Any, ranges: MeasurementRanges) -> None:
    x = np.asarray(state, dtype=np.float64).reshape(-1, 3)
    for x1, _, x3 in x.tolist():
        why = ranges.position_error(x3) or ranges.pressure_error(x1)
        if why is not None:
            raise ParameterError(name, np.asarray(state).tolist(), f"a state within the "
                                 f"cylinder and the supply (here the {why})")


def check_scenario(scenario: Scenario) -> None:
    """What is refused of a scenario whose every parameter is valid: fewer than one sample, a
    period below the stamps' 1 ns, stamps past int32 seconds, an initial state out of the
    stroke V_t/(2 S), a pressure difference beyond P_s (hydro_plant.limits); an x3_ref out of
    the stroke the law refuses itself (hydro_controller.laws.make_controller, live too).

    Args:
        scenario: The scenario built from valid parameters.

    Raises:
        ParameterError: One of the refusals above (one line).
    """
    te, duration = scenario.te, scenario.duration
    if round(te * NS_PER_S) < 1:
        raise ParameterError("Te", te, "a sample period >= 1e-09 s (stamps count nanoseconds)")
    if scenario.samples < 1:
        raise ParameterError("duration", duration, f"at least one sample of Te = {te:g} s: "
                             f"duration >= Te / 2 (or a smaller Te)")
    if duration > INT32_MAX:
        raise ParameterError("duration", duration,
                             f"<= {INT32_MAX} s (the stamps' int32 seconds)")
    safety_from_params(scenario.params[PLANT])  # the fail-safe current within the rating
    ranges = MeasurementRanges.of(scenario.plant.servo)  # x3_ref: make_controller's own check
    _state(f"{PLANT}.initial_state", scenario.x0, ranges)
    _state(f"{OBSERVER}.initial_state", scenario.z0, ranges)


def split_scoped(params: Mapping[str, Any], standby: Sequence[str] = ()) -> tuple[
        dict[str, Any], dict[str, dict[str, Any]]]:
    """The plain ``-p`` values, and rcl's node-scoped ``-p node:name:=value`` ones per node
    name (each checked: a node of the rig, a parameter it declares, a value it would take;
    ScenarioError, one line).

    Args:
        params: The ``-p`` name -> value pairs, names plain or 'node:name'.
        standby: The names of the standby controllers.

    Returns:
        The plain pairs, and node name (without the leading '/') -> its scoped pairs.

    Raises:
        ScenarioError: A scoped value for no node of the rig, for a parameter its node does
            not declare, or one it would refuse.
    """
    plain: dict[str, Any] = {}
    scoped: dict[str, dict[str, Any]] = {}
    nodes = rig_specs(standby)
    for given, value in params.items():
        node, name = scoped_name(given)
        if not node:
            plain[given] = value
            continue
        reached = [fqn for fqn in nodes if matches(node, fqn)]
        if not reached:
            raise ScenarioError(f"-p {given}: no node of the rig is named {node} (the rig's "
                                f"nodes: {', '.join(n.strip('/') for n in nodes)})")
        for fqn in reached:
            if name not in nodes[fqn] and name not in ROS_OWN:
                raise ScenarioError(unknown_parameter(f"-p {node}:", name, nodes[fqn]))
            if name in nodes[fqn]:
                try:
                    check_value(nodes[fqn][name], value)
                except ParameterError as exc:
                    raise ScenarioError(f"-p {node}:{exc}") from None
            scoped.setdefault(fqn.strip("/"), {})[name] = value
    return plain, scoped


def checked_scenario(path: object, per_node: dict[str, dict[str, Value]],
                     params: Mapping[str, Any] | None = None, duration: float | None = None,
                     standby: Sequence[str] = ()) -> Scenario:
    """The Scenario of a loaded parameter file with ``-p`` values on top, checked as a whole.

    :func:`check_file` checks it before the cores are built and :func:`check_scenario` after;
    a law plugin the file selects (``composed.law``) goes into the Scenario with its values.

    Args:
        path: the file's name, for the error lines.
        per_node: the loaded file (:func:`hydro_msgs_py.scenario.load_params_file`); ``params``
            go into each rig node's own section of it, changed in place, so that they win over
            the file as a ``-p`` of the runner's does.
        params: the ``-p`` values by name, plain or node-scoped (``node:name``).
        duration: the run's length [s]; None: the file's.
        standby: the names of standby controller nodes the file may hold sections for.

    Returns:
        The checked scenario.

    Raises:
        ScenarioError: an unknown section, key or ``-p`` name (with the closest known one), a
            missing node section, or a ``-p`` value a node would refuse (one line).
        ParameterError: a file's value a node or a core refuses, or a run refused as a whole.
        PluginError: the selected law plugin is not installed or refuses its parameters.
    """
    params, scoped = split_scoped(params or {}, standby)
    law = scenario_law(per_node, params, (PLANT, OBSERVER, CONTROLLER, *standby))
    check_file(path, per_node, params, standby, law)
    for name in (PLANT, OBSERVER, CONTROLLER, *scoped):
        key = next((k for k in per_node if k.strip("/") == name), f"/{name}")
        per_node[key] = {**per_node.get(key, {}), **params, **scoped.get(name, {})}
    scenario = Scenario.from_params(per_node, duration)
    if law is not None:
        own = {k: v for k, v in params.items() if k in law.defaults}
        scenario = dataclasses.replace(scenario, law=with_values(law, per_node, own))
        assert scenario.law is not None
        scenario.law.make(scenario.te)  # its own checks of its parameters, before any start
    check_scenario(scenario)
    return scenario


def load_scenario(path: str | Path, duration: float | None = None) -> Scenario:
    """A parameter file as a Scenario, checked as ``hydro run`` checks it (no ``-p``).

    Args:
        path: the parameter file.
        duration: the run's length [s]; None: the file's.

    Returns:
        The checked scenario.

    Raises:
        ScenarioError, ParameterError, PluginError: as for :func:`checked_scenario`, and a
            ScenarioError for a file that cannot be read or parsed.
    """
    return checked_scenario(path, load_params_file(path), duration=duration)
