"""Fixtures of the contract package's tests."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture
def ros_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """For tests that start rclpy: DDS stays on this machine, in the test domain 77."""
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", "77")
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "roslog"))
