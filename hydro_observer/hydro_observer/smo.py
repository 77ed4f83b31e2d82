"""The step-by-step sliding-mode observer of eqs. (37)-(40).

Observer state z = [z1, z2, z3] (last axis; leading axes are runs); it sees only y = x3 and u,
and gives the controller z~ = [z~1, z~2, z3] of eq. (40) (docs/errata.md, E8). The formulas are
module-level functions, compiled by hydro_observer.compiled (docs/design.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hydro_plant.model import Guard, components, leakage_flow, pack, valve_root
from hydro_plant.numeric import negative_part_clamped, sign, sqrt, tanh
from hydro_plant.params import (
    Array,
    ParameterError,
    Scalar,
    ServoParams,
    require_nonnegative,
    require_positive,
)

VALVE_BLEND_MAX = 0.01
"""The widest band of the valve model's blend [A]: the rating of a valve of this class."""


@dataclass(frozen=True)
class ObserverState:
    """What the observer carries from sample to sample: z and the filtered injection sign."""

    z: Array
    s_filtered: Scalar


@dataclass(frozen=True)
class SlidingModeObserver:
    """Eqs. (37)-(40), integrated by forward Euler at the sample period T_e (a digital observer).

    Three completions of the printed equations, all off (0) in the literal reading
    (docs/errata.md, E9, E10 and E18):
    - `gate_tolerance` [m] > 0: the step-by-step gating of [36, 37]. The injections of z-bar1 and
      z-bar2 act only once the first step slides, |x3 - z3| <= gate_tolerance; before that the
      observer runs open loop but for L3 sign(x3 - z3) in (39).
    - `output_filter_tau` [s] > 0: the estimate z~ handed to the controller uses a first-order
      low-pass of sign(x3 - z3), its equivalent value of (43)-(44), instead of the raw +/-L3
      switching. The observer's own dynamics keep the raw sign.
    - `phi1`, `phi2`, `phi3` > 0: boundary layers of the three injections, sign(s) -> tanh(s/phi)
      (phi3 [m] for e3 in (39), phi2 [m/s] for z-bar2 - z2 in (38), phi1 [Pa] for z-bar1 - z1
      in (37)), as the paper smooths the controller for Figure 5. At rest every injection then
      settles at its equivalent value and z~ is constant: z~2 - x2 = d (44) and
      z~1 - x1 = (b d - dk_l x3)/S (49) hold exactly, whatever the phi. Forward Euler needs
      L_i T_e / phi_i < 2 for each.
    """

    servo: ServoParams = field(default_factory=ServoParams)
    L1: float = 1000.0
    L2: float = 100.0
    L3: float = 1.0
    gate_tolerance: float = 0.0
    output_filter_tau: float = 0.0
    phi1: float = 0.0
    phi2: float = 0.0
    phi3: float = 0.0
    valve_blend: float = 0.0

    def gate(self, e3: Scalar) -> Scalar:
        """E = 1 where the first step slides (or always, when gate_tolerance is 0).

        Args:
            e3: The output error y - z3 [m].

        Returns:
            1.0 or 0.0 (an array of them for an array).
        """
        return smo_gate(self, e3)

    def switch3(self, e3: Scalar) -> Scalar:
        """The injection of (39): sign(e3), or tanh(e3/phi3) in its boundary layer.

        Args:
            e3: The output error y - z3 [m].

        Returns:
            s3 in [-1, 1].
        """
        return smo_switch3(self, e3)

    def corrected(self, z: Array, y: Scalar, s3: Scalar) -> tuple[Scalar, Scalar, Scalar]:
        """z-bar1 and z-bar2 of eq. (40) for a given injection s3 (raw, filtered or tanh), and
        the injection s2 of (38).

        s2 = sign(z-bar2 - z2) = sign(E L3 s3) = E s3 for a raw sign and L3 > 0; for the filtered
        sign the same expression is its equivalent value; with phi2 > 0 it is
        tanh((z-bar2 - z2)/phi2).

        Args:
            z: The observer state (z1 [Pa], z2 [m/s], z3 [m]), shape (3,) or (..., 3).
            y: The measured position [m].
            s3: The injection of (39), in [-1, 1].

        Returns:
            z-bar1 [Pa], z-bar2 [m/s] and s2 in [-1, 1].
        """
        return smo_corrected(self, *components(z), y, s3)

    def derivative(self, z: Array, u: Scalar, y: Scalar) -> tuple[Array, Guard]:
        """Right-hand side of (37)-(39), and where the square-root guard acted.

        Args:
            z: The observer state (z1 [Pa], z2 [m/s], z3 [m]), shape (3,) or (..., 3).
            u: The valve current applied [A].
            y: The measured position [m].

        Returns:
            dz/dt (dz1 [Pa/s], dz2 [m/s^2], dz3 [m/s]) in the shape of ``z``, and the guard.
        """
        dz1, dz2, dz3, guarded = smo_rates(self, *components(z), u, y)
        return pack(dz1, dz2, dz3), guarded

    def start(self, z0: Array) -> ObserverState:
        """The state at sample 0.

        Args:
            z0: the initial estimate [z1 Pa, z2 m/s, z3 m] (z[..., 3] for a batch).

        Returns:
            The observer's state, the output filter at 0.
        """
        z0 = np.asarray(z0, dtype=np.float64)
        return ObserverState(z0, 0.0 if z0.ndim == 1 else np.zeros(z0.shape[:-1]))

    def advance(
        self, state: ObserverState, u: Scalar, y: Scalar, te: float
    ) -> tuple[ObserverState, Guard]:
        """From sample k to k+1 with u_k and y_k held over T_e (forward Euler).

        Args:
            state: the state at k.
            u: the valve current u_k [A].
            y: the measured position y_k [m].
            te: the sample period [s].

        Returns:
            (the state at k+1, whether the square-root guard acted).
        """
        z1, z2, z3, s_filtered, guarded = smo_advance(self, *components(state.z),
                                                      state.s_filtered, u, y, te)
        return ObserverState(pack(z1, z2, z3), s_filtered), guarded

    def estimate(self, state: ObserverState, y: Scalar) -> Array:
        """z~ = [z~1, z~2, z3] for the controller, eqs. (40) and (44).

        Args:
            state: the state at k.
            y: the measured position y_k [m].

        Returns:
            The estimate, of z's shape.
        """
        return pack(*smo_estimate(self, *components(state.z), state.s_filtered, y))


