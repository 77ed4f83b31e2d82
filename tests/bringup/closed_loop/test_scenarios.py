"""Scenarios by name: `hydro run fig7` from any directory finds the installed
share/hydro_bringup/config/fig7.yaml through the ament index; a path still works."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hydro_bringup.closed_loop.scenario_files import (
    ScenarioNotFound,
    config_directory,
    resolve_scenario,
)

ROOT = Path(__file__).resolve().parents[3]
SCENARIOS = sorted(p.stem for p in (ROOT / "config").glob("*.yaml"))


def test_every_scenario_is_installed() -> None:
    """scripts/setup.sh linked each config/*.yaml into the venv's share/hydro_bringup/config."""
    config = config_directory()
    assert config is not None
    installed = sorted(p.stem for p in config.glob("*.yaml"))
    assert installed == SCENARIOS, "run `bash scripts/setup.sh`: it links config/*.yaml there"
    for name in SCENARIOS:
        source = ROOT / "config" / f"{name}.yaml"
        assert (config / f"{name}.yaml").read_bytes() == source.read_bytes()


@pytest.mark.parametrize("ament", [None, "", "/nonexistent"])
def test_a_name_resolves_without_the_ament_index(
    ament: str | None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No `source scripts/env.sh`: the venv's own share/hydro_bringup/config (sys.prefix)."""
    if ament is None:
        monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    else:
        monkeypatch.setenv("AMENT_PREFIX_PATH", ament)
    monkeypatch.chdir(tmp_path)
    config = config_directory()
    assert config == Path(sys.prefix, "share", "hydro_bringup", "config")
    assert resolve_scenario(Path("fig7")) == config / "fig7.yaml"


@pytest.mark.parametrize("given", ["fig7", "fig7.yaml"])
def test_a_name_resolves_from_any_directory(
    given: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    resolved = resolve_scenario(Path(given))
    assert resolved.is_file() and resolved.parent.parts[-2:] == ("hydro_bringup", "config")
    assert resolved.read_bytes() == (ROOT / "config" / "fig7.yaml").read_bytes()


def test_a_path_is_taken_as_it_is(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    own = tmp_path / "fig7.yaml"
    own.write_text("# my own fig7\n")
    monkeypatch.chdir(tmp_path)
    assert resolve_scenario(Path("fig7.yaml")) == Path("fig7.yaml")  # a file here wins
    assert resolve_scenario(own) == own
    assert resolve_scenario(Path("sub/missing.yaml")) == Path("sub/missing.yaml")  # its own error


def test_an_unknown_name_lists_the_installed_ones(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ScenarioNotFound, match=r"fig9: neither a file nor .*\(fig2, fig3, "):
        resolve_scenario(Path("fig9"))


def test_hydro_run_by_name_elsewhere(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "hydro_bringup.cli", "run", "fig7", "--out", "b", "--quiet",
         "--duration", "0.002"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )
    assert done.returncode == 0, done.stderr
    first = done.stdout.splitlines()[0]
    assert "share/hydro_bringup/config/fig7.yaml -> b " in first, first
    assert (tmp_path / "b" / "metadata.yaml").is_file()
    bare = {k: v for k, v in os.environ.items() if k != "AMENT_PREFIX_PATH"}
    plain = subprocess.run(  # the venv's hydro without env.sh
        [str(Path(sys.executable).parent / "hydro"), "run", "fig7", "--out", "c", "--quiet",
         "--duration", "0.002"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60, env=bare,
    )
    assert plain.returncode == 0 and "Traceback" not in plain.stderr, plain.stderr
    assert (tmp_path / "c" / "metadata.yaml").is_file()
    bad = subprocess.run(
        [sys.executable, "-m", "hydro_bringup.cli", "run", "fig9", "--quiet"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )
    assert bad.returncode == 2 and len(bad.stderr.splitlines()) == 1, bad.stderr
