"""What the three rclpy nodes share: parameter declaration, start-up gating, counters, main().

Nothing here knows the physics: the nodes pass in the parameter tables and the functions that
build their core objects, and this module turns them into ROS 2 parameters (with descriptors),
one-line start-up errors, live-change callbacks, a gate that holds a node's first messages
until its subscribers are matched, /diagnostics counters and a clean ``main``.

Parameters (demo_nodes_py's pattern): every parameter is declared explicitly with a descriptor
(type, description, range, read_only); nodes are created with
``automatically_declare_parameters_from_overrides=False``, so a params file may hold the
parameters of every node and each node takes only its own. A bad value at start-up raises
:class:`ParameterValueError`, whose message is one line in the cores' form
``parameter 'Te' = -1.0 is invalid: allowed a finite number > 0``. A live change is validated in
the on-set callback (building the core objects from the candidate values, no side effects) and
applied in the post-set callback.
"""

from __future__ import annotations

import math
import os
import re
import signal
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final, Generic, TypeVar, cast

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from hydro_msgs_py import topics
from hydro_msgs_py.arbitration import (
    ACTIVE,
    ADMITTED,
    FOREIGN,
    LAST_ANSWERED_KEY,
    Announcement,
    CommandArbiter,
    announcement_values,
)
from hydro_msgs_py.convert import COMMAND_NAMES, MessageError, sample_index
from hydro_msgs_py.lifecycle_check import LifecycleCheck

T = TypeVar("T")

DIAGNOSTICS: Final = topics.DIAGNOSTICS

DIAGNOSTICS_QOS: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=50,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""Reliable: the runner reads the final report of each node from it."""

CONTROLLER_STATE_QOS: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=20,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Transient local: a node that starts after the controllers gets each one's last state (one
per controller writer; the depth covers many controllers announcing at once)."""

FINAL_KEY: Final = "final"
"""DiagnosticStatus value key: 'true' in a node's last report of a run."""

DIAGNOSTICS_PERIOD_S: Final = 1.0
ARBITRATION_GRACE_S: Final = 1.0
"""How long a sender may command before its announcement arrives without being warned about."""
GATE_POLL_S: Final = 0.002
PARENT_PID_ENV: Final = "HYDRO_PARENT_PID"
"""Set by the graph runner for its children: a child ends (SIGINT) when the runner dies."""

POSITIVE: Final = "a finite number > 0"
NONNEGATIVE: Final = "a finite number >= 0"
FINITE: Final = "a finite number"
INF: Final = math.inf


class ParameterValueError(ValueError):
    """A parameter rejected at declaration; one line, in the form of the cores' ParameterError."""

    def __init__(self, name: str, value: object, allowed: str) -> None:
        super().__init__(f"parameter '{name}' = {value!r} is invalid: allowed {allowed}")
        self.name = name
        self.value = value
        self.allowed = allowed


TYPE_WORDS: Final = {
    # what a value of each type looks like in a parameter file, for the one-line errors
    Parameter.Type.BOOL: "true or false",
    Parameter.Type.INTEGER: "an integer",
    Parameter.Type.DOUBLE: "a floating-point number (write 1.0, not 1)",
    Parameter.Type.STRING: "a string",
    Parameter.Type.DOUBLE_ARRAY: "a list of floating-point numbers (write [0.0, 1.0])",
    Parameter.Type.INTEGER_ARRAY: "a list of integers",
    Parameter.Type.STRING_ARRAY: "a list of strings",
    Parameter.Type.BOOL_ARRAY: "a list of booleans",
}


@dataclass(frozen=True)
class Spec:
    """One declared parameter: ``default`` is a value, or a Parameter.Type for 'no default'.

    ``low``/``high``: an inclusive range put into the descriptor (rclpy checks it); ``allowed``:
    the text of the one-line error; ``choices``: the allowed strings of a string parameter.
    """

    name: str
    default: Any
    description: str
    allowed: str = ""
    read_only: bool = False
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()

    @property
    def type(self) -> Parameter.Type:
        if isinstance(self.default, Parameter.Type):
            return self.default
        return cast(Parameter.Type, Parameter.Type.from_parameter_value(self.default))

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(
            description=self.description, read_only=self.read_only, type=self.type.value
        )
        if self.choices:
            d.additional_constraints = "one of " + ", ".join(self.choices)
        elif self.allowed:
            d.additional_constraints = self.allowed
        if self.low is not None or self.high is not None:
            low = -INF if self.low is None else self.low
            high = INF if self.high is None else self.high
            if self.type == Parameter.Type.INTEGER:
                int_low = -(2**63) if self.low is None else int(self.low)
                int_high = 2**63 - 1 if self.high is None else int(self.high)
                d.integer_range = [IntegerRange(from_value=int_low, to_value=int_high, step=1)]
            elif self.type == Parameter.Type.DOUBLE:
                d.floating_point_range = [
                    FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
                ]
        return d

    def check(self, value: Any) -> None:
        """What rclpy does not check itself: string choices."""
        if self.choices and value not in self.choices:
            raise ParameterValueError(self.name, value, f"one of {list(self.choices)}")


