"""Fixtures for the whole suite: DDS kept on this machine, an isolated rclpy context per test.

- ``ros_test_env`` (session, automatic): ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a ROS_DOMAIN_ID
  of this run's own (free, in 1..100, never 0), ROS_LOG_DIR under pytest's tmp folder, the Fast
  DDS localhost profile and AMENT_PREFIX_PATH with the venv prefix.  Subprocesses inherit them.
- ``ros_context``: an ``rclpy.Context`` initialised on the run's domain, shut down afterwards.
- ``ros_executor``: a SingleThreadedExecutor on that context; ``make_node``: nodes added to it and
  destroyed afterwards.  Wait with ``support.ros.wait_for`` / ``wait_for_matched``, never sleep.
- every test fails if it leaves Fast DDS shared-memory files behind (``support.ros.shm_leaks``).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

from ros_domain import free_domain_id
from support.ros import ShmWatch, shm_entries, shm_leaks

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

REPO_ROOT = Path(__file__).resolve().parents[1]
FASTDDS_PROFILE = REPO_ROOT / "config" / "fastdds_localhost.xml"


@dataclass(frozen=True)
class RosTestEnv:
    domain_id: int
    log_dir: Path


@pytest.fixture(scope="session", autouse=True)
def ros_test_env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RosTestEnv]:
    """Environment of every ROS process of this test run (this one and its children)."""
    env = RosTestEnv(
        domain_id=free_domain_id(os.getpid() % 100 + 1),
        log_dir=tmp_path_factory.mktemp("roslog"),
    )
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        mp.setenv("ROS_DOMAIN_ID", str(env.domain_id))
        mp.setenv("ROS_LOG_DIR", str(env.log_dir))
        profile = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))
        mp.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", profile)
        mp.setenv("FASTDDS_DEFAULT_PROFILES_FILE", profile)
        prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
        if sys.prefix not in prefixes:
            mp.setenv("AMENT_PREFIX_PATH", os.pathsep.join([sys.prefix, *prefixes]))
        yield env


@pytest.fixture
def ros_domain_id(ros_test_env: RosTestEnv) -> int:
    return ros_test_env.domain_id


@pytest.fixture
def own_domain_context(
    ros_test_env: RosTestEnv, monkeypatch: pytest.MonkeyPatch
) -> Iterator[Context]:
    """A context on a domain of this test alone (its child processes inherit it).

    Multi-process tests use it: a participant that an earlier test killed stays in discovery
    until its lease expires, and its stale subscriptions would count as matched ones.
    """
    import rclpy
    from rclpy.context import Context

    domain = free_domain_id((ros_test_env.domain_id + os.getpid() + id(monkeypatch)) % 100 + 1)
    if domain == ros_test_env.domain_id:
        domain = free_domain_id(domain % 100 + 1)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.fixture
def ros_context(ros_test_env: RosTestEnv) -> Iterator[Context]:
    """An isolated rclpy context on this run's domain; shut down after the test."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_test_env.domain_id)
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.fixture
def ros_executor(ros_context: Context) -> Iterator[SingleThreadedExecutor]:
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=ros_context)
    try:
        yield executor
    finally:
        executor.shutdown()


@pytest.fixture
def make_node(
    ros_context: Context, ros_executor: SingleThreadedExecutor
) -> Iterator[Callable[..., Node]]:
    """``make_node(name, **kwargs)``: a node in ``ros_context``, spun by ``ros_executor``."""
    from rclpy.node import Node

    nodes: list[Node] = []

    def make(name: str, **kwargs: Any) -> Node:
        node = Node(name, context=ros_context, **kwargs)
        ros_executor.add_node(node)
        nodes.append(node)
        return node

    try:
        yield make
    finally:
        for node in reversed(nodes):
            ros_executor.remove_node(node)
            node.destroy_node()


@pytest.fixture(autouse=True)
def _no_shm_leaks() -> Iterator[None]:
    """Fail a test that leaves Fast DDS shared memory behind (a participant or child not shut
    down, or a process killed before it could clean up). Files that only another run's processes
    were seen to map are theirs (several runs may share this machine)."""
    before = shm_entries()
    watch = ShmWatch(before)
    try:
        yield
    finally:
        seen = watch.stop()
    leaks = shm_leaks(before, seen=seen)
    if leaks:
        pytest.fail(
            "Fast DDS shared memory left behind:\n  " + "\n  ".join(map(str, leaks)),
            pytrace=False,
        )
