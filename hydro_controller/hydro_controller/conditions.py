"""The paper's gain conditions, evaluated for a built controller: (8), (11), (26), (30), (36);
with the observer in the loop also (52) on L1 and (50') on W (docs/errata.md, E19, E20).

A violated condition is a warning, never an error: the rig exists to try gains that break them
(docs/errata.md, "Conditions our defaults violate, on purpose").
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from hydro_controller.laws import Controller, LinearSMC, NestedSMC, SecondOrderSMC
from hydro_plant.params import DesignBounds, GainCondition, ServoParams


def leakage_bound(p: ServoParams) -> float:
    """max |4BS/V_t alpha x1| over |x1| <= P_d: the leakage the laws neglect or overestimate.

    Args:
        p: The servo parameters.

    Returns:
        The bound [N/s].
    """
    return float(4.0 * p.B * p.S / p.Vt * p.alpha * p.Pd)


def linear_conditions(c: LinearSMC, bd: DesignBounds) -> list[GainCondition]:
    """(8) printed and derived, (11).

    Args:
        c: The linear law.
        bd: The design bounds (d_max, dk_max, x3_max, v_max).

    Returns:
        The conditions, each with its two sides and whether it holds.
    """
    p = c.servo
    c2, c3 = float(c.C2), float(c.C3)
    vt, s, mt = float(p.Vt), float(p.S), float(p.mt)
    printed = abs(c3 * bd.d_max) + leakage_bound(p) + abs(vt * c2 / (s * mt) * bd.dk_max)
    derived = abs(c3) * bd.d_max + leakage_bound(p) + abs(c2 / mt) * bd.dk_max * bd.x3_max
    return [
        GainCondition("(8)", "W > |C3 d_max| + 4BS alpha P_d/V_t + |V_t C2 dk/(S m_t)| [printed]",
                      c.W, printed),
        GainCondition("(8')", "W > |C3| d_max + 4BS alpha P_d/V_t + |C2/m_t| dk_max x3_max",
                      c.W, derived),
        GainCondition("(11)", "lambda > sqrt(|dk_max| / m_t)", c.lam,
                      math.sqrt(bd.dk_max / float(p.mt))),
    ]


def second_order_uncertainty_bound(c: SecondOrderSMC, bd: DesignBounds) -> float:
    """max |Delta a1| of (16) plus the leakage-model mismatch of a1, over the design bounds.

    Args:
        c: The second-order law.
        bd: The design bounds (d_max, dk_max, x3_max, v_max).

    Returns:
        The bound [m/s^3].
    """
    p = c.servo
    mt = float(p.mt)
    return (abs(c.h / mt - float(p.b) / mt**2) * bd.dk_max * bd.x3_max
            + bd.dk_max / mt * bd.v_max
            + bd.d_max * (float(p.kl) + bd.dk_max) / mt
            + leakage_bound(p) / mt)


def lyapunov_p(k1: float, k2: float) -> np.ndarray:
    """P with A_K^T P + P A_K = -I for A_K of (21), in closed form.

    Args:
        k1: K1 of the law.
        k2: K2 of the law.

    Returns:
        P, a symmetric 2 x 2 array.
    """
    p12 = 1.0 / (2.0 * k1)
    p22 = (1.0 + 2.0 * p12) / (2.0 * k2)
    p11 = k2 * p12 + k1 * p22
    return np.array([[p11, p12], [p12, p22]])


def second_order_conditions(c: SecondOrderSMC, bd: DesignBounds) -> list[GainCondition]:
    """P22 W1 = P12 W2 and (26), with Q = I; and the reaching condition W1 > max|Delta a1|.

    Args:
        c: The second-order law.
        bd: The design bounds (d_max, dk_max, x3_max, v_max).

    Returns:
        The conditions, each with its two sides and whether it holds.
    """
    p_mat = lyapunov_p(c.K1, c.K2)
    a_w = np.array([[0.0, 0.0], [-c.W1, -c.W2]])
    pa_w = p_mat @ a_w
    lam_max = float(np.max(np.linalg.eigvals(pa_w).real))
    bound = second_order_uncertainty_bound(c, bd)
    ratio = p_mat[1, 1] * c.W1 / (p_mat[0, 1] * c.W2)
    return [
        GainCondition("(24)", "P22 W1 = P12 W2 (ratio within 1 %)", 0.01, abs(ratio - 1.0)),
        GainCondition("(26)", "-lambda_max(P A_W) > lambda_min(P) max|Delta a1|", -lam_max,
                      float(np.min(np.linalg.eigvalsh(p_mat))) * bound),
        GainCondition("(20')", "W1 > max|Delta a1| (z2 reaches its sliding set)", c.W1, bound),
    ]


def pressure_offset_bound(p: ServoParams, bd: DesignBounds) -> float:
    """max |z~1 - x1| = |b d - dk_l x3|/S of (49) (E11) over the design bounds [Pa].

    Args:
        p: The servo parameters.
        bd: The design bounds (d_max, dk_max, x3_max, v_max).

    Returns:
        The bound [Pa].
    """
    return (float(p.b) * bd.d_max + bd.dk_max * bd.x3_max) / float(p.S)


class ObserverGains(Protocol):
    """What the observer's conditions need of hydro_observer.smo.SlidingModeObserver."""

    @property
    def L1(self) -> float: ...
    @property
    def L2(self) -> float: ...
    @property
    def L3(self) -> float: ...
    @property
    def phi1(self) -> float: ...
    @property
    def phi2(self) -> float: ...
    @property
    def phi3(self) -> float: ...


