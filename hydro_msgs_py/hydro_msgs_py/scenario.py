"""Read and write ROS 2 parameter files (scenarios) the way rcl reads them.

The direct engine must see exactly the values the nodes see, so :func:`load_params_file` follows
rcl_yaml_param_parser rather than YAML 1.1 (tests/msgs/test_scenario.py checks it against rclpy;
docs/interfaces.md, "Parameters").
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Final

import numpy as np
import yaml

PARAMS_KEY: Final = "ros__parameters"
WILDCARD: Final = "/**"
"""The section every node receives."""

Scalar = bool | int | float | str
Value = Scalar | list[bool] | list[int] | list[float] | list[str]

_STR_TAG: Final = "tag:yaml.org,2002:str"
_PLAIN_TAG: Final = "tag:hydro-rig,plain"
_QUOTED_TAG: Final = "tag:hydro-rig,quoted"
_TRUE: Final = frozenset({"Y", "y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"})
_FALSE: Final = frozenset(
    {"N", "n", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF"}
)
_NAN: Final = frozenset({".nan", ".NaN", ".NAN"})
_INF: Final = frozenset({".inf", ".Inf", ".INF"})
_NEG_INF: Final = frozenset({"-.inf", "-.Inf", "-.INF"})
_STRTOL = re.compile(r"[+-]?(?:0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")
_STRTOD_DEC = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_STRTOD_HEX = re.compile(
    r"[+-]?0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][+-]?[0-9]+)?"
)
_STRTOD_WORD = re.compile(r"[+-]?(?:inf|infinity|nan(?:\([0-9A-Za-z_]*\))?)", re.IGNORECASE)
_NODE_TOKEN = re.compile(r"\*\*|\*|[A-Za-z0-9_]+")
_INT64 = range(-(2**63), 2**63)


class ScenarioError(ValueError):
    """A parameter file cannot be read or written; the message names the file and the key."""


class _Loader(
    yaml.reader.Reader,
    yaml.scanner.Scanner,
    yaml.parser.Parser,
    yaml.composer.Composer,
    yaml.resolver.BaseResolver,
):
    """Composes a YAML node graph, marking each untagged scalar as plain or quoted."""

    def __init__(self, stream: str) -> None:
        yaml.reader.Reader.__init__(self, stream)
        yaml.scanner.Scanner.__init__(self)
        yaml.parser.Parser.__init__(self)
        yaml.composer.Composer.__init__(self)
        yaml.resolver.BaseResolver.__init__(self)

    def resolve(self, kind: type, value: Any, implicit: Any) -> str:
        if kind is yaml.ScalarNode:
            return _PLAIN_TAG if implicit[0] else _QUOTED_TAG
        return str(super().resolve(kind, value, implicit))


def _strtod(text: str) -> float | None:
    """Return the value C strtod gives for all of ``text``, or None where it would not."""
    if _STRTOD_DEC.fullmatch(text):
        value = float(text)
    elif _STRTOD_HEX.fullmatch(text):
        value = float.fromhex(text)
    elif _STRTOD_WORD.fullmatch(text):
        return float(text.split("(")[0])
    else:
        return None
    mantissa = re.split(r"[eEpP]", text.lower().removeprefix("-").removeprefix("+"))[0]
    nonzero = any(c not in "0.x" for c in mantissa)
    if math.isinf(value) or (nonzero and abs(value) < sys.float_info.min):
        return None  # strtod sets ERANGE on overflow and underflow; rcl then keeps a string
    return value


def _strtol(text: str) -> int | None:
    """Return the value C strtol (base 0) gives for all of ``text``, or None where it would not."""
    if not _STRTOL.fullmatch(text):
        return None
    digits = text.lstrip("+-")
    if digits[:2] in ("0x", "0X"):
        value = int(digits, 16)
    elif digits.startswith("0"):
        value = int(digits, 8)
    else:
        value = int(digits)
    value = -value if text.startswith("-") else value
    return value if value in _INT64 else None  # ERANGE: rcl then tries strtod


def _plain_scalar(text: str) -> Scalar:
    """Type a plain (unquoted) scalar as rcl does: bool, int, float, else string."""
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    integer = _strtol(text)
    if integer is not None:
        return integer
    if text in _NAN:
        return math.nan
    if text in _INF:
        return math.inf
    if text in _NEG_INF:
        return -math.inf
    real = _strtod(text)
    return text if real is None else real


def _qualified(name: str) -> str:
    """Return a node name or pattern in the fully qualified form rcl matches: '/ns/name'."""
    return "/" + name.strip("/")


def matches(pattern: str, fqn: str) -> bool:
    """Whether rcl applies a parameter file's section to a node.

    Args:
        pattern: the section's node name; ``*`` matches one name token, ``**`` any number.
        fqn: the node's name ('/ns/name'; a leading '/' is optional).

    Returns:
        True when the section applies.
    """
    fqn = _qualified(fqn)
    regex = "".join(
        "(?:/[A-Za-z0-9_]+)*" if t == "**" else "/[A-Za-z0-9_]+" if t == "*" else "/" + re.escape(t)
        for t in pattern.strip("/").split("/")
    )
    return re.fullmatch(regex, fqn) is not None


class _File:
    """Reads one parameter file; every error message starts with its path and the key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def error(self, where: str, what: str, node: yaml.Node | None = None) -> ScenarioError:
        line = f" (line {node.start_mark.line + 1})" if node is not None else ""
        return ScenarioError(f"{self.path}: {where}{line}: {what}")

    def scalar(self, where: str, node: yaml.Node) -> Scalar:
        if not isinstance(node, yaml.ScalarNode):
            raise self.error(where, "expected a value, got a nested structure", node)
        if node.tag in (_STR_TAG, _QUOTED_TAG):
            return str(node.value)
        if node.tag != _PLAIN_TAG:
            raise self.error(where, f"YAML tag {node.tag} is not supported (only !!str)", node)
        return _plain_scalar(str(node.value))

    def value(self, where: str, node: yaml.Node) -> Value:
        if not isinstance(node, yaml.SequenceNode):
            return self.scalar(where, node)
        items = [self.scalar(f"{where}[{i}]", item) for i, item in enumerate(node.value)]
        if not items:
            raise self.error(where, "an empty array has no type that a node can declare", node)
        kinds = sorted({type(item).__name__ for item in items})
        if len(kinds) > 1:
            raise self.error(
                where, f"array mixes {' and '.join(kinds)}; rcl needs one type (0.0, not 0)", node
            )
        return items  # type: ignore[return-value]

    def mapping(self, where: str, node: yaml.Node) -> dict[str, yaml.Node]:
        if not isinstance(node, yaml.MappingNode):
            raise self.error(where, "expected a mapping", node)
        entries: dict[str, yaml.Node] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise self.error(where, "a key must be a name", key_node)
            key = str(key_node.value)
            if key in entries:
                raise self.error(f"{where}{key}", "key given twice", key_node)
            entries[key] = value_node
        return entries

    def flatten(self, where: str, prefix: str, node: yaml.Node, out: dict[str, Value]) -> None:
        """Add the parameters under ``node`` to ``out``, nested names joined with '.'."""
        for key, child in self.mapping(where + prefix, node).items():
            name = prefix + key
            if isinstance(child, yaml.MappingNode):
                self.flatten(where, name + ".", child, out)
            elif name in out:
                raise self.error(where + name, "parameter given twice (nested and dotted)", child)
            else:
                out[name] = self.value(where + name, child)

    def sections(self, namespace: str, node: yaml.Node, out: dict[str, dict[str, Value]]) -> None:
        """Add each node section under ``node`` to ``out`` as fully qualified name -> params."""
        for key, child in self.mapping(namespace + " " if namespace else "", node).items():
            name = _qualified(f"{namespace}/{key.strip('/')}")
            if not all(_NODE_TOKEN.fullmatch(t) for t in name.strip("/").split("/")):
                raise self.error(
                    name, "node name tokens are letters, digits, '_', '*' or '**'", child
                )
            entries = self.mapping(name + " ", child)
            if PARAMS_KEY not in entries:
                if not entries or not all(
                    isinstance(v, yaml.MappingNode) for v in entries.values()
                ):
                    raise self.error(name, f"missing {PARAMS_KEY!r}", child)
                self.sections(name, child, out)
                continue
            if len(entries) > 1:
                others = ", ".join(repr(k) for k in entries if k != PARAMS_KEY)
                raise self.error(name, f"{others} beside {PARAMS_KEY!r}", child)
            params: dict[str, Value] = {}
            self.flatten(f"{name} {PARAMS_KEY}.", "", entries[PARAMS_KEY], params)
            out.setdefault(name, {}).update(params)


