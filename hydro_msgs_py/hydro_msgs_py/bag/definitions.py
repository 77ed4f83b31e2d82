"""Message definitions and type hashes of a type, from the installed interface packages.

The definition is the full .msg text with its dependencies as rosbag2_storage_mcap's
message_definition_cache stores it: each dependency, depth first in sorted order, after a line
of 80 '=' and ``MSG: pkg/Type``.
"""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path
from typing import Final

from hydro_msgs_py.bag.layout import BagError

_DELIMITER: Final = "=" * 80 + "\n"
_TYPE_NAME = re.compile(r"([a-zA-Z][a-zA-Z0-9_]*)/((?:msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)")
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES: Final = frozenset(
    {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16"}
    | {"int32", "uint32", "int64", "uint64", "string", "wstring"}
)

def _share_directory(package: str) -> Path:
    """Return share/<package> of the first prefix whose ament index lists the package."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in [*prefixes, sys.prefix]:
        if Path(prefix, "share/ament_index/resource_index/packages", package).is_file():
            return Path(prefix, "share", package)
    raise BagError(
        f"package {package!r} is not in the ament index (AMENT_PREFIX_PATH, {sys.prefix})"
    )


def _interface_file(type_name: str, suffix: str) -> Path:
    match = _TYPE_NAME.fullmatch(type_name)
    if match is None:
        raise BagError(f"{type_name!r} is not a message type name like pkg/msg/Type")
    package, namespace, name = match.groups()
    return _share_directory(package) / (namespace or "msg/").rstrip("/") / f"{name}{suffix}"


def _dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text, package-qualified, in sorted order."""
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        type_name = match.group(1)
        if type_name not in _PRIMITIVES:
            found.add(type_name if "/" in type_name else f"{package}/{type_name}")
    return sorted(found)


def message_definition(type_name: str) -> str:
    """Return the full ros2msg definition of ``type_name`` the way rosbag2 stores it in MCAP.

    Args:
        type_name: A message type name, ``pkg/msg/Type`` or ``pkg/Type``.

    Returns:
        The .msg text followed by each dependency's, each after the 80 '=' delimiter line.

    Raises:
        BagError: a name that is not a type name, a package not in the ament index, or a .msg
            file (of the type or a dependency) that cannot be read.
    """
    seen: set[str] = set()

    def text_with_dependencies(name: str) -> str:
        path = _interface_file(name, ".msg")
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise BagError(f"no message definition for {name!r}: {path}: {exc.strerror}") from None
        for dependency in _dependencies(text, name.split("/")[0]):
            if dependency not in seen:
                seen.add(dependency)
                text += f"\n{_DELIMITER}MSG: {dependency}\n{text_with_dependencies(dependency)}"
        return text

    return text_with_dependencies(type_name)


def type_description_hash(type_name: str) -> str:
    """Return the RIHS01 type hash of ``type_name`` from its installed .json description.

    Args:
        type_name: A message type name, ``pkg/msg/Type`` or ``pkg/Type``.

    Returns:
        The ``RIHS01_...`` hash string, or "" when the .json description is missing, unreadable
        or lists no hash for the type.

    Raises:
        BagError: a name that is not a type name, or a package not in the ament index.
    """
    package, _, name = type_name.partition("/")
    qualified = f"{package}/msg/{name.split('/')[-1]}"
    try:
        description = json.loads(_interface_file(type_name, ".json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ""
    return next(
        (
            h["hash_string"]
            for h in description.get("type_hashes", [])
            if h["type_name"] == qualified
        ),
        "",
    )

