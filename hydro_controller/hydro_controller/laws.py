"""The paper's four sliding-mode position controllers as pure functions of a state estimate.

Each law is a frozen dataclass of gains and the nominal model, without internal state; its
formulas are module-level functions, compiled by hydro_controller.compiled (docs/design.md).
``u_max`` > 0 limits the law's own command (docs/errata.md, E16).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any, Protocol

from hydro_controller.valve import invert_valve, limit_command
from hydro_plant.limits import stroke
from hydro_plant.model import Guard, components
from hydro_plant.numeric import sign, tanh
from hydro_plant.params import (
    Array,
    ParameterError,
    Scalar,
    ServoParams,
    as_scalar,
    require_nonnegative,
    require_plausible,
    require_positive,
)

VARIANTS = ("linear_smc", "second_order_smc", "nested_smc", "nested_smc_tanh")
STATE_SOURCES = ("observer", "full_state")
Switch = Callable[[Scalar], Scalar]


class Controller(Protocol):
    """What a node or the direct engine needs from a law."""

    @property
    def servo(self) -> ServoParams: ...

    @property
    def x3_ref(self) -> float: ...

    def command(self, xhat: Array, y: Scalar) -> tuple[Scalar, Guard]:
        """Valve current u [A] (a float for one run) and whether the root guard acted.

        Args:
            xhat: The state (estimate) (x1 [Pa], x2 [m/s], x3 [m]), shape (3,) or (..., 3).
            y: The measured position [m].

        Returns:
            u [A] and the guard (arrays over a batch).
        """
        ...


@dataclass(frozen=True)
class LinearSMC:
    """First-order SMC on the linear surface, eqs. (4)-(10), poles placed by (7)."""

    servo: ServoParams
    x3_ref: float
    lam: float = 50.0
    W: float = 3.5e6
    u_max: float = 0.0

    @property
    def C2(self) -> Scalar:
        """C2 = 2 lambda m_t - b, eq. (7)."""
        return 2.0 * self.lam * self.servo.mt - self.servo.b

    @property
    def C3(self) -> Scalar:
        """C3 = lambda^2 m_t - k_l, eq. (7)."""
        return self.lam**2 * self.servo.mt - self.servo.kl

    def surface(self, xhat: Array) -> Scalar:
        """sigma(x) = S x1 + C2 x2 + C3 (x3 - x3ref) - k_l x3ref, eq. (5).

        Args:
            xhat: The state (estimate) (x1 [Pa], x2 [m/s], x3 [m]), shape (3,) or (..., 3).

        Returns:
            sigma [N].
        """
        return linear_surface(self, *components(xhat))

    def command(self, xhat: Array, y: Scalar) -> tuple[Scalar, Guard]:
        """u from (9) with N(x) of eq. (10).

        Args:
            xhat: the state used for feedback [x1, x2, x3].
            y: the measured position [m] (unused by this law).

        Returns:
            (u [A], whether the root guard acted).
        """
        return linear_command(self, *components(xhat))


def linear_surface(g: Any, x1: Scalar, x2: Scalar, x3: Scalar) -> Scalar:
    """LinearSMC.surface on the components; g is the law (or its compiled image).

    Args:
        g: The law or its compiled image.
        x1: The pressure difference (estimate) [Pa].
        x2: The velocity (estimate) [m/s].
        x3: The position (estimate) [m].

    Returns:
        sigma [N].
    """
    p, r = g.servo, g.x3_ref
    sigma: Scalar = p.S * x1 + g.C2 * x2 + g.C3 * (x3 - r) - p.kl * r
    return sigma


def linear_command(g: Any, x1: Scalar, x2: Scalar, x3: Scalar) -> tuple[Scalar, Guard]:
    """LinearSMC.command on the components: u from (9) with N(x) of eq. (10).

    Args:
        g: The law or its compiled image.
        x1: The pressure difference (estimate) [Pa].
        x2: The velocity (estimate) [m/s].
        x3: The position (estimate) [m].

    Returns:
        The valve current u [A], limited to +-u_max, and whether the root guard acted.
    """
    p = g.servo
    n = (
        -g.W * sign(linear_surface(g, x1, x2, x3))
        - g.C2 / p.mt * (p.S * x1 - p.b * x2 - p.kl * x3)
        - g.C3 * x2
        + 4.0 * p.B * p.S**2 / p.Vt * x2
    )
    u, guarded = invert_valve(n, x1, p)
    return limit_command(u, g.u_max), guarded


@dataclass(frozen=True)
class SecondOrderSMC:
    """Second-order SMC on sigma_h = h (x3 - x3ref) + x2, eqs. (14)-(22)."""

    servo: ServoParams
    x3_ref: float
    lam: float = 50.0
    h: float = 100.0
    W1: float = 5.0e4
    W2: float = 2.5e3
    u_max: float = 0.0

    @property
    def K1(self) -> float:
        """K1 = lambda^2, eq. (22)."""
        return self.lam**2

    @property
    def K2(self) -> float:
        """K2 = 2 lambda, eq. (22)."""
        return 2.0 * self.lam

    def sliding_variables(self, xhat: Array) -> tuple[Scalar, Scalar]:
        """z1 = sigma_h (14) and z2 = its nominal time derivative (d and dk_l unknown).

        Args:
            xhat: The state (estimate) (x1 [Pa], x2 [m/s], x3 [m]), shape (3,) or (..., 3).

        Returns:
            z1 [m/s] and z2 [m/s^2].
        """
        return second_order_sliding(self, *components(xhat))

    def drift(self, xhat: Array) -> Scalar:
        """a1(x, t) of eq. (16): the known part of the second derivative of sigma_h.

        Args:
            xhat: The state (estimate) (x1 [Pa], x2 [m/s], x3 [m]), shape (3,) or (..., 3).

        Returns:
            a1 [m/s^3].
        """
        return second_order_drift(self, *components(xhat))

    def command(self, xhat: Array, y: Scalar) -> tuple[Scalar, Guard]:
        """u of eq. (19): a2 u = -a1 - K1 z1 - K2 z2 - W1 sign z1 - W2 sign z2.

        a2 = 4BSk sqrt(P_d -+ x1) / (m_t V_t), so u = m_t (...) / ((4BSk/V_t) sqrt(...)).

        Args:
            xhat: the state used for feedback [x1, x2, x3].
            y: the measured position [m] (unused by this law).

        Returns:
            (u [A], whether the root guard acted).
        """
        return second_order_command(self, *components(xhat))


def second_order_sliding(g: Any, x1: Scalar, x2: Scalar, x3: Scalar) -> tuple[Scalar, Scalar]:
    """SecondOrderSMC.sliding_variables on the components.

    Args:
        g: The law or its compiled image.
        x1: The pressure difference (estimate) [Pa].
        x2: The velocity (estimate) [m/s].
        x3: The position (estimate) [m].

    Returns:
        z1 [m/s] and z2 [m/s^2].
    """
    p = g.servo
    z1 = g.h * (x3 - g.x3_ref) + x2
    z2 = g.h * x2 + (p.S * x1 - p.b * x2 - p.kl * x3) / p.mt
    return z1, z2


def second_order_drift(g: Any, x1: Scalar, x2: Scalar, x3: Scalar) -> Scalar:
    """SecondOrderSMC.drift on the components: a1(x, t) of eq. (16).

    Args:
        g: The law or its compiled image.
        x1: The pressure difference (estimate) [Pa].
        x2: The velocity (estimate) [m/s].
        x3: The position (estimate) [m].

    Returns:
        a1 [m/s^3].
    """
    p = g.servo
    a1: Scalar = (
        -4.0 * p.B * p.S / (p.mt * p.Vt) * (p.alpha * x1 + p.S * x2)
        + (g.h / p.mt - p.b / p.mt**2) * (p.S * x1 - p.b * x2 - p.kl * x3)
        - p.kl / p.mt * x2
    )
    return a1


def second_order_command(g: Any, x1: Scalar, x2: Scalar, x3: Scalar) -> tuple[Scalar, Guard]:
    """SecondOrderSMC.command on the components: u of eq. (19).

    Args:
        g: The law or its compiled image.
        x1: The pressure difference (estimate) [Pa].
        x2: The velocity (estimate) [m/s].
        x3: The position (estimate) [m].

    Returns:
        The valve current u [A], limited to +-u_max, and whether the root guard acted.
    """
    z1, z2 = second_order_sliding(g, x1, x2, x3)
    v = (
        -second_order_drift(g, x1, x2, x3)
        - g.K1 * z1
        - g.K2 * z2
        - g.W1 * sign(z1)
        - g.W2 * sign(z2)
    )
    u, guarded = invert_valve(g.servo.mt * v, x1, g.servo)
    return limit_command(u, g.u_max), guarded


@dataclass(frozen=True)
class NestedSMC:
    """Backstepping SMC on the nonlinear surface, eqs. (28)-(36); with `switch` = tanh(mu .)
    it is the smoothed variant of Section 3 (Figure 5).

    The Dirac terms of (32)-(35) (derivatives of sign) are taken as zero, as the paper does;
    W4 in (35) is W3 (docs/errata.md, E4).
    """

    servo: ServoParams
    x3_ref: float
    W: float = 3.0e6
    W1: float = 100.0
    W2: float = 0.15
    W3: float = 20.0
    mu_e: float = 0.0  # 0: sign(); > 0: tanh(mu_e e), [1/m]
    mu_sigma1: float = 0.0  # tanh slope for sigma_1 [s/m]
    mu_sigma: float = 0.0  # tanh slope for sigma [1/N]
    u_max: float = 0.0  # the valve's rating [A]; 0: no limit

    def _switch(self, mu: float, s: Scalar) -> Scalar:
        return switch(mu, s)

    def sigma1(self, xhat: Array, y: Scalar) -> Scalar:
        """sigma_1 = x2 + W3 (x3 - x3ref) + W2 sign(x3 - x3ref), eqs. (31) and (45).

        The position is the measured y, as in (45); with full-state feedback y = x3.

        Args:
            xhat: The state (estimate) (x1 [Pa], x2 [m/s], x3 [m]), shape (3,) or (..., 3).
            y: The measured position [m].

        Returns:
            sigma_1 [m/s].
        """
        return nested_sigma1(self, components(xhat)[1], y)

    def surface(self, xhat: Array, y: Scalar) -> Scalar:
        """sigma = S x1 + (m_t W3 - b) x2 - k_l x3 + m_t W1 sign(sigma_1), eqs. (33) and (50).

        Args:
            xhat: The state (estimate) (x1 [Pa], x2 [m/s], x3 [m]), shape (3,) or (..., 3).
            y: The measured position [m].

        Returns:
            sigma [N].
        """
        return nested_surface(self, *components(xhat), y)

    def command(self, xhat: Array, y: Scalar) -> tuple[Scalar, Guard]:
        """u from (34) with N_d(x) of eq. (35), W4 = W3, the delta(sigma_1) term zero.

        Args:
            xhat: the state used for feedback [x1, x2, x3].
            y: the measured position [m], used by sigma_1 (45).

        Returns:
            (u [A], whether the root guard acted).
        """
        return nested_command(self, *components(xhat), y)


def switch(mu: float, s: Scalar) -> Scalar:
    """sign(s) when mu is 0, else tanh(mu s): NestedSMC's switching function.

    Args:
        mu: The slope of the tanh, 0 for sign.
        s: The switched variable.

    Returns:
        A value in [-1, 1], of the kind of ``s``.
    """
    return sign(s) if mu == 0.0 else tanh(mu * s)


def nested_sigma1(g: Any, x2: Scalar, y: Scalar) -> Scalar:
    """NestedSMC.sigma1 on the components.

    Args:
        g: The law or its compiled image.
        x2: The velocity (estimate) [m/s].
        y: The measured position [m].

    Returns:
        sigma_1 [m/s].
    """
    e = y - g.x3_ref
    sigma: Scalar = x2 + g.W3 * e + g.W2 * switch(g.mu_e, e)
    return sigma


def nested_surface(g: Any, x1: Scalar, x2: Scalar, x3: Scalar, y: Scalar) -> Scalar:
    """NestedSMC.surface on the components.

    Args:
        g: The law or its compiled image.
        x1: The pressure difference (estimate) [Pa].
        x2: The velocity (estimate) [m/s].
        x3: The position (estimate) [m].
        y: The measured position [m].

    Returns:
        sigma [N].
    """
    p = g.servo
    s1 = switch(g.mu_sigma1, nested_sigma1(g, x2, y))
    sigma: Scalar = p.S * x1 + (p.mt * g.W3 - p.b) * x2 - p.kl * x3 + p.mt * g.W1 * s1
    return sigma


def nested_command(
    g: Any, x1: Scalar, x2: Scalar, x3: Scalar, y: Scalar
) -> tuple[Scalar, Guard]:
    """NestedSMC.command on the components: u from (34) with N_d(x) of eq. (35).

    Args:
        g: The law or its compiled image.
        x1: The pressure difference (estimate) [Pa].
        x2: The velocity (estimate) [m/s].
        x3: The position (estimate) [m].
        y: The measured position [m].

    Returns:
        The valve current u [A], limited to +-u_max, and whether the root guard acted.
    """
    p = g.servo
    n = (
        -g.W * switch(g.mu_sigma, nested_surface(g, x1, x2, x3, y))
        + (4.0 * p.B * p.S * p.alpha / p.Vt + p.b * p.S / p.mt - p.S * g.W3) * x1
        + (4.0 * p.B * p.S**2 / p.Vt - p.b**2 / p.mt + p.kl + p.b * g.W3) * x2
        + (p.kl * g.W3 - p.b * p.kl / p.mt) * x3
    )
    u, guarded = invert_valve(n, x1, p)
    return limit_command(u, g.u_max), guarded


GAIN_NAMES: dict[str, tuple[str, ...]] = {
    "linear_smc": ("lambda", "W"),
    "second_order_smc": ("lambda", "h", "W1", "W2"),
    "nested_smc": ("W", "W1", "W2", "W3"),
    "nested_smc_tanh": ("W", "W1", "W2", "W3", "mu_e", "mu_sigma1", "mu_sigma"),
}
DEFAULT_TANH_SLOPES = {"mu_e": 2000.0, "mu_sigma1": 50.0, "mu_sigma": 0.01}


def state_source(params: Mapping[str, Any]) -> str:
    """The controller's ``state_source``.

    Args:
        params: flat parameters.

    Returns:
        'observer' (the estimates, (45) and (50); the default) or 'full_state'.

    Raises:
        ParameterError: any other value.
    """
    source = params.get("state_source", "observer")
    if source not in STATE_SOURCES:
        raise ParameterError("state_source", source, f"one of {list(STATE_SOURCES)}")
    return str(source)


def make_controller(params: Mapping[str, Any]) -> LinearSMC | SecondOrderSMC | NestedSMC:
    """Build the law named by 'variant' from flattened controller parameters.

    Gains are read from '<variant>.<gain>'; missing gains keep the defaults (the paper's where
    it gives them: lambda = 50, h = 100).

    Args:
        params: flat parameters: variant, x3_ref, u_max, model.*, '<variant>.<gain>'.

    Returns:
        The law.

    Raises:
        ParameterError: an unknown variant or gain, x3_ref beyond the stroke, or a gain that is
            not a finite number > 0 or not plausible.
    """
    variant = params.get("variant", "nested_smc")
    if variant not in VARIANTS:
        raise ParameterError("variant", variant, f"one of {list(VARIANTS)}")
    servo = ServoParams.from_params(params)
    x3_ref = float(as_scalar("x3_ref", params.get("x3_ref", 0.2)))
    half = float(stroke(servo))
    if abs(x3_ref) > half:  # at start and live: the law would drive the rod into a stop
        raise ParameterError("x3_ref", x3_ref, "a position within the stroke, |x3_ref| <= "
                             f"V_t/(2 S) = {half:g} m")
    gains: dict[str, float] = {}
    for gain in GAIN_NAMES[variant]:
        key = f"{variant}.{gain}"
        if key in params:
            check = as_scalar if gain.startswith("mu") else require_positive
            gains[gain] = float(check(key, params[key]))
            if gain.startswith("mu") and gains[gain] <= 0.0:
                raise ParameterError(key, params[key], "a finite number > 0")
    unknown = sorted(k for k in params if k.startswith(f"{variant}.")
                     and k.split(".", 1)[1] not in GAIN_NAMES[variant])
    if unknown:
        raise ParameterError(unknown[0], params[unknown[0]],
                             f"a gain of {variant}: {list(GAIN_NAMES[variant])}")
    if "lambda" in gains:
        gains["lam"] = gains.pop("lambda")
    law: type[LinearSMC | SecondOrderSMC | NestedSMC] = {
        "linear_smc": LinearSMC, "second_order_smc": SecondOrderSMC}.get(variant, NestedSMC)
    _plausible_gains(variant, law, gains)
    gains["u_max"] = float(require_nonnegative("u_max", params.get("u_max", 0.0)))
    if variant == "nested_smc_tanh":
        gains = {**DEFAULT_TANH_SLOPES, **gains}
    return law(servo, x3_ref, **gains)


def _plausible_gains(variant: str, law: type, gains: Mapping[str, float]) -> None:
    """Each gain at most PLAUSIBLE times its default, as the model's parameters: beyond, the
    laws' products (lambda^2 m_t in (7), for one) overflow a float."""
    defaults: dict[str, Any] = {**{f.name: f.default for f in fields(law)},
                                **DEFAULT_TANH_SLOPES}
    for gain, value in gains.items():
        name = f"{variant}.{'lambda' if gain == 'lam' else gain}"
        require_plausible(name, value, float(defaults[gain]), "the default")
