"""Every import of every package is declared: in package.xml (its rosdep key, for `rosdep
install`) and, for what comes from PyPI, in setup.py's install_requires (for `pip install`).

The imports are read with ast from each package's modules.  A ROS package (one in the ament
index: rclpy, sensor_msgs, rcl_interfaces, the sibling hydro_* packages, ...) is its own rosdep
key and is never listed in install_requires (pip would look for it on PyPI); anything else must
be in THIRD_PARTY, with its rosdep key and PyPI name, so that a new import fails here until it
is declared.  Keys in rosdistro's `-pip` convention that rosdistro lacks are defined in
rosdep/hydro.yaml.
"""

from __future__ import annotations

import ast
import runpy
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any
from unittest import mock

import pytest
import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_prefix

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ["hydro_msgs_py", "hydro_node_common", "hydro_plant", "hydro_observer",
            "hydro_controller", "hydro_bringup"]

# import name -> (rosdep key, PyPI distribution)
THIRD_PARTY = {
    "numpy": ("python3-numpy", "numpy"),
    "yaml": ("python3-yaml", "PyYAML"),
    "matplotlib": ("python3-matplotlib", "matplotlib"),
    "mcap": ("python3-mcap-pip", "mcap"),
    "mcap_ros2": ("python3-mcap-ros2-support-pip", "mcap-ros2-support"),
    "tqdm": ("python3-tqdm", "tqdm"),
    "numba": ("python3-numba-pip", "numba"),
    "dask": ("python3-dask-pip", "dask"),
    "distributed": ("python3-distributed-pip", "distributed"),
    "foxglove": ("python3-foxglove-sdk-pip", "foxglove-sdk"),
    "zstandard": ("python3-zstandard-pip", "zstandard"),
    "lz4": ("python3-lz4-pip", "lz4"),
}
# ROS packages with no wheel here (so not in the venv's ament index): the launch file's.
ROS_WITHOUT_WHEEL = {"launch", "launch_ros"}


def imported_modules(package: str) -> set[str]:
    """Top-level names of the absolute imports in the package's modules and launch files."""
    names: set[str] = set()
    sources = [*(REPO / package / package).rglob("*.py"), *(REPO / package).glob("launch/*.py")]
    for path in sorted(sources):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n != "__future__"}


def is_ros_package(name: str) -> bool:
    try:
        get_package_prefix(name)
    except PackageNotFoundError:
        return False
    return True


def exec_depends(package: str) -> set[str]:
    root = ET.parse(REPO / package / "package.xml").getroot()
    tags = ("depend", "exec_depend")
    return {str(e.text).strip() for tag in tags for e in root.iter(tag)}


def setup_kwargs(package: str) -> dict[str, Any]:
    """The keyword arguments package/setup.py passes to setup(), without running setuptools."""
    captured: dict[str, Any] = {}
    with (
        mock.patch("setuptools.setup", side_effect=lambda **kw: captured.update(kw)),
        pytest.MonkeyPatch.context() as mp,
    ):
        mp.chdir(REPO / package)
        runpy.run_path("setup.py", run_name="__main__")
    return captured


def required_key(package: str, module: str) -> tuple[str, str | None]:
    """(rosdep key, PyPI name or None for a ROS package) that an import of module needs."""
    if module in THIRD_PARTY:
        return THIRD_PARTY[module]
    if module in ROS_WITHOUT_WHEEL or is_ros_package(module):
        return module, None
    raise AssertionError(
        f"{package} imports {module!r}, which is neither a ROS package nor in THIRD_PARTY: "
        "declare it in package.xml and setup.py, and add it to THIRD_PARTY"
    )


@pytest.mark.parametrize("package", PACKAGES)
def test_every_import_is_in_package_xml(package: str) -> None:
    modules = imported_modules(package) - {package}
    assert modules, "no imports found: the scan is broken"
    needed = {required_key(package, m)[0] for m in modules}
    missing = sorted(needed - exec_depends(package))
    assert not missing, f"{package}/package.xml lacks <exec_depend> for {missing}"


@pytest.mark.parametrize("package", PACKAGES)
def test_install_requires_agrees(package: str) -> None:
    """install_requires holds the PyPI name of each third-party import, and every entry in it
    has its rosdep key in package.xml; no ROS package is in it."""
    requires = {str(r) for r in setup_kwargs(package).get("install_requires", [])}
    names = {r.split("=")[0].split("<")[0].split(">")[0].strip() for r in requires}
    modules = imported_modules(package) - {package}
    pypi = {dist for m in modules if (dist := required_key(package, m)[1]) is not None}
    assert pypi <= names, f"{package}/setup.py install_requires lacks {sorted(pypi - names)}"
    by_dist = {dist: key for key, dist in THIRD_PARTY.values()}
    unknown = sorted(n for n in names if n not in by_dist)
    assert not unknown, f"{package}/setup.py requires {unknown}: not a known PyPI dependency"
    undeclared = sorted(by_dist[n] for n in names if by_dist[n] not in exec_depends(package))
    assert not undeclared, f"{package}/package.xml lacks {undeclared} (in install_requires)"


def test_pip_keys_are_defined() -> None:
    """Each `-pip` key a package.xml uses that rosdistro lacks is in rosdep/hydro.yaml, and
    installs the same PyPI distribution that setup.py names."""
    rules = yaml.safe_load((REPO / "rosdep" / "hydro.yaml").read_text())
    used = {k for p in PACKAGES for k in exec_depends(p) if k.endswith("-pip")}
    assert used, "no -pip keys used: mcap and mcap-ros2-support must be declared"
    by_key = dict(THIRD_PARTY.values())
    for key in sorted(used):
        assert key in rules, f"{key} is not defined in rosdep/hydro.yaml"
        for distro in ("debian", "ubuntu"):
            assert rules[key][distro]["pip"]["packages"] == [by_key[key]], (key, distro)


def test_the_scan_sees_a_missing_dependency() -> None:
    """The check can fail: mcap_ros2 imported by hydro_msgs_py is required."""
    assert "mcap_ros2" in imported_modules("hydro_msgs_py")
    assert required_key("hydro_msgs_py", "mcap_ros2") == THIRD_PARTY["mcap_ros2"]
    with pytest.raises(AssertionError, match="neither a ROS package"):
        required_key("hydro_msgs_py", "not_a_package_anywhere")