def smo_gate(o: Any, e3: Scalar) -> Scalar:
    """SlidingModeObserver.gate; o is the observer (or its compiled image, same fields).

    Args:
        o: The observer or its compiled image.
        e3: The output error y - z3 [m].

    Returns:
        1.0 or 0.0 (an array of them for an array).
    """
    if o.gate_tolerance == 0.0:
        return 1.0
    if isinstance(e3, float):
        return 1.0 if abs(e3) <= o.gate_tolerance else 0.0
    return np.asarray(np.abs(e3) <= o.gate_tolerance, dtype=np.float64)


def smo_switch3(o: Any, e3: Scalar) -> Scalar:
    """SlidingModeObserver.switch3.

    Args:
        o: The observer or its compiled image.
        e3: The output error y - z3 [m].

    Returns:
        s3 in [-1, 1].
    """
    return sign(e3) if o.phi3 == 0.0 else tanh(e3 / o.phi3)


def smo_corrected(
    o: Any, z1: Scalar, z2: Scalar, z3: Scalar, y: Scalar, s3: Scalar
) -> tuple[Scalar, Scalar, Scalar]:
    """SlidingModeObserver.corrected on the components: (z-bar1, z-bar2, s2).

    Args:
        o: The observer or its compiled image.
        z1: The observer's z1 [Pa].
        z2: z2 [m/s].
        z3: z3 [m].
        y: The measured position [m].
        s3: The injection of (39), in [-1, 1].

    Returns:
        z-bar1 [Pa], z-bar2 [m/s] and s2 in [-1, 1].
    """
    p = o.servo
    e3 = y - z3
    gate = smo_gate(o, e3)
    zbar2 = z2 + o.L3 * gate * s3
    s2 = gate * s3 if o.phi2 == 0.0 else tanh(o.L3 * gate * s3 / o.phi2)
    zbar1 = z1 + gate * (p.kl / p.S * e3 + p.mt / p.S * o.L2 * s2)
    return zbar1, zbar2, s2


