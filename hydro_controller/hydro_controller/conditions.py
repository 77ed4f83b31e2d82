"""The paper's gain conditions, evaluated for a built controller: (8), (11), (26), (30), (36).

Where a printed condition is dimensionally wrong (8, 36) both the printed and the derived one are
reported; docs/errata.md says why. A violated condition is a warning, never silence, never an error:
the rig exists to try gains that break them.
"""

from __future__ import annotations

import math

import numpy as np

from hydro_controller.laws import Controller, LinearSMC, NestedSMC, SecondOrderSMC
from hydro_plant.params import DesignBounds, GainCondition, ServoParams


def leakage_bound(p: ServoParams) -> float:
    """max |4BS/V_t alpha x1| over |x1| <= P_d: the leakage the laws neglect or overestimate."""
    return float(4.0 * p.B * p.S / p.Vt * p.alpha * p.Pd)


def linear_conditions(c: LinearSMC, bd: DesignBounds) -> list[GainCondition]:
    """(8) printed and derived, (11)."""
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
    """max |Delta a1| of (16) plus the leakage-model mismatch of a1, over the design bounds."""
    p = c.servo
    mt = float(p.mt)
    return (abs(c.h / mt - float(p.b) / mt**2) * bd.dk_max * bd.x3_max
            + bd.dk_max / mt * bd.v_max
            + bd.d_max * (float(p.kl) + bd.dk_max) / mt
            + leakage_bound(p) / mt)


def lyapunov_p(k1: float, k2: float) -> np.ndarray:
    """P with A_K^T P + P A_K = -I for A_K of (21), in closed form."""
    p12 = 1.0 / (2.0 * k1)
    p22 = (1.0 + 2.0 * p12) / (2.0 * k2)
    p11 = k2 * p12 + k1 * p22
    return np.array([[p11, p12], [p12, p22]])


def second_order_conditions(c: SecondOrderSMC, bd: DesignBounds) -> list[GainCondition]:
    """P22 W1 = P12 W2 and (26), with Q = I; and the reaching condition W1 > max|Delta a1|."""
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


def nested_conditions(c: NestedSMC, bd: DesignBounds) -> list[GainCondition]:
    """(30), (36) printed and derived, and the reaching condition of (28)."""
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
    ]


def check_conditions(c: Controller, bd: DesignBounds) -> list[GainCondition]:
    """Every condition the paper states (or implies) for this law, evaluated."""
    if isinstance(c, LinearSMC):
        return linear_conditions(c, bd)
    if isinstance(c, SecondOrderSMC):
        return second_order_conditions(c, bd)
    if isinstance(c, NestedSMC):
        return nested_conditions(c, bd)
    raise TypeError(f"no conditions known for {type(c).__name__}")
