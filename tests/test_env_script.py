"""scripts/env.sh and what the tools leave behind: one ROS log folder per user (not one per
shell), sourcing that sets no trap and survives `set -euo pipefail`, and the tools' default
output folders git-ignored."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV_SH = ROOT / "scripts" / "env.sh"


def _source(tmp: Path, before: str = "", env: dict[str, str] | None = None) -> list[str]:
    """Source env.sh in a strict bash (``before`` runs first); its ROS_LOG_DIR and the EXIT
    trap after it, one per line."""
    script = (f"set -euo pipefail\n{before}\nsource {ENV_SH}\n"
              'echo "$ROS_LOG_DIR"\ntrap -p EXIT\n')
    base = {k: v for k, v in os.environ.items() if k != "ROS_LOG_DIR"}
    done = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=60,
                          env={**base, "TMPDIR": str(tmp), "ROS_DOMAIN_ID": "7", **(env or {})})
    assert done.returncode == 0, done.stderr
    return done.stdout.splitlines()


def test_every_shell_of_a_user_shares_one_log_folder(tmp_path: Path) -> None:
    first, second = _source(tmp_path)[0], _source(tmp_path)[0]
    assert first == second == str(tmp_path / f"hydro-roslog-{os.getuid()}")
    assert [p.name for p in tmp_path.iterdir()] == [f"hydro-roslog-{os.getuid()}"]
    assert (Path(first).stat().st_mode & 0o777) == 0o700


def test_sourcing_sets_no_trap_and_keeps_the_caller_s(tmp_path: Path) -> None:
    out = _source(tmp_path, before="trap 'echo mine' EXIT")
    assert out[1] == "trap -- 'echo mine' EXIT"
    assert _source(tmp_path)[1:] == []


def test_a_log_folder_name_taken_by_a_link_is_not_used(tmp_path: Path) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / f"hydro-roslog-{os.getuid()}").symlink_to(elsewhere)
    log_dir = Path(_source(tmp_path)[0])
    assert log_dir.parent == tmp_path and log_dir.name.startswith("hydro-roslog.")
    assert log_dir.is_dir() and not log_dir.is_symlink()


def test_a_log_folder_already_set_is_kept(tmp_path: Path) -> None:
    assert _source(tmp_path, env={"ROS_LOG_DIR": "/somewhere/mine"})[0] == "/somewhere/mine"
    assert list(tmp_path.iterdir()) == []


def test_the_tools_default_outputs_are_git_ignored() -> None:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    for path in ("reports/fig7/report.md", "reports/figures/fig2.png", "bags/fig7-1/x.mcap"):
        done = subprocess.run(["git", "check-ignore", "-q", path], cwd=ROOT, timeout=30)
        assert done.returncode == 0, f"{path} is not git-ignored"