def plain(value: Any) -> Any:
    """A parameter value as plain Python (arrays as lists), for the cores and for metadata."""
    if isinstance(value, (str, bytes, bool, int, float)) or value is None:
        return value
    return list(value)


def _override(node: Node, name: str) -> Any:
    param = node._parameter_overrides.get(name)  # noqa: SLF001 - only to quote a rejected value
    return None if param is None else plain(param.value)


def declare(node: Node, specs: Iterable[Spec]) -> dict[str, Any]:
    """Declare ``specs`` on ``node``; return the flat name -> value of those that have a value.

    Raises ParameterValueError (one line) for a params-file or ``-p`` value of the wrong type,
    out of the range, or not one of the choices.
    """
    values: dict[str, Any] = {}
    for spec in specs:
        default = None if isinstance(spec.default, Parameter.Type) else spec.default
        try:
            if default is None:
                param = node.declare_parameter(spec.name, spec.type, spec.descriptor())
            else:
                param = node.declare_parameter(spec.name, default, spec.descriptor())
        except InvalidParameterTypeException:
            raise ParameterValueError(
                spec.name, _override(node, spec.name),
                f"{spec.allowed}, as {TYPE_WORDS.get(spec.type, spec.type.name)}"
                if spec.allowed else TYPE_WORDS.get(spec.type, spec.type.name),
            ) from None
        except InvalidParameterValueException:
            raise ParameterValueError(
                spec.name, _override(node, spec.name), spec.allowed or "a value in range"
            ) from None
        if param.type_ == Parameter.Type.NOT_SET:
            continue
        value = plain(param.value)
        spec.check(value)
        values[spec.name] = value
    return values


class LiveParameters(Generic[T]):
    """A node's declared parameters and the core objects built from them, kept in step.

    ``build(values)`` makes the core objects (raising the cores' ParameterError for a bad
    value); it runs at start-up (errors propagate: the node does not start), in the on-set
    callback for a candidate change (errors reject the change with the one-line reason), and
    in the post-set callback, whose result goes to ``apply``.
    """

    def __init__(
        self,
        node: Node,
        specs: Sequence[Spec],
        build: Callable[[Mapping[str, Any]], T],
        apply: Callable[[T, list[str]], None] | None = None,
        errors: tuple[type[Exception], ...] = (ValueError,),
    ) -> None:
        self.specs = {s.name: s for s in specs}
        self.values = declare(node, specs)
        self._build = build
        self._apply = apply
        self._errors: tuple[type[Exception], ...] = (ParameterValueError, *errors)
        self.built: T = build(self.values)
        self._node = node
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._commit)

    def _candidate(self, params: Sequence[Parameter]) -> dict[str, Any]:
        values = dict(self.values)
        for p in params:
            if p.name in self.specs:
                self.specs[p.name].check(plain(p.value))
                values[p.name] = plain(p.value)
        return values

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        try:
            self._build(self._candidate(params))
        except self._errors as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _commit(self, params: list[Parameter]) -> None:
        changed = [p.name for p in params if p.name in self.specs]
        if not changed:
            return
        self.values = self._candidate(params)
        self.built = self._build(self.values)
        self._node.get_logger().info(
            "parameters changed: " + ", ".join(f"{n} = {self.values[n]!r}" for n in changed)
        )
        if self._apply is not None:
            self._apply(self.built, changed)


def resolved_parameters(node: Node) -> dict[str, Any]:
    """Every parameter of ``node`` that has a value, as plain Python values."""
    # get_parameters_by_prefix returns Parameter objects (its annotation says values)
    params = cast(dict[str, Parameter], node.get_parameters_by_prefix(""))
    return {
        name: plain(p.value)
        for name, p in sorted(params.items())
        if p.type_ != Parameter.Type.NOT_SET
    }


