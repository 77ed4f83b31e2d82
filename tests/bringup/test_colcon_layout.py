"""The seven packages (six hydro_*, the example controller) as colcon builds them: the layout
`ros2 run` expects.

One `colcon build` of the repository into a temporary folder (about 10 s), then: each
executable is installed at install/<pkg>/lib/<pkg>/<exe>, each package has its ament index
marker, and each executable resolves the way `ros2 run <pkg> <exe>` resolves it.  Starting the
node executables is tested once their node modules exist.
"""

from __future__ import annotations

import importlib.util
import os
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
NODE_EXES = [(pkg, exe) for pkg, exe in PACKAGE_EXES if exe.endswith("_node")]


def colcon(args: list[str], base: Path, timeout: float) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, COLCON_HOME=str(base / "colcon_home"))
    return subprocess.run(
        [sys.executable, "-m", "colcon", "--log-base", str(base / "log"), *args],
        cwd=base,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def install_base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    base = tmp_path_factory.mktemp("colcon")
    result = colcon(
        [
            "build",
            "--base-paths",
            str(REPO),
            "--build-base",
            str(base / "build"),
            "--install-base",
            str(base / "install"),
        ],
        base,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return base / "install"


def test_colcon_finds_exactly_the_seven_packages(tmp_path: Path) -> None:
    """`colcon build` at the top level builds ours only: the venv (COLCON_IGNORE, written by
    scripts/setup.sh) holds package.xml files of every ROS package installed from wheels."""
    result = colcon(["list", "--names-only", "--base-paths", str(REPO)], tmp_path, timeout=120)
    assert result.returncode == 0, result.stderr
    assert sorted(result.stdout.split()) == sorted(EXECUTABLES)


@pytest.mark.parametrize("package", sorted(EXECUTABLES))
def test_ament_index_marker(install_base: Path, package: str) -> None:
    prefix = install_base / package
    assert (prefix / "share/ament_index/resource_index/packages" / package).is_file()
    assert (prefix / "share" / package / "package.xml").is_file()


def test_scenarios_and_launch_file_installed(install_base: Path) -> None:
    """share/hydro_bringup holds config/*.yaml (copies of the top-level config/) and
    launch/rig.launch.py, where `ros2 launch` and `--params-file` find them."""
    share = install_base / "hydro_bringup" / "share" / "hydro_bringup"
    for source in sorted((REPO / "config").glob("*.yaml")):
        assert (share / "config" / source.name).read_bytes() == source.read_bytes()
    launch = share / "launch" / "rig.launch.py"
    assert launch.read_bytes() == (REPO / "hydro_bringup/launch/rig.launch.py").read_bytes()


def test_example_parameter_and_launch_files_installed(install_base: Path) -> None:
    share = install_base / "pi_servo_controller" / "share" / "pi_servo_controller"
    for name in ("config/pi_servo.yaml", "launch/pi_servo.launch.py"):
        assert (share / name).read_bytes() == (SOURCES["pi_servo_controller"] / name).read_bytes()


@pytest.mark.parametrize("package", sorted(EXECUTABLES))
def test_every_module_of_every_subpackage_installed(install_base: Path, package: str) -> None:
    """hydro_bringup's subpackages (closed_loop, running, analysis, benchmarks) are built with
    it: every source module is installed, at its place."""
    site = next((install_base / package).glob("lib/python3*/site-packages"))
    sources = sorted(SOURCES[package].glob(f"{package}/**/*.py"))
    assert sources
    for source in sources:
        assert (site / source.relative_to(SOURCES[package])).is_file(), source


@pytest.mark.parametrize(("package", "exe"), PACKAGE_EXES)
def test_executable_in_lib_package(install_base: Path, package: str, exe: str) -> None:
    path = install_base / package / "lib" / package / exe
    assert path.is_file() and os.access(path, os.X_OK)
    assert not (install_base / package / "bin").exists()


@pytest.mark.parametrize(("package", "exe"), PACKAGE_EXES)
def test_executable_resolves_like_ros2_run(
    install_base: Path, package: str, exe: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """ros2run: prefix = get_package_prefix(pkg); the executable is <prefix>/lib/<pkg>/<exe>."""
    from ament_index_python.packages import get_package_prefix

    prefixes = [str(install_base / pkg) for pkg in EXECUTABLES]
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join(prefixes))
    prefix = get_package_prefix(package)
    assert Path(prefix) == install_base / package
    lib = Path(prefix) / "lib" / package
    runnable = [p.name for p in lib.iterdir() if p.is_file() and os.access(p, os.X_OK)]
    assert exe in runnable


def node_module_missing(package: str) -> bool:
    return importlib.util.find_spec(f"{package}.node") is None


@pytest.mark.parametrize(
    ("package", "exe"),
    [
        pytest.param(
            pkg,
            exe,
            marks=pytest.mark.skipif(node_module_missing(pkg), reason=f"no {pkg}.node yet"),
        )
        for pkg, exe in NODE_EXES
    ],
)
def test_installed_node_rejects_bad_parameter(install_base: Path, package: str, exe: str) -> None:
    """The colcon-installed node starts (its imports resolve in the install tree, with
    install/setup.bash sourced) and refuses Te = -1 s: non-zero exit, an error naming 'Te'."""
    exe_path = install_base / package / "lib" / package / exe
    script = 'source "$1/setup.bash" && shift && exec "$@"'
    result = subprocess.run(
        [
            "bash",
            "-c",
            script,
            "bash",
            str(install_base),
            str(exe_path),
            "--ros-args",
            "-p",
            "Te:=-1.0",
        ],
        capture_output=True,
        text=True,
        timeout=20,
    )
    assert result.returncode != 0, result.stdout + result.stderr
    assert "Te" in result.stderr, result.stderr
