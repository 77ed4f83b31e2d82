"""Declared parameters: a node's Spec table as ROS 2 parameters with descriptors (type,
description, range, read_only), declared explicitly as demo_nodes_py does, so a params file may
hold every node's parameters and each node takes only its own. A bad value raises the contract's
ParameterError (docs/interfaces.md, "Parameters").
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Final, cast

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from hydro_msgs_py.parameters import ParameterError

POSITIVE: Final = "a finite number > 0"
NONNEGATIVE: Final = "a finite number >= 0"
FINITE: Final = "a finite number"
INF: Final = math.inf
RUN_LOCKED: Final = " (read-only while the run is live)"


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


def _number(bound: float) -> str:
    return f"{bound:g}" if isinstance(bound, float) else str(bound)


def allowed_text(kind: Parameter.Type, low: float | None = None, high: float | None = None,
                 low_open: bool = False, choices: tuple[str, ...] = ()) -> str:
    """The prose of the one-line error, from the bounds: 'a finite number > 0', 'a finite
    number >= 0', 'an integer in [1, 1000]', "one of ['lockstep', 'realtime']"; '' where the
    type alone says it (a bool, a string without choices, an array)."""
    if choices:
        return f"one of {list(choices)}"
    noun = {Parameter.Type.DOUBLE: "a finite number", Parameter.Type.INTEGER: "an integer"}
    if kind not in noun:
        return ""
    if low is not None and high is not None:
        return f"{noun[kind]} in {'(' if low_open else '['}{_number(low)}, {_number(high)}]"
    if low is not None:
        return f"{noun[kind]} {'>' if low_open else '>='} {_number(low)}"
    if high is not None:
        return f"{noun[kind]} <= {_number(high)}"
    return noun[kind]


@dataclass(frozen=True)
class Spec:
    """One declared parameter: ``default`` is a value, or a Parameter.Type for 'no default'.

    ``low``/``high``: an inclusive range put into the descriptor (rclpy checks it);
    ``run_locked``: settable before the run starts, read-only while it runs (a safety
    setting; :class:`hydro_node_common.live_parameters.LiveParameters` refuses the change);
    ``low_open``: ``low`` itself is refused too (> low; a descriptor's range is closed, so the
    core refuses it); ``choices``: the allowed strings of a string parameter. ``allowed``, the
    text of the one-line error, is derived from them (:func:`allowed_text`); write it only for
    what bounds cannot say (a bound relative to another parameter, an array's layout).
    """

    name: str
    default: Any
    description: str
    allowed: str = ""
    read_only: bool = False
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    low_open: bool = False
    run_locked: bool = False

    def __post_init__(self) -> None:
        if not self.allowed:
            derived = allowed_text(self.type, self.low, self.high, self.low_open, self.choices)
            object.__setattr__(self, "allowed", derived)

    @property
    def type(self) -> Parameter.Type:
        if isinstance(self.default, Parameter.Type):
            return self.default
        return cast(Parameter.Type, Parameter.Type.from_parameter_value(self.default))

    def descriptor(self) -> ParameterDescriptor:
        description = self.description + (RUN_LOCKED if self.run_locked else "")
        d = ParameterDescriptor(
            description=description, read_only=self.read_only, type=self.type.value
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
            raise ParameterError(self.name, value, f"one of {list(self.choices)}")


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

    Raises ParameterError (one line) for a params-file or ``-p`` value of the wrong type,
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
            raise ParameterError(
                spec.name, _override(node, spec.name),
                f"{spec.allowed}, as {TYPE_WORDS.get(spec.type, spec.type.name)}"
                if spec.allowed else TYPE_WORDS.get(spec.type, spec.type.name),
            ) from None
        except InvalidParameterValueException:
            raise ParameterError(
                spec.name, _override(node, spec.name), spec.allowed or "a value in range"
            ) from None
        if param.type_ == Parameter.Type.NOT_SET:
            continue
        value = plain(param.value)
        spec.check(value)
        values[spec.name] = value
    return values


def resolved_parameters(node: Node) -> dict[str, Any]:
    """Every parameter of ``node`` that has a value, as plain Python values."""
    # get_parameters_by_prefix returns Parameter objects (its annotation says values)
    params = cast(dict[str, Parameter], node.get_parameters_by_prefix(""))
    return {
        name: plain(p.value)
        for name, p in sorted(params.items())
        if p.type_ != Parameter.Type.NOT_SET
    }
