"""Physical parameters of the electrohydraulic servo, Section 2 of the paper, and their checks.

Every field may be a float or a numpy array (one value per run of a batch). A bad value raises
the contract's ParameterError (docs/safety.md, "Plausibility bounds, at start and live").
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any, cast

import numpy as np

# the contract's parameter checks and value types, which the cores import from here
from hydro_msgs_py.parameters import Array as Array
from hydro_msgs_py.parameters import ParameterError, require_nonnegative, require_positive
from hydro_msgs_py.parameters import Scalar as Scalar
from hydro_msgs_py.parameters import as_scalar as as_scalar

PLAUSIBLE = 1e6
"""How many times its reference value a model parameter or a gain may be."""


def require_plausible(name: str, value: Scalar, reference: float, of: str) -> None:
    """Refuse a value beyond PLAUSIBLE times its reference.

    Args:
        name: the parameter's name, for the error.
        value: the value, positive (checked before).
        reference: the reference value.
        of: whose reference that is, for the message ("the paper's").

    Raises:
        ParameterError: the value (any element, for a batch) is above PLAUSIBLE * reference.
    """
    limit = PLAUSIBLE * reference
    if not np.all(np.asarray(value) <= limit):
        raise ParameterError(name, value, f"a finite number in (0, {limit:g}] "
                             f"({PLAUSIBLE:g} times {of} {reference:g})")


@dataclass(frozen=True)
class ServoParams:
    """Nominal plant parameters of eqs. (1)-(3), SI units, defaults from Section 2.

    The plant adds the stiffness uncertainty dk_l to k_l; the controller and the observer only
    know these nominal values. Each may be up to ``PLAUSIBLE`` times the paper's: a servo
    another million times larger is not one (and the gain conditions' products of such values,
    4BS^2/V_t among them, overflow a float).
    """

    B: Scalar = 2.2e9  # effective bulk modulus [Pa]
    Ps: Scalar = 300e5  # supply pressure [Pa]
    Pr: Scalar = 1e5  # return pressure [Pa]
    m: Scalar = 20.0  # rod mass [kg]
    m0: Scalar = 50.0  # load mass [kg]
    S: Scalar = 1.5e-3  # piston area [m^2]
    Vt: Scalar = 9e-4  # total cylinder volume [m^3]
    b: Scalar = 590.0  # viscous friction [kg/s]
    kl: Scalar = 125000.0  # nominal spring stiffness k_l [N/m]
    k: Scalar = 3.62e-5  # valve flow gain [m^3 s^-1 A^-1 Pa^-1/2]
    alpha: Scalar = 4.1816e-12  # leakage coefficient [m^3 s^-1 Pa^-1]
    gamma: Scalar = 8571.0  # leakage shape constant [1/A]

    def __post_init__(self) -> None:
        for f in fields(self):
            name = f"model.{f.name}"
            value = getattr(self, f.name)
            checked = require_positive(name, value)
            require_plausible(name, checked, float(cast(float, f.default)), "the paper's")
            object.__setattr__(self, f.name, checked)
        if not np.all(np.asarray(self.Ps) > np.asarray(self.Pr)):
            raise ParameterError("model.Ps", self.Ps, f"> model.Pr = {self.Pr}")

    @cached_property
    def mt(self) -> Scalar:
        """Total moving mass m_t = m + m0."""
        return self.m + self.m0

    @cached_property
    def Pd(self) -> Scalar:
        """Pressure drop available to the valve, P_d = P_s - P_r."""
        return self.Ps - self.Pr

    @cached_property
    def hydraulic_gain(self) -> Scalar:
        """The factor 4B/V_t of eq. (1) [Pa/m^3]."""
        return 4.0 * self.B / self.Vt

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> ServoParams:
        """Build from flattened ROS parameters.

        Args:
            params: flat parameters; those named 'model.<field>' are read, missing ones keep the
                paper's values.

        Returns:
            The parameters.

        Raises:
            ParameterError: an unknown 'model.' name, a value that is not positive or not
                plausible, or P_s <= P_r.
        """
        names = {f.name for f in fields(cls)}
        unknown = sorted(
            key for key in params if key.startswith("model.") and key[6:] not in names
        )
        if unknown:
            raise ParameterError(unknown[0], params[unknown[0]], f"one of model.{sorted(names)}")
        return cls(**{key[6:]: value for key, value in params.items() if key.startswith("model.")})


@dataclass(frozen=True)
class DesignBounds:
    """The bounds the paper's gain conditions are stated for: |d| <= d_max, |dk_l| <= dk_max,
    |x3| <= x3_max, |x2| <= v_max. Defaults: the paper's scenario (d = 0.1, dk_l = 25000,
    x3ref = 0.2) with a 25 % margin on the position and 1 m/s on the velocity.
    """

    d_max: float = 0.1
    dk_max: float = 25000.0
    x3_max: float = 0.25
    v_max: float = 1.0

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> DesignBounds:
        """Build from flattened ROS parameters.

        Args:
            params: flat parameters; 'bounds.d_max', ... are read, missing ones keep the defaults.

        Returns:
            The bounds.

        Raises:
            ParameterError: a bound that is not a finite number >= 0.
        """
        values = {f.name: float(require_nonnegative(f"bounds.{f.name}",
                                                    params.get(f"bounds.{f.name}", f.default)))
                  for f in fields(cls)}
        return cls(**values)


@dataclass(frozen=True)
class GainCondition:
    """One of the paper's gain conditions, evaluated: holds when lhs > rhs."""

    equation: str
    statement: str
    lhs: float
    rhs: float

    @property
    def margin(self) -> float:
        """lhs - rhs: positive when the condition holds."""
        return self.lhs - self.rhs

    @property
    def holds(self) -> bool:
        return self.margin > 0.0

    def describe(self) -> str:
        """One line for a log: the equation, the statement and the margin.

        Returns:
            'EQUATION STATEMENT: LHS > RHS holds|VIOLATED (margin M)'.
        """
        verdict = "holds" if self.holds else "VIOLATED"
        return (f"{self.equation} {self.statement}: {self.lhs:.6g} > {self.rhs:.6g} {verdict} "
                f"(margin {self.margin:+.3g})")