def smo_rates(
    o: Any, z1: Scalar, z2: Scalar, z3: Scalar, u: Scalar, y: Scalar
) -> tuple[Scalar, Scalar, Scalar, Guard]:
    """SlidingModeObserver.derivative on the components: (dz1, dz2, dz3, guard).

    Args:
        o: The observer or its compiled image.
        z1: The observer's z1 [Pa].
        z2: z2 [m/s].
        z3: z3 [m].
        u: The valve current applied [A].
        y: The measured position [m].

    Returns:
        dz1 [Pa/s], dz2 [m/s^2], dz3 [m/s] and the guard.
    """
    p = o.servo
    s3 = smo_switch3(o, y - z3)
    zbar1, zbar2, s2 = smo_corrected(o, z1, z2, z3, y, s3)
    flow, guarded = smo_valve_flow(o, zbar1, u)
    s1 = sign(zbar1 - z1) if o.phi1 == 0.0 else tanh((zbar1 - z1) / o.phi1)
    dz1 = p.hydraulic_gain * (flow - p.S * zbar2) + o.L1 * s1
    dz2 = (p.S * z1 - p.b * zbar2 - p.kl * z3) / p.mt + o.L2 * s2
    dz3 = z2 + o.L3 * s3
    return dz1, dz2, dz3, guarded


def smo_valve_flow(o: Any, zbar1: Scalar, u: Scalar) -> tuple[Scalar, Guard]:
    """The observer's valve flow k u sqrt(P_d - sign(u) z-bar1) - leakage of (37), and the
    square-root guard.

    With ``valve_blend`` > 0 the two branches of (1) are blended within abs(u) < valve_blend:
    sign(u) -> u/valve_blend in the root and abs(u) -> (u^2/valve_blend + valve_blend)/2 in
    the leakage, so that the flow's slope in u is continuous at u = 0 (the leakage's abs(u)
    otherwise jumps it by 2 alpha gamma z-bar1). Outside the band the flow is bit for bit
    the unblended one.

    Args:
        o: the observer (or its compiled image, same fields).
        zbar1: z-bar1 of (40) [Pa].
        u: the valve current [A].

    Returns:
        (flow [m^3/s], whether the root's argument was negative and guarded to 0).
    """
    p = o.servo
    if o.valve_blend == 0.0:
        root, guarded = valve_root(zbar1, u, p.Pd)
        return p.k * u * root - leakage_flow(zbar1, u, p), guarded
    e = o.valve_blend
    s: Scalar
    a: Scalar
    if isinstance(u, float):
        inside = abs(u) < e
        s = u / e if inside else sign(u)
        a = 0.5 * (u * u / e + e) if inside else abs(u)
    else:
        inside_a = np.abs(u) < e
        s = np.where(inside_a, u / e, np.sign(u))
        a = np.where(inside_a, 0.5 * (u * u / e + e), np.abs(u))
    arg, guarded = negative_part_clamped(p.Pd - s * zbar1)
    flow: Scalar = p.k * u * sqrt(arg) - p.alpha * zbar1 / (1.0 + p.gamma * a)
    return flow, guarded