# --- start-up gating -----------------------------------------------------------------------


class MatchGate:
    """Holds a node's outgoing messages until each publisher has matched enough subscriptions.

    In lockstep a message published before its subscriber is matched is lost (VOLATILE), and
    the loop would wait for its answer for ever. So a node queues what it publishes until
    every publisher has ``publisher.get_subscription_count() >= n`` (the counts the graph
    runner passes as ``expected_subscribers.*``), then sends the queue in order. Checked on a
    steady-clock timer (never a sleep) and on every publish; the timer goes once open.
    """

    def __init__(
        self,
        node: Node,
        requirements: Sequence[tuple[Publisher, int]],
        on_open: Callable[[], None] | None = None,
    ) -> None:
        self._node = node
        self._requirements = [(p, n) for p, n in requirements if n > 0]
        self._pending: list[tuple[Publisher, Any]] = []
        self._on_open = on_open
        self.open = False
        self._timer = node.create_timer(
            GATE_POLL_S, self.poll, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def missing(self) -> list[str]:
        """'topic (matched/expected)' for each publisher still short of subscriptions."""
        return [
            f"{p.topic_name} ({p.get_subscription_count()}/{n})"
            for p, n in self._requirements
            if p.get_subscription_count() < n
        ]

    def poll(self) -> bool:
        if self.open:
            return True
        if any(p.get_subscription_count() < n for p, n in self._requirements):
            return False
        self.open = True
        self._node.destroy_timer(self._timer)
        pending, self._pending = self._pending, []
        for pub, msg in pending:
            pub.publish(msg)
        if self._on_open is not None:
            self._on_open()
        return True

    def publish(self, pub: Publisher, msg: Any) -> None:
        if self.open or self.poll():
            pub.publish(msg)
        else:
            self._pending.append((pub, msg))


# --- counters and diagnostics --------------------------------------------------------------


class Counters:
    """Named event counts of a node, each logged the first time it happens (never per sample)."""

    def __init__(self, node: Node, names: Iterable[str]) -> None:
        self._node = node
        self.counts: dict[str, int] = dict.fromkeys(names, 0)

    def add(self, name: str, n: int = 1, *, warn: str | None = None, error: bool = False) -> None:
        """Count ``n`` events; on the first one log ``warn`` (as an error if ``error``)."""
        if n <= 0:
            return
        first = self.counts.get(name, 0) == 0
        self.counts[name] = self.counts.get(name, 0) + n
        if first and warn:
            logger = self._node.get_logger()
            text = f"{warn} (counted as '{name}'; logged once)"
            # one call site per severity: rclpy refuses a severity change at one call site
            if error:
                logger.error(text)
            else:
                logger.warning(text)


class Diagnostics:
    """Publishes a node's counters and state on /diagnostics: every second and when asked."""

    def __init__(self, node: Node, values: Callable[[], Mapping[str, Any]]) -> None:
        self._node = node
        self._values = values
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.level = DiagnosticStatus.OK
        self.message = "running"
        self.stamp: Any = None  # a builtin_interfaces/Time or (sec, nanosec)
        node.create_timer(
            DIAGNOSTICS_PERIOD_S, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def publish(self, final: bool = False) -> None:
        status = DiagnosticStatus(
            level=self.level,
            name=self._node.get_fully_qualified_name(),
            message=self.message,
            hardware_id=self._node.get_name(),
            values=[KeyValue(key=k, value=str(v)) for k, v in self._values().items()]
            + [KeyValue(key=FINAL_KEY, value="true" if final else "false")],
        )
        array = DiagnosticArray(status=[status])
        if isinstance(self.stamp, tuple):  # (sec, nanosec), as the plant keeps it per sample
            array.header.stamp = Time(sec=self.stamp[0], nanosec=self.stamp[1])
        elif self.stamp is not None:
            array.header.stamp = self.stamp
        self.pub.publish(array)

    def fail(self, message: str) -> None:
        """Report an error that ends the run (divergence): level ERROR, published at once."""
        self.level = DiagnosticStatus.ERROR
        self.message = message
        self.publish(final=True)



def status_values(status: Any) -> dict[str, str]:
    """key -> value of a DiagnosticStatus."""
    return {kv.key: kv.value for kv in status.values}


# --- message helpers the nodes share -------------------------------------------------------


class Arbitration:
    """A node's side of hydro_msgs_py.arbitration: the subscription to the controllers' state
    announcements, and the refused commands.

    Commands and announcements travel on different topics, so a controller's first commands
    may arrive before its 'active': the newest ``keep`` refused commands of each sender are
    kept, and when an announcement admits them ``on_admitted(k, u, received)`` gets each, in
    order, with the monotonic time it arrived
    (counted as 'readmitted_commands'). What stays refused is counted as 'foreign_commands' (not
    an announced controller) or 'inactive_commands' (an announced one, not active for that
    sample); a sender still unannounced after ARBITRATION_GRACE_S is logged once as a warning.
    The plant and the observer wait for one command at a time and keep one; the recorder keeps
    a whole run's worth.
    """

    COUNTERS: Final = ("foreign_commands", "inactive_commands", "readmitted_commands",
                       "unconfirmed_announcements")

    def __init__(self, node: Node, counters: Counters,
                 on_admitted: Callable[[int, float, float], None],
                 on_change: Callable[[], None] | None = None, keep: int = 1,
                 topic: str | None = topics.CONTROLLER_STATE) -> None:
        """``topic``: the announcements' topic to subscribe to; None: the node already takes
        them (the recorder records them) and hands each to :meth:`on_state`."""
        self._node = node
        self._keep = keep
        self._counters = counters
        self._on_admitted = on_admitted
        self._on_change = on_change
        self.arbiter = CommandArbiter()  # the confirmed states only (lifecycle_check)
        self.claims: dict[str, Announcement] = {}  # each controller's last announcement
        self.check = LifecycleCheck(node, self._checked)
        self.conflict: tuple[str, ...] = ()  # two or more confirmed active at once: a fault
        # sender -> its newest refused (k, u, counter, monotonic arrival time)
        self.refused: dict[str, deque[tuple[int, float, str, float]]] = {}
        self._warned: set[str] = set()
        self._first_refused: dict[str, float] = {}  # sender -> monotonic time, while refused
        if topic is not None:
            node.create_subscription(DiagnosticStatus, topic, self.on_state,
                                     CONTROLLER_STATE_QOS)
        node.create_timer(ARBITRATION_GRACE_S, self._warn_foreign,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def foreign_senders(self) -> tuple[str, ...]:
        """Senders of refused commands that are still not announced controllers."""
        return tuple(sorted(s for s in self.refused if s not in self.arbiter.controllers))

    def _warn_foreign(self) -> None:
        """Warn once of each sender refused for ARBITRATION_GRACE_S and still unannounced: a
        controller's first commands, ahead of its announcement at start, log nothing."""
        now = time.monotonic()
        for sender in self.foreign_senders():
            if sender not in self._warned \
                    and now - self._first_refused[sender] >= ARBITRATION_GRACE_S:
                self._warned.add(sender)
                self._node.get_logger().warning(
                    f"refusing the commands of {sender!r}: not an announced controller on "
                    f"{topics.CONTROLLER_STATE} (a rogue publisher?); counted as "
                    "'foreign_commands'")

    def unconfirmed(self) -> tuple[str, ...]:
        """Announced controllers whose announcement the ROS graph does not confirm (yet): no
        lifecycle node of that name, or one in another state than it claims."""
        return tuple(sorted(n for n, c in self.claims.items()
                            if n not in self.arbiter.controllers
                            or self.arbiter.controllers[n].state != c.state))

    def on_state(self, msg: DiagnosticStatus) -> None:
        """One controller's announcement: a claim, checked against its lifecycle state."""
        values = status_values(msg)
        claim = Announcement(str(msg.name), str(msg.message), announcement_values(values))
        self.claims[claim.node] = claim
        known = self.arbiter.controllers.get(claim.node)
        if known is None or known.state != claim.state:
            self.check.request(claim.node)

    def _checked(self, node: str, state: str) -> None:
        """The lifecycle state of ``node``, from its get_state service."""
        claim = self.claims.get(node)
        known = self.arbiter.controllers.get(node)
        if claim is not None and claim.state != state:
            self._counters.add("unconfirmed_announcements", warn=f"{node} was announced "
                               f"'{claim.state}' on {topics.CONTROLLER_STATE}, but its "
                               f"lifecycle state is '{state}': a forged announcement? The "
                               "lifecycle state counts")
        if known is not None and known.state == state:
            self._update_conflict()
            return
        last = claim.last_answered if claim is not None and claim.state == state else -1
        self._confirmed(Announcement(node, state, last))

    def _update_conflict(self) -> None:
        active = self.arbiter.active()
        settled = not any(self.check.checking(n) for n in active)
        conflict = active if len(active) > 1 and settled else ()
        if conflict == self.conflict or (len(active) > 1 and not settled):
            return
        self.conflict = conflict
        if conflict:
            self._node.get_logger().error(
                f"two controllers are active at once: {', '.join(conflict)}; neither is "
                "followed (the plant applies its fail-safe current)")
        if self._on_change is not None:
            self._on_change()

    def _confirmed(self, announcement: Announcement) -> None:
        """A confirmed lifecycle state: admission from now on, and the refused re-examined."""
        if self.arbiter.announce(announcement):
            active = self.arbiter.active()
            self._node.get_logger().info(
                f"{announcement.node} is {announcement.state} (its lifecycle state); active "
                f"controllers: {', '.join(active) or 'none'}")
            if announcement.state == ACTIVE:  # the others' states may be old: ask again (a
                for other in active:  # killed one never answers, and is no conflict)
                    if other != announcement.node:
                        self.check.request(other)
        self._update_conflict()
        for sender, kept in list(self.refused.items()):
            admitted = [c for c in kept if self.arbiter.admit(sender, c[0]) == ADMITTED]
            if not admitted:
                continue
            del self.refused[sender]
            self._first_refused.pop(sender, None)
            counts = self._counters.counts
            for k, u, counter, received in admitted:
                counts[counter] -= 1  # not refused after all
                self._counters.add("readmitted_commands")
                self._on_admitted(k, u, received)
        if self._on_change is not None:
            self._on_change()

    def admit(self, sender: str, k: int, u: float) -> bool:
        """Whether the command of ``sender`` for sample ``k`` may be used now."""
        verdict = self.arbiter.admit(sender, k)
        if verdict == ADMITTED:
            return True
        new_sender = sender not in self.refused
        if new_sender:
            self._first_refused[sender] = time.monotonic()
        counter = "foreign_commands" if verdict == FOREIGN else "inactive_commands"
        self.refused.setdefault(sender, deque(maxlen=self._keep)).append(
            (k, u, counter, time.monotonic()))
        if verdict == FOREIGN:
            self._counters.add(counter)  # warned about after the grace (_warn_foreign)
        else:
            self._counters.add(counter, warn=f"refused a command for sample {k} from {sender}, "
                               "which is not the active controller")
        if new_sender and self._on_change is not None:
            self._on_change()
        return False


def state_announcement(node: Node, state: str, last_answered: int) -> DiagnosticStatus:
    """A managed controller's announcement of its lifecycle state (hydro_msgs_py.arbitration)."""
    return DiagnosticStatus(
        level=DiagnosticStatus.OK, name=node.get_fully_qualified_name(), message=state,
        hardware_id=topics.VALVE_FRAME,
        values=[KeyValue(key=LAST_ANSWERED_KEY, value=str(last_answered))])



def nonfinite_command_index(msg: Any, Te_ns: int) -> int | None:
    """k of a command message that is well formed but for a non-finite current, else None.

    convert.read_command rejects such a message as a MessageError like any other; the plant and
    the observer must tell it apart, to hold the last good command at that sample.
    """
    try:
        if tuple(msg.name) != COMMAND_NAMES or len(msg.effort) != 1 or msg.position \
                or msg.velocity or math.isfinite(float(msg.effort[0])):
            return None
        return sample_index(msg.header.stamp, Te_ns)
    except (MessageError, TypeError, ValueError):
        return None


# --- entry points --------------------------------------------------------------------------


class StopRequest:
    """SIGINT and SIGTERM as a flag that a steady timer turns into a completed Future.

    A signal handler that raises KeyboardInterrupt while the EventsExecutor is busy running
    callbacks can surface as a pybind11 RuntimeError from inside the executor; a flag never
    does. ``install`` also replaces a SIGINT inherited as ignored (a shell's background job).
    """

    SIGNALS: Final = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signal: int | None = None
        self.done = Future()

    @property
    def requested(self) -> bool:
        return self.signal is not None

    def request(self, signum: int = signal.SIGINT, frame: Any = None) -> None:
        """Ask to stop (the signal handler; callable from anywhere in the main thread)."""
        if self.signal is None:
            self.signal = signum

    def install(self) -> dict[int, Any]:
        """Handle SIGINT and SIGTERM with :meth:`request`; returns the previous handlers."""
        return {sig: signal.signal(sig, self.request) for sig in self.SIGNALS}

    @staticmethod
    def restore(previous: Mapping[int, Any]) -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

    def watch(self, node: Node, period_s: float = 0.05) -> None:
        """Complete :attr:`done` within ``period_s`` of a request, even while the executor
        is busy (a timer is an event like any other)."""

        def check() -> None:
            if self.requested and not self.done.done():
                self.done.set_result(self.signal)

        node.create_timer(period_s, check, clock=Clock(clock_type=ClockType.STEADY_TIME))


def _parent_is_gone() -> bool:
    """Ask Linux to send SIGTERM when the graph runner that started us dies (no orphans);
    True if it is already gone. Only for children of the runner (PARENT_PID_ENV set)."""
    parent = os.environ.get(PARENT_PID_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return False
    return os.getppid() != int(parent)  # the parent died before prctl


def _ros_args_values(args: Sequence[str], flags: tuple[str, ...]) -> list[str]:
    """The values following any of ``flags`` in the ``--ros-args`` parts of a command line."""
    values, in_ros = [], False
    items = list(args)
    for i, a in enumerate(items):
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a in flags and i + 1 < len(items):
            values.append(items[i + 1])
    return values


def ros_args_params_files(args: Sequence[str]) -> list[str]:
    """The ``--params-file`` paths of the ``--ros-args`` parts of a command line."""
    return _ros_args_values(args, ("--params-file",))


ROS_OWN_PARAMETERS: Final = ("use_sim_time", "start_type_description_service")
"""The parameters every rclpy node declares itself."""
RIG_NODE_SPECS: Final = {"hydro_plant": "hydro_plant.node:plant_specs",
                         "hydro_observer": "hydro_observer.node:observer_specs",
                         "hydro_controller": "hydro_controller.node:controller_specs"}
"""The rig's nodes and the functions that list their parameters (imported when asked for)."""


def rig_specs() -> dict[str, list[Spec]]:
    """Node name -> its parameters, for each node of RIG_NODE_SPECS that is installed."""
    import importlib

    specs: dict[str, list[Spec]] = {}
    for node, where in RIG_NODE_SPECS.items():
        module, function = where.split(":")
        try:
            specs[node] = getattr(importlib.import_module(module), function)()
        except ImportError:
            continue
    return specs


def unknown_parameter(where: str, name: str, known: Iterable[str]) -> str:
    """'<where><name>: unknown parameter; did you mean <closest>?' (difflib; no hint when
    nothing is close)."""
    import difflib

    close = difflib.get_close_matches(name, sorted(known), n=1, cutoff=0.6)
    return f"{where}{name}: unknown parameter" + (f"; did you mean {close[0]}?" if close else "")


def _node_fqn(node_name: str, args: Sequence[str]) -> str:
    """The fully qualified name a node started as ``node_name`` takes under the ``-r
    __node:=`` / ``-r __ns:=`` remappings of a command line."""
    name, namespace = node_name, ""
    for rule in _ros_args_values(args, ("-r", "--remap")):
        key, _, value = rule.partition(":=")
        key = key.rpartition(":")[2]  # 'node:__ns' applies to that node: ours, started alone
        if key in ("__node", "__name"):
            name = value
        elif key == "__ns":
            namespace = "/" + value.strip("/") if value.strip("/") else ""
    return f"{namespace}/{name}"


def check_overrides(node_name: str, args: Sequence[str]) -> str | None:
    """What is wrong with the parameters a command line gives the rig's node ``node_name``,
    as one line, or None; checked before the node is created.

    A key of a section that names this node itself must be one it declares; a key of a
    wildcard section ('/**') and a ``-p`` name must be one this node or another node of the rig
    declares (a parameter file is shared by the rig's nodes, and each takes its own).
    """
    from hydro_msgs_py.scenario import ScenarioError, load_params_file, matches

    specs = rig_specs()
    if node_name not in specs:
        return None
    fqn = _node_fqn(node_name, args)
    own = set(ROS_OWN_PARAMETERS) | {s.name for s in specs[node_name]}
    shared = own.union(*({s.name for s in node} for node in specs.values()))
    for path in ros_args_params_files(args):
        try:
            sections = load_params_file(path)
        except ScenarioError as exc:
            return str(exc)
        for pattern, params in sections.items():
            if matches(pattern, fqn):
                known = shared if "*" in pattern else own
                for key in params:
                    if key not in known:
                        return unknown_parameter(f"{path}: {pattern} ", key, known)
    for item in _ros_args_values(args, ("-p", "--param")):
        name = item.partition(":=")[0]
        if name not in shared:
            return unknown_parameter("-p ", name, shared)
    return None


def _one_line(text: str) -> str:
    text = re.sub(r", at /\S+:\d+", "", " ".join(str(text).split()))
    return text.removeprefix("failed to initialize rcl: ")


def run_node_main(
    node_name: str,
    make_node: Callable[[], Node],
    args: Sequence[str] | None,
    errors: tuple[type[Exception], ...],
) -> int:
    """The body of every node's ``main``: init, build, spin, clean exit; returns the exit code.

    0: the node finished (a node with a ``finished`` Future returns when it is done; others
    spin until SIGINT/SIGTERM or an external shutdown). 2: a bad parameter or argument, as one
    line on stderr, no traceback. A node may set ``exit_code`` (the plant: 1 when it diverged).
    """
    from hydro_msgs_py.scenario import ScenarioError, load_params_file

    argv = list(sys.argv if args is None else args)
    stop = StopRequest()
    stop.install()
    for path in ros_args_params_files(argv):
        try:
            load_params_file(path)
        except ScenarioError as exc:
            print(f"{node_name}: {_one_line(str(exc))}", file=sys.stderr)
            return 2
    unknown = check_overrides(node_name, argv)
    if unknown is not None:
        print(f"{node_name}: {_one_line(unknown)}", file=sys.stderr)
        return 2
    try:
        # rclpy's own handlers would shut the context down under our feet: ours stop cleanly
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - RCLError: bad --ros-args
        print(f"{node_name}: cannot parse the ROS arguments: {_one_line(str(exc))}",
              file=sys.stderr)
        return 2
    node: Node | None = None
    rejected: tuple[type[Exception], ...] = (ParameterValueError, *errors)
    try:
        if _parent_is_gone():
            return 0
        try:
            node = make_node()
        except rejected as exc:
            print(f"{node_name}: {_one_line(str(exc))}", file=sys.stderr)
            return 2
        executor = EventsExecutor()
        executor.add_node(node)
        stop.watch(node)
        done = stop.done
        finished: Future | None = getattr(node, "finished", None)
        if finished is not None:
            finished.add_done_callback(lambda _: done.done() or done.set_result(None))
        while rclpy.ok() and not done.done():
            # EventsExecutor.spin() without a timeout does not return on a signal.
            executor.spin_until_future_complete(done, timeout_sec=0.1)
        if stop.requested:
            return 0
        flush = getattr(node, "flush", None)
        if flush is not None and rclpy.ok():
            flush()
        return int(getattr(node, "exit_code", 0))
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


class RigNode(Node):
    """A hydro-rig node: the constructor every node shares (rclpy's arguments, explicit
    declarations only), then the subclass's `_setup` and `_after_setup`; a failed setup
    destroys the node."""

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

    # The rig's topics are relative names under the node's namespace (topics.relative): the
    # nodes spell them as in hydro_msgs_py.topics, and `-r __ns:=/rig1` moves them all.
    def create_publisher(self, msg_type: Any, topic: str, *args: Any, **kwargs: Any) -> Any:
        return super().create_publisher(msg_type, topics.relative(topic), *args, **kwargs)

    def create_subscription(self, msg_type: Any, topic: str, *args: Any, **kwargs: Any) -> Any:
        return super().create_subscription(msg_type, topics.relative(topic), *args, **kwargs)

    def get_publishers_info_by_topic(self, topic_name: str, no_mangle: bool = False) -> Any:
        return super().get_publishers_info_by_topic(topics.relative(topic_name), no_mangle)

    def _setup(self) -> None:
        raise NotImplementedError

    def _after_setup(self) -> None:
        """Once the node is built (a managed node starts its state machine here)."""
