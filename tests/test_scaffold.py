"""The test scaffolding itself: isolated contexts and domains, discovery, the ament index."""

from __future__ import annotations

import ipaddress
import os
from collections.abc import Callable

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String

from dds_discovery_check import udp_bind_addresses
from support.ros import SpinAll, wait_for, wait_for_matched

PACKAGES = ["hydro_msgs_py", "hydro_node_common", "hydro_plant", "hydro_observer",
            "hydro_controller", "hydro_bringup", "pi_servo_controller"]


def test_run_has_its_own_domain_on_localhost(ros_context: Context, ros_domain_id: int) -> None:
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert 1 <= ros_domain_id <= 100  # never 0, everyone's default
    assert os.environ["ROS_DOMAIN_ID"] == str(ros_domain_id)
    assert ros_context.get_domain_id() == ros_domain_id


def test_round_trip_between_two_contexts(
    make_node: Callable[..., Node], ros_executor: SingleThreadedExecutor, ros_domain_id: int
) -> None:
    """Two contexts are two DDS participants: this goes through discovery and a transport."""
    other = Context()
    rclpy.init(context=other, domain_id=ros_domain_id)
    other_executor = SingleThreadedExecutor(context=other)
    echo = Node("scaffold_echo", context=other)
    other_executor.add_node(echo)
    try:
        pong = echo.create_publisher(String, "/scaffold/pong", 10)
        echo.create_subscription(String, "/scaffold/ping", pong.publish, 10)

        probe = make_node("scaffold_probe")
        received: list[str] = []

        def on_pong(msg: String) -> None:
            received.append(msg.data)

        ping = probe.create_publisher(String, "/scaffold/ping", 10)
        back = probe.create_subscription(String, "/scaffold/pong", on_pong, 10)
        both = SpinAll(ros_executor, other_executor)
        assert wait_for_matched(ping, 1, both, timeout=10.0)
        assert wait_for_matched(back, 1, both, timeout=10.0)
        ping.publish(String(data="hello"))
        assert wait_for(lambda: received == ["hello"], both, timeout=10.0)
    finally:
        other_executor.remove_node(echo)
        echo.destroy_node()
        other_executor.shutdown()
        other.try_shutdown()


def test_participant_listens_on_loopback_only(
    make_node: Callable[..., Node], ros_domain_id: int
) -> None:
    """config/fastdds_localhost.xml is loaded: the discovery and data ports of this run's domain
    (7400 + 250 d ... + 249) are bound to 127.0.0.1, none to 0.0.0.0 or another interface."""
    make_node("scaffold_sockets")
    low, high = 7400 + 250 * ros_domain_id, 7400 + 250 * (ros_domain_id + 1)
    domain_sockets = [
        addr
        for addr in udp_bind_addresses(os.getpid())
        if low <= int(addr.rsplit(":", 1)[1]) < high
    ]
    assert domain_sockets, "no socket in the domain's port range: no participant?"
    for addr in domain_sockets:
        host = addr.rsplit(":", 1)[0]
        assert ipaddress.ip_address(host).is_loopback, domain_sockets


@pytest.mark.parametrize("package", PACKAGES)
def test_package_registered_in_ament_index(package: str) -> None:
    """scripts/setup.sh installs each package and registers it under the venv prefix."""
    from ament_index_python.packages import get_package_share_directory

    share = get_package_share_directory(package)
    assert os.path.isfile(os.path.join(share, "package.xml"))