def load_params_file(path: str | Path) -> dict[str, dict[str, Value]]:
    """Read a ROS 2 parameter file as rcl reads it.

    - A plain scalar is a bool (y, Y, yes, true, on, ... and n, N, no, false, off, ...), else an
      int (C strtol, base 0: 010 is 8, 0x10 is 16), else a float (C strtod: 1e-4, 5., .5, inf,
      nan, .inf, -.inf, .nan), else a string (``~``, ``null`` and ``1_000`` are strings). A
      quoted scalar or one tagged ``!!str`` is a string.
    - A sequence is an array of one type; an empty or mixed array is an error (rcl rejects mixed
      arrays, and an empty one has no type a node can declare).
    - Nested mappings under ``ros__parameters`` flatten to dotted names (``model.B``); mappings
      above it are namespaces: ``ns: {hydro_plant: {ros__parameters: ...}}`` is /ns/hydro_plant.
    - Node names are kept fully qualified (a leading '/' is optional in the file) and may use
      rcl's wildcards (:func:`matches`).
    - Unlike rcl, a key repeated in one mapping is an error rather than silently replaced.

    Args:
        path: the file.

    Returns:
        Fully qualified node name (or pattern) -> flat parameters, sections in file order, which
        decides precedence (:func:`params_for`).

    Raises:
        ScenarioError: a file that cannot be read, or that rcl would reject or a node could not
            declare; the line names the file, the key and the line.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start}: "
                            f"{exc.object[exc.start:exc.start + 1]!r})") from None
    try:
        loader = _Loader(text)  # the reader refuses control characters at once
        try:
            root = loader.get_single_node()
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from None
    file = _File(path)
    if root is None:
        raise file.error("top level", "the file is empty")
    out: dict[str, dict[str, Value]] = {}
    file.sections("", root, out)
    return out


def params_for(node_name: str, file_params: Mapping[str, Mapping[str, Value]]) -> dict[str, Value]:
    """The parameters a node receives from a parameter file.

    Every section whose name matches the node applies, in file order, a later section's value
    replacing an earlier one's, as rcl and rclpy apply them: with ``/**`` first, the node's own
    section wins.

    Args:
        node_name: '/ns/name' or 'name'.
        file_params: as :func:`load_params_file` returns it.

    Returns:
        The node's flat parameters.
    """
    fqn = _qualified(node_name)
    merged: dict[str, Value] = {}
    for pattern, params in file_params.items():
        if matches(pattern, fqn):
            merged.update({k: v.copy() if isinstance(v, list) else v for k, v in params.items()})
    return merged


def under_namespace(
    file_params: Mapping[str, Mapping[str, Value]], namespace: str
) -> dict[str, dict[str, Value]]:
    """The sections of a parameter file for its nodes started under a namespace.

    Each section moves under the namespace ('/hydro_plant' -> '/rig1/hydro_plant', '/*' ->
    '/rig1/*') but one that starts with '/**', which matches there as it is; the same parameters
    then reach the same nodes.

    Args:
        file_params: as :func:`load_params_file` returns it.
        namespace: '/rig1'.

    Returns:
        The moved sections, in the same order.
    """
    def moved(pattern: str) -> str:
        name = _qualified(pattern)
        return name if name == "/**" or name.startswith("/**/") else namespace + name

    return {moved(k): dict(v) for k, v in file_params.items()}


def _checked(where: str, value: Any) -> Value:
    """Return ``value`` as a parameter value rcl reads back with the same type, or raise."""
    is_array = isinstance(value, (list, tuple, np.ndarray))
    items = list(value) if is_array else [value]
    out: list[Scalar] = []
    for item in items:
        if isinstance(item, (bool, np.bool_)):
            out.append(bool(item))
        elif isinstance(item, (int, np.integer)) and int(item) in _INT64:
            out.append(int(item))
        elif isinstance(item, (float, np.floating)):
            out.append(float(item))
        elif isinstance(item, str):
            out.append(item)
        else:
            raise ScenarioError(f"{where}: {item!r} is not a bool, int64, float or string")
    if not is_array:
        return out[0]
    if not out or len({type(v) for v in out}) > 1:
        raise ScenarioError(f"{where}: an array must be non-empty and of one type")
    return out  # type: ignore[return-value]


def _nested(where: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """Return flat dotted parameters as the nested mappings a parameter file holds."""
    root: dict[str, Any] = {}
    for name, value in params.items():
        *parents, leaf = name.split(".")
        level = root
        for i, part in enumerate(parents):
            level = level.setdefault(part, {})
            if not isinstance(level, dict):
                raise ScenarioError(
                    f"{where}: {name!r} is below {'.'.join(parents[: i + 1])!r}, a value"
                )
        if leaf in level:
            raise ScenarioError(f"{where}: {name!r} is both a value and a group of parameters")
        level[leaf] = _checked(f"{where}: {name}", value)
    return root


class _Dumper(yaml.SafeDumper):
    """Block mappings, flow arrays, and quotes on every string rcl would not read as one."""

    def represent_str(self, data: str) -> yaml.ScalarNode:
        if data == "" or not isinstance(_plain_scalar(data), str):
            return self.represent_scalar(_STR_TAG, data, style="'")
        return super().represent_str(data)

    def represent_list(self, data: Iterable[Any]) -> yaml.SequenceNode:
        return self.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True)


_Dumper.add_representer(str, _Dumper.represent_str)
_Dumper.add_representer(list, _Dumper.represent_list)


def dump_params_file(per_node: Mapping[str, Mapping[str, Any]], path: str | Path) -> None:
    """Write flat parameters per node as a ROS 2 parameter file, in the given order.

    Dotted names become nested mappings; :func:`load_params_file` (and rcl) read the file back to
    the same names, types and values, floats bit for bit.

    Args:
        per_node: node name -> flat parameters.
        path: the file to write.

    Raises:
        ScenarioError: a value rcl could not read back as written (None, an empty or mixed array,
            an int beyond int64).
    """
    path = Path(path)
    document = {
        node: {PARAMS_KEY: _nested(f"{path}: {node}", params)} for node, params in per_node.items()
    }
    text = yaml.dump(
        document, Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=1_000_000
    )
    path.write_text(text, encoding="utf-8")
