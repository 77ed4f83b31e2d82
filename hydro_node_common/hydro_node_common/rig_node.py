"""RigNode: the rclpy Node every hydro-rig node is (explicit declarations, relative topics)."""

from __future__ import annotations

import inspect
import sys
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter

from hydro_msgs_py import topics


class RigNode(Node):
    """A hydro-rig node: the constructor every node shares (rclpy's arguments, explicit
    declarations only), then the subclass's `_setup` and `_after_setup`; a failed setup
    destroys the node.

    ``taps``: topic (as hydro_msgs_py.topics names it) -> a sink in this process that gets the
    CDR bytes of every message the node publishes on it, as it publishes them (`tap`). The
    graph runner's recorder, when it shares the nodes' process, takes the topics only it
    reads this way instead of over DDS (hydro_bringup.rig.plan.TAPPED); empty otherwise."""

    default_name = "hydro_node"

    def __init__(
        self,
        node_name: str | None = None,
        *,
        context: Any = None,
        cli_args: Sequence[str] | None = None,
        parameter_overrides: Sequence[Parameter] | None = None,
        namespace: str | None = None,
    ) -> None:
        self.taps: dict[str, Callable[[bytes], None]] = {}
        super().__init__(
            node_name or self.default_name, context=context,
            cli_args=list(cli_args) if cli_args else None,
            namespace=namespace, parameter_overrides=list(parameter_overrides or []),
            automatically_declare_parameters_from_overrides=False,
        )
        try:
            self._setup()
            self._after_setup()
        except BaseException:
            self.destroy_node()
            raise
        # rclpy's logger takes its caller's frame info (inspect.getframeinfo), and the first
        # such call of a process maps every loaded module to its file, long enough to overrun
        # a realtime tick. Paid here, before any sample.
        inspect.getframeinfo(inspect.currentframe() or sys._getframe())

    # The rig's topics are relative names under the node's namespace (topics.relative): the
    # nodes spell them as in hydro_msgs_py.topics, and `-r __ns:=/rig1` moves them all.
    def create_publisher(self, msg_type: Any, topic: str, *args: Any, **kwargs: Any) -> Any:
        return super().create_publisher(msg_type, topics.relative(topic), *args, **kwargs)

    def create_subscription(self, msg_type: Any, topic: str, *args: Any, **kwargs: Any) -> Any:
        return super().create_subscription(msg_type, topics.relative(topic), *args, **kwargs)

    def get_publishers_info_by_topic(self, topic_name: str, no_mangle: bool = False) -> Any:
        return super().get_publishers_info_by_topic(topics.relative(topic_name), no_mangle)

    def tap(self, topic: str, data: bytes) -> None:
        """Hand the CDR bytes just published on ``topic`` to its in-process sink, if any."""
        sink = self.taps.get(topic)
        if sink is not None:
            sink(data)

    def _setup(self) -> None:
        raise NotImplementedError

    def _after_setup(self) -> None:
        """Once the node is built (a managed node starts its state machine here)."""