def boundary_layer_conditions(obs: ObserverGains, te: float) -> list[GainCondition]:
    """Forward Euler at T_e inside a boundary layer tanh(s/phi): the injection's slope L/phi
    must satisfy L T_e/phi < 2, or the sampled observer oscillates inside its layer (E18).
    Only for the layers in use (phi > 0).

    Args:
        obs: The observer's gains and layers.
        te: The sample period T_e [s].

    Returns:
        The conditions, each with its two sides and whether it holds.
    """
    layers = (("phi1", obs.L1, obs.phi1), ("phi2", obs.L2, obs.phi2), ("phi3", obs.L3, obs.phi3))
    return [GainCondition(f"(E18) {name}", f"L T_e/{name} < 2 (forward Euler in the layer)",
                          2.0, gain * te / phi)
            for name, gain, phi in layers if phi > 0.0]


def observer_conditions(L1: float, p: ServoParams, bd: DesignBounds) -> list[GainCondition]:
    """(52): L1 > |f1(x) - f1(z)| once steps 1-2 slide (e3 = 0, z~2 = x2 + d).

    Then z-bar2 - x2 = d and z-bar1 - x1 is the offset of (49), so (1) - (37) leaves
    (4B/V_t)(S d + alpha (z-bar1 - x1)/(1 + gamma |u|)) plus the valve term
    k u (sqrt(P_d -+ x1) - sqrt(P_d -+ z-bar1)), small at the holding current (~0.5 mA: 3 % of
    the first term in Figure 7). The printed L1 = 1000 is six orders of magnitude short.

    Args:
        L1: The observer's first gain.
        p: The servo parameters.
        bd: The design bounds (d_max, dk_max, x3_max, v_max).

    Returns:
        The conditions, each with its two sides and whether it holds.
    """
    hg = 4.0 * float(p.B) / float(p.Vt)
    bound = hg * (float(p.S) * bd.d_max + float(p.alpha) * pressure_offset_bound(p, bd))
    return [GainCondition("(52)", "L1 > 4BS d_max/V_t + 4B alpha max|z~1 - x1|/V_t", L1, bound)]