def smo_filtered(o: Any, s_filtered: Scalar, z3: Scalar, y: Scalar, te: float) -> Scalar:
    """The output filter's next value (unchanged when output_filter_tau is 0): a first-order
    low-pass of the injection of (39) as it acts, sign(e3) or tanh(e3/phi3).

    Args:
        o: The observer or its compiled image.
        s_filtered: The output filter's value (the filtered injection of (39)).
        z3: z3 [m].
        y: The measured position [m].
        te: The sample period T_e [s].

    Returns:
        The filter's value at k+1.
    """
    if o.output_filter_tau > 0.0:
        a = te / (o.output_filter_tau + te)
        filtered: Scalar = s_filtered + a * (smo_switch3(o, y - z3) - s_filtered)
        return filtered
    return s_filtered


def smo_advance(
    o: Any, z1: Scalar, z2: Scalar, z3: Scalar, s_filtered: Scalar, u: Scalar, y: Scalar,
    te: float
) -> tuple[Scalar, Scalar, Scalar, Scalar, Guard]:
    """SlidingModeObserver.advance on the components, forward Euler over T_e:
    (z1, z2, z3, s_filtered) at k+1 and the guard.

    Args:
        o: The observer or its compiled image.
        z1: The observer's z1 [Pa].
        z2: z2 [m/s].
        z3: z3 [m].
        s_filtered: The output filter's value (the filtered injection of (39)).
        u: The valve current applied [A].
        y: The measured position [m].
        te: The sample period T_e [s].

    Returns:
        z1 [Pa], z2 [m/s], z3 [m], s_filtered at k+1 and the guard.
    """
    dz1, dz2, dz3, guarded = smo_rates(o, z1, z2, z3, u, y)
    s_next = smo_filtered(o, s_filtered, z3, y, te)
    return z1 + te * dz1, z2 + te * dz2, z3 + te * dz3, s_next, guarded


def smo_estimate(
    o: Any, z1: Scalar, z2: Scalar, z3: Scalar, s_filtered: Scalar, y: Scalar
) -> tuple[Scalar, Scalar, Scalar]:
    """SlidingModeObserver.estimate on the components: (z~1, z~2, z3).

    Args:
        o: The observer or its compiled image.
        z1: The observer's z1 [Pa].
        z2: z2 [m/s].
        z3: z3 [m].
        s_filtered: The output filter's value (the filtered injection of (39)).
        y: The measured position [m].

    Returns:
        z~1 [Pa], z~2 [m/s], z3 [m].
    """
    s3 = s_filtered if o.output_filter_tau > 0.0 else smo_switch3(o, y - z3)
    zt1, zt2, _ = smo_corrected(o, z1, z2, z3, y, s3)
    return zt1, zt2, z3


def observer_from_params(params: Mapping[str, Any]) -> SlidingModeObserver:
    """Build the observer from the hydro_observer node's flattened parameters.

    Args:
        params: flat parameters (L1, L2, L3, output_filter_tau, model.*, ...); missing ones keep
            their defaults.

    Returns:
        The observer.

    Raises:
        ParameterError: a value out of its range.
    """
    gains = {name: float(require_positive(name, params.get(name, default)))
             for name, default in (("L1", 1000.0), ("L2", 100.0), ("L3", 1.0))}
    tau = float(require_nonnegative("output_filter_tau", params.get("output_filter_tau", 0.0)))
    if tau > 1.0:
        raise ParameterError("output_filter_tau", tau, "a time constant in [0, 1] s")
    gate = float(require_nonnegative("gate_tolerance", params.get("gate_tolerance", 0.0)))
    layers = {name: float(require_nonnegative(name, params.get(name, 0.0)))
              for name in ("phi1", "phi2", "phi3")}
    blend = float(require_nonnegative("valve_blend", params.get("valve_blend", 0.0)))
    if blend > VALVE_BLEND_MAX:
        raise ParameterError("valve_blend", blend, f"a current in [0, {VALVE_BLEND_MAX:g}] A")
    return SlidingModeObserver(ServoParams.from_params(params), gate_tolerance=gate,
                               output_filter_tau=tau, valve_blend=blend, **gains, **layers)
