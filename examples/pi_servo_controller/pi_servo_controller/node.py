"""The node 'pi_servo_controller': PiServoLaw as a ROS 2 managed (lifecycle) controller.

Configure subscribes to the rod position and the observer's estimate; each pair with one stamp
that arrives while active is answered with the law's command, stamped as the pair, this node's
fully qualified name in frame_id. Written against docs/controllers.md alone.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from pi_servo_controller.law import DESCRIPTIONS, NODE_NAME, PiServoLaw

POSITION = "hydro/plant/position"  # relative: a rig's namespace moves them
ESTIMATE = "hydro/observer/estimate"
COMMAND = "hydro/controller/command"
TIMINGS = ("lockstep", "realtime")
PENDING_LIMIT = 64  # unpaired samples kept (a lost partner in realtime leaves its sample here)
GATE_POLL_S = 0.002


def qos(timing: str) -> QoSProfile:
    """The control path's profile: lockstep reliable, keep last 1000; realtime best effort,
    keep last 1; volatile in both."""
    lockstep = timing == "lockstep"
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1000 if lockstep else 1,
        reliability=ReliabilityPolicy.RELIABLE if lockstep else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE)


def stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def joint(msg: JointState, name: str, field: str) -> float:
    """``msg.<field>`` of joint ``name``; ValueError if it is missing or not finite."""
    values: Sequence[float] = getattr(msg, field)
    names = list(msg.name)
    if name not in names or names.index(name) >= len(values):
        raise ValueError(f"no {field} of joint {name!r} (names {names})")
    value = float(values[names.index(name)])
    if not math.isfinite(value):
        raise ValueError(f"{field} of joint {name!r} is {value}")
    return value


class PiServoNode(LifecycleNode):
    """Answers each (position, estimate) pair that arrives while active with PiServoLaw's
    command (the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        try:  # a bad parameter ends the node at start, with one line
            for name, default in PiServoLaw.PARAMETERS.items():
                self.declare_parameter(name, default, ParameterDescriptor(
                    description=DESCRIPTIONS[name], read_only=True))
            self.declare_parameter("Te", 2.0e-5, ParameterDescriptor(
                description="sample period [s]: the rig's '/**' Te", read_only=True))
            self.declare_parameter("timing", "lockstep", ParameterDescriptor(
                description="lockstep or realtime: the rig's '/**' timing (picks the QoS)",
                read_only=True))
            self.declare_parameter("expected_subscribers.command", 2, ParameterDescriptor(
                description="hold the first commands until the command topic has this many "
                "matched subscriptions (lockstep: the plant and the observer; 3 with a recorder)",
                read_only=True))
            self.declare_parameter("autostart", False, ParameterDescriptor(
                description="configure and activate at start-up, without a lifecycle manager",
                read_only=True))
            self.checked_parameters()
        except Exception:
            self.destroy_node()  # what was made so far, its DDS participant included
            raise
        self.law: PiServoLaw | None = None
        self.active = False
        self.sender = self.get_fully_qualified_name()
        self.positions: dict[int, tuple[Any, float]] = {}  # stamp ns -> (stamp, y)
        self.estimates: dict[int, tuple[float, float, float]] = {}  # stamp ns -> z1, z2, z3
        self.last_ns = -1  # the stamp of the newest sample answered
        self.held: list[JointState] = []  # commands before the subscribers matched
        self.gate_open = False
        self.te_ns = 1
        self.bad_messages = 0
        self.passed_inactive = 0  # samples that arrived while inactive (not answered)
        self._entities: list[Any] = []
        if self.get_parameter("autostart").value:
            if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
                self.trigger_activate()

    # --- lifecycle ---------------------------------------------------------------------

    def checked_parameters(self) -> tuple[PiServoLaw, str]:
        """The law built from the parameters, and the timing; ValueError (one line) if bad."""
        values = {name: self.get_parameter(name).value for name in PiServoLaw.PARAMETERS}
        timing = self.get_parameter("timing").value
        if timing not in TIMINGS:
            raise ValueError(f"timing = {timing!r}: expected one of {', '.join(TIMINGS)}")
        return PiServoLaw(values, self.get_parameter("Te").value), timing

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.law, timing = self.checked_parameters()
        except ValueError as exc:
            self.get_logger().error(f"configure refused: {exc}")
            return TransitionCallbackReturn.FAILURE
        profile = qos(timing)
        self.pub = self.create_lifecycle_publisher(JointState, COMMAND, profile)
        self._entities = [
            self.create_subscription(JointState, POSITION, self.on_position, profile),
            self.create_subscription(JointState, ESTIMATE, self.on_estimate, profile),
        ]
        self.te_ns = max(1, round(self.law.params[-1] * 1e9))
        self.gate_count = int(self.get_parameter("expected_subscribers.command").value)
        self.gate_open = False
        self.gate = self.create_timer(GATE_POLL_S, self.release,
                                      clock=Clock(clock_type=ClockType.STEADY_TIME))
        names = ", ".join(PiServoLaw.PARAMETERS)
        self.get_logger().info(f"configured: {timing}, ({names}) = {self.law.params[:-1]}, "
                               f"Te {self.law.params[-1]:g} s")
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = True
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self._teardown()
        return super().on_shutdown(state)

    def _teardown(self) -> None:
        for sub in self._entities:
            self.destroy_subscription(sub)
        self._entities = []
        if self.law is not None:
            self.destroy_lifecycle_publisher(self.pub)
            self.destroy_timer(self.gate)
        self.law = None
        self.last_ns = -1
        self.positions.clear()
        self.estimates.clear()
        self.held.clear()

    def destroy_node(self) -> None:
        """Also the lifecycle state machine: rclpy keeps the node (and its DDS participant)
        alive through it otherwise."""
        machine = getattr(self, "_state_machine", None)
        if machine is not None:
            machine.destroy_when_not_in_use()
        super().destroy_node()

    # --- samples -----------------------------------------------------------------------

    def _bad(self, what: str, exc: ValueError) -> None:
        self.bad_messages += 1
        if self.bad_messages == 1:
            self.get_logger().warning(f"ignored a bad {what} message (further ones are "
                                      f"counted only): {exc}")

    def on_position(self, msg: JointState) -> None:
        try:
            y = joint(msg, "rod", "position")
        except ValueError as exc:
            self._bad("position", exc)
            return
        key = stamp_ns(msg)
        if key > self.last_ns:
            self.positions[key] = (msg.header.stamp, y)
            self.answer(key)

    def on_estimate(self, msg: JointState) -> None:
        try:
            z = (joint(msg, "pressure_difference", "position"), joint(msg, "rod", "velocity"),
                 joint(msg, "rod", "position"))
        except ValueError as exc:
            self._bad("estimate", exc)
            return
        key = stamp_ns(msg)
        if key > self.last_ns:
            self.estimates[key] = z
            self.answer(key)

    def answer(self, key: int) -> None:
        """Answer the sample at ``key`` once both its messages are here, if active."""
        if key not in self.positions or key not in self.estimates or self.law is None:
            self._prune()
            return
        stamp, y = self.positions.pop(key)
        z1, z2, z3 = self.estimates.pop(key)
        for pending in (self.positions, self.estimates):
            for old in [k for k in pending if k < key]:
                del pending[old]
        if not self.active:
            self.passed_inactive += 1  # a simple controller: answers only while active
            return
        self.last_ns = key  # one command per sample: nothing at or before it is answered again
        u = self.law.command(key // self.te_ns, y, z1, z2, z3)
        msg = JointState(name=["servo_valve"], effort=[u])
        msg.header.stamp = stamp
        msg.header.frame_id = self.sender
        if self.gate_open or self.release():
            self.pub.publish(msg)
        else:
            self.held.append(msg)

    def release(self) -> bool:
        """Open the start gate once the command topic has its expected subscriptions, and send
        what it held (a command sent before a subscriber is matched is lost to it)."""
        if self.gate_open:
            return True
        if self.law is None or self.pub.get_subscription_count() < self.gate_count:
            return False
        self.gate_open = True
        self.gate.cancel()
        held, self.held = self.held, []
        for msg in held:
            self.pub.publish(msg)
        return True

    def _prune(self) -> None:
        for pending in (self.positions, self.estimates):
            while len(pending) > PENDING_LIMIT:
                del pending[min(pending)]


def main(argv: Sequence[str] | None = None) -> int:
    """``pi_servo_controller_node [--ros-args ...]``: the exit code (2: a bad parameter)."""
    rclpy.init(args=list(argv) if argv is not None else sys.argv)
    node: PiServoNode | None = None
    try:
        node = PiServoNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:  # a bad parameter value
        print(f"{NODE_NAME}: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bad parameter type, from the command line or a file
        print(f"{NODE_NAME}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
