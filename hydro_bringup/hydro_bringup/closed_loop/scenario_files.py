"""Scenario files by name: `hydro run fig7` finds share/hydro_bringup/config/fig7.yaml
(:func:`config_directory` says where it looks); docs/design.md, "What is where".
"""

from __future__ import annotations

import sys
from pathlib import Path

PACKAGE = "hydro_bringup"


class ScenarioNotFound(ValueError):
    """Neither a file nor the name of an installed scenario."""


def config_directory() -> Path | None:
    """share/hydro_bringup/config of the installed package, or None when it is not installed.

    hydro_bringup installs the repository's config/*.yaml there (setup.py's data_files; colcon
    copies them, scripts/setup.sh links them into the venv). It is looked up through the ament
    index (AMENT_PREFIX_PATH, where it is set), then in this interpreter's own prefix (a plain
    venv that nobody sourced anything in).
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    candidates = []
    try:
        candidates.append(Path(get_package_share_directory(PACKAGE)))
    except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH not set (no env.sh)
        pass
    candidates.append(Path(sys.prefix, "share", PACKAGE))
    for share in candidates:
        if (share / "config").is_dir():
            return share / "config"
    return None


def installed_scenarios() -> list[str]:
    """Names of the installed scenarios (fig2, fig3, ...), sorted; empty when none are."""
    config = config_directory()
    return sorted(p.stem for p in config.glob("*.yaml")) if config is not None else []


def resolve_scenario(given: Path) -> Path:
    """The scenario file that ``given`` names.

    Args:
        given: a path; or a bare name ('fig7' or 'fig7.yaml') that is no file here, which is
            then share/hydro_bringup/config/<name>.yaml.

    Returns:
        ``given`` itself when it is a file or not a bare name; else the installed scenario.

    Raises:
        ScenarioNotFound: a bare name found nowhere (the line lists the installed scenarios).
    """
    bare = given.parent == Path(".") and given.suffix in ("", ".yaml")
    if given.is_file() or not bare:
        return given
    config = config_directory()
    if config is not None and (config / f"{given.stem}.yaml").is_file():
        return config / f"{given.stem}.yaml"
    names = ", ".join(installed_scenarios()) or "none installed"
    raise ScenarioNotFound(f"{given}: neither a file nor an installed scenario ({names})")