def estimate_feedback_bound(p: ServoParams, bd: DesignBounds) -> float:
    """What W must dominate at rest when z~ replaces x in (50) (E20) [N/s].

    At rest (x2 = -d, x3 = x3ref) the observer's offsets cancel in the x2 and x3 terms of
    sigma_dot ((44) and (49) make S z~1 - b z~2 - k_l z3 = S x1 - b x2 - (k_l + dk_l) x3) but
    not in the flow balance the law inverts: the law computes S (4B/V_t)(k u sqrt(.) - alpha z~1
    - S z~2) with z~2 = x2 + d, while the plant's flow balances at x2. The mismatch is
    (4BS/V_t)(S d r + alpha z~1 - alpha x1 r/(1 + gamma |u|)), r = sqrt(P_d -+ z~1)/sqrt(P_d -+ x1)
    (0.97 in Figure 7, <= 1 for a negative offset), bounded by 4BS^2 d_max/V_t + 4BS alpha P_d/V_t.

    Args:
        p: The servo parameters.
        bd: The design bounds (d_max, dk_max, x3_max, v_max).

    Returns:
        The bound [N/s].
    """
    return float(4.0 * p.B * p.S**2 / p.Vt * bd.d_max) + leakage_bound(p)


def nested_conditions(
    c: NestedSMC, bd: DesignBounds, observer_fed: bool = False
) -> list[GainCondition]:
    """(30), (36) printed and derived, the reaching condition of (28), and with the observer's
    estimates in (45)/(50) the condition (50') of estimate feedback.

    Args:
        c: The nested law.
        bd: The design bounds (d_max, dk_max, x3_max, v_max).
        observer_fed: Whether the law runs on the observer's estimates (adds (50')).

    Returns:
        The conditions, each with its two sides and whether it holds.
    """
    p = c.servo
    mt, b, kl, vt, s = float(p.mt), float(p.b), float(p.kl), float(p.Vt), float(p.S)
    printed = (abs(b * vt / (s * mt) * bd.dk_max) + abs(vt / s * c.W3 * bd.dk_max)
               + abs(kl * bd.d_max))
    derived = (abs(c.W3 - b / mt) * bd.dk_max * bd.x3_max + kl * bd.d_max + leakage_bound(p))
    return [
        GainCondition("(30)", "W2 > d_max", c.W2, bd.d_max),
        GainCondition("(30)", "W3 > 0", c.W3, 0.0),
        GainCondition("(28')", "W1 > dk_max x3_max/m_t + W3 d_max", c.W1,
                      bd.dk_max * bd.x3_max / mt + c.W3 * bd.d_max),
        GainCondition("(36)", "W > |b V_t dk/(S m_t)| + |V_t W3 dk/S| + |k_l d_max| [printed]",
                      c.W, printed),
        GainCondition("(36')", "W > |W3 - b/m_t| dk_max x3_max + k_l d_max + 4BS alpha P_d/V_t",
                      c.W, derived),
        *([GainCondition("(50')", "W > 4BS^2 d_max/V_t + 4BS alpha P_d/V_t (z~ in sigma, "
                         "offsets (44), (49))", c.W, estimate_feedback_bound(p, bd))]
          if observer_fed else []),
    ]


def check_conditions(
    c: Controller, bd: DesignBounds, *, observer_fed: bool = False,
    observer: ObserverGains | None = None, te: float = 0.0,
) -> list[GainCondition]:
    """Every condition the paper states (or implies) for this law, evaluated.

    Args:
        c: the law.
        bd: the design bounds the conditions are stated for.
        observer_fed: whether the law is fed the observer's estimates.
        observer: the observer running beside, for (52) and its boundary layers; None: none.
        te: the sample period [s], with ``observer``.

    Returns:
        The conditions; a violated one has a negative margin (never an error).
    """
    if isinstance(c, LinearSMC):
        found = linear_conditions(c, bd)
    elif isinstance(c, SecondOrderSMC):
        found = second_order_conditions(c, bd)
    elif isinstance(c, NestedSMC):
        found = nested_conditions(c, bd, observer_fed)
    else:
        raise TypeError(f"no conditions known for {type(c).__name__}")
    if observer is not None:
        found += observer_conditions(observer.L1, c.servo, bd)
        found += boundary_layer_conditions(observer, te)
    return found
