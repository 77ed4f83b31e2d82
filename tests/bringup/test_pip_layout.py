"""The seven packages (six hydro_*, the example controller) as pip installs them: console
scripts on bin/, ament index under share/.

setup.cfg's [install] install_scripts=$base/lib/<pkg> is for colcon (`setup.py install`); pip
builds a wheel, whose console scripts pip writes to the environment's bin/ whatever setup.cfg
says.  These tests install copies of the packages into a temporary prefix to show it, and check
the editable install that scripts/setup.sh made in the venv.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
EXECUTABLES = {
    "hydro_msgs_py": [],
    "hydro_node_common": [],
    "hydro_plant": ["hydro_plant_node"],
    "hydro_observer": ["hydro_observer_node"],
    "hydro_controller": ["hydro_controller_node"],
    "hydro_bringup": ["hydro"],
    "pi_servo_controller": ["pi_servo_controller_node"],
}
SOURCES = {**{pkg: REPO / pkg for pkg in EXECUTABLES},
           "pi_servo_controller": REPO / "examples" / "pi_servo_controller"}
"""Each package's folder (setup.py, package.xml): the example controller's is under examples/."""
PACKAGE_EXES = [(pkg, exe) for pkg, exes in EXECUTABLES.items() for exe in exes]


@pytest.fixture(scope="module")
def pip_prefix(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`pip install --prefix` of copies of the seven packages (copies: pip's wheel build writes
    build/ and *.egg-info next to setup.py)."""
    base = tmp_path_factory.mktemp("pip")
    sources = []
    for package in EXECUTABLES:
        dest = base / "src" / package
        shutil.copytree(
            SOURCES[package],
            dest,
            ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"),
        )
        sources.append(str(dest))
    prefix = base / "prefix"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            # --ignore-installed: without it pip uninstalls the venv's own (editable) copies first.
            "--ignore-installed",
            "--prefix",
            str(prefix),
            *sources,
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return prefix


@pytest.mark.parametrize(("package", "exe"), PACKAGE_EXES)
def test_pip_puts_console_scripts_on_bin(pip_prefix: Path, package: str, exe: str) -> None:
    script = pip_prefix / "bin" / exe
    assert script.is_file() and os.access(script, os.X_OK)
    assert not (pip_prefix / "lib" / package).exists()


@pytest.mark.parametrize("package", sorted(EXECUTABLES))
def test_pip_installs_ament_index(pip_prefix: Path, package: str) -> None:
    assert (pip_prefix / "share/ament_index/resource_index/packages" / package).is_file()
    assert (pip_prefix / "share" / package / "package.xml").is_file()


def test_pip_installs_scenarios_and_launch_file(pip_prefix: Path) -> None:
    share = pip_prefix / "share" / "hydro_bringup"
    scenarios = sorted((REPO / "config").glob("*.yaml"))
    assert scenarios
    for source in scenarios:
        assert (share / "config" / source.name).read_bytes() == source.read_bytes()
    assert (share / "launch" / "rig.launch.py").is_file()
    example = pip_prefix / "share" / "pi_servo_controller"
    assert (example / "config" / "pi_servo.yaml").is_file()
    assert (example / "launch" / "pi_servo.launch.py").is_file()


def test_pip_installs_every_module_of_every_subpackage(pip_prefix: Path) -> None:
    """find_packages takes hydro_bringup's subpackages (closed_loop, running, analysis,
    benchmarks): every source module is installed, at its place."""
    site = next(pip_prefix.glob("lib/python3*/site-packages"))
    for package in EXECUTABLES:
        sources = sorted(SOURCES[package].glob(f"{package}/**/*.py"))
        assert sources
        for source in sources:
            assert (site / source.relative_to(SOURCES[package])).is_file(), source


@pytest.mark.parametrize(("package", "exe"), PACKAGE_EXES)
def test_venv_has_console_scripts(package: str, exe: str) -> None:
    """scripts/setup.sh's editable install: the commands are on the venv's bin/."""
    assert shutil.which(exe, path=str(Path(sys.prefix) / "bin")) is not None
