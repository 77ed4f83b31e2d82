"""The plant: eqs. (1)-(3) with the servo-valve leakage model, integrated by RK4 under a zero-order
hold over each control period T_e.

State x = [x1, x2, x3] = [P1 - P2 (Pa), rod velocity (m/s), rod position (m)], last axis; any
leading axes are independent runs of a batch.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hydro_plant.disturbance import Constant, Disturbance, disturbance_from_params
from hydro_plant.limits import RATED_CURRENT, physical_state
from hydro_plant.numeric import absolute, clamped, negative_part_clamped, sign, sqrt
from hydro_plant.params import (
    Array,
    ParameterError,
    Scalar,
    ServoParams,
    as_scalar,
    require_nonnegative,
)

Guard = bool | NDArray[np.bool_]

# Rated current suggested for `u_max`: a two-stage flow-control servo valve of this size is rated
# about +/-10 mA (e.g. Moog G761 class); with the paper's k that is ~0.12 m^3/min at full P_d.
SUGGESTED_RATED_CURRENT = 0.010


def valve_root(x1: Scalar, u: Scalar, Pd: Scalar) -> tuple[Scalar, Guard]:
    """sqrt(P_d - sign(u) x1) of eq. (1), guarded.

    A negative argument means the load pressure exceeds the supply: physically flow reverses
    through the valve, which the orifice law of (1) does not model, so it is clamped to 0 and
    counted.

    Args:
        x1: the pressure difference [Pa].
        u: the valve current [A] (its sign picks the branch).
        Pd: the pressure drop P_s - P_r [Pa].

    Returns:
        (the root [Pa^1/2], whether the argument was negative).
    """
    arg, guarded = negative_part_clamped(Pd - sign(u) * x1)
    return sqrt(arg), guarded


def leakage_flow(x1: Scalar, u: Scalar, p: ServoParams) -> Scalar:
    """Internal valve leakage alpha x1 / (1 + gamma |u|), eq. (1) and [2].

    Args:
        x1: the pressure difference [Pa].
        u: the valve current [A].
        p: the servo's parameters.

    Returns:
        The leakage flow [m^3/s].
    """
    return p.alpha * x1 / (1.0 + p.gamma * absolute(u))


def rates(
    x1: Scalar, x2: Scalar, x3: Scalar, u: Scalar, d: Scalar, p: ServoParams, dk_l: Scalar
) -> tuple[Scalar, Scalar, Scalar, Guard]:
    """Right-hand side of eqs. (1)-(3) on the state components.

    Args:
        x1: the pressure difference [Pa].
        x2: the rod velocity [m/s].
        x3: the rod position [m].
        u: the valve current [A].
        d: the velocity perturbation d(t) [m/s].
        p: the nominal parameters.
        dk_l: the stiffness uncertainty [N/m].

    Returns:
        (dx1/dt, dx2/dt, dx3/dt, whether the valve root was guarded).
    """
    root, guarded = valve_root(x1, u, p.Pd)
    dx1 = p.hydraulic_gain * (p.k * u * root - leakage_flow(x1, u, p) - p.S * x2)
    dx2 = (p.S * x1 - p.b * x2 - (p.kl + dk_l) * x3) / p.mt
    return dx1, dx2, x2 + d, guarded


def derivative(
    x: Array, u: Scalar, d: Scalar, p: ServoParams, dk_l: Scalar
) -> tuple[Array, Guard]:
    """Eqs. (1)-(3) on a state array.

    Args:
        x: the state x[..., 3].
        u: the valve current [A].
        d: the velocity perturbation [m/s].
        p: the nominal parameters.
        dk_l: the stiffness uncertainty [N/m].

    Returns:
        (dx/dt of x's shape, the guard mask).
    """
    dx1, dx2, dx3, guarded = rates(*components(x), u, d, p, dk_l)
    return pack(dx1, dx2, dx3), guarded


def pack(a: Scalar, b: Scalar, c: Scalar) -> Array:
    """The inverse of `components`: one array with the three components on its last axis.

    Args:
        a: x1 [Pa], a float or an array.
        b: x2 [m/s], likewise.
        c: x3 [m], likewise.

    Returns:
        Shape (3,) for floats, else the broadcast shape + (3,).
    """
    if isinstance(a, float) and isinstance(b, float) and isinstance(c, float):
        return np.array((a, b, c))
    return np.stack(np.broadcast_arrays(a, b, c), axis=-1)


def components(x: Array) -> tuple[Scalar, Scalar, Scalar]:
    """(x1, x2, x3) of a state array: Python floats for one run, arrays for a batch.

    Args:
        x: The state, shape (3,) or (..., 3).

    Returns:
        x1 [Pa], x2 [m/s], x3 [m].
    """
    if x.ndim == 1:
        a, b, c = x.tolist()
        return a, b, c
    return x[..., 0], x[..., 1], x[..., 2]


VALVE_BANDWIDTH_MAX = 1.0e4
"""The fastest spool lag [Hz] (1/(2 pi f) = 16 us, below T_e)."""

DK_L_MULTIPLE = 10.0
"""The plausible stiffness uncertainty: -k_l < dk_l <= DK_L_MULTIPLE k_l (docs/safety.md,
"Plausibility bounds"; the paper's is 0.2 k_l)."""

_DISTURBANCE_LEVEL = {"Sine": "|disturbance.offset| + |disturbance.amplitude|",
                      "Piecewise": "disturbance.values"}
DISTURBANCE_LEVELS = ("disturbance.value", "disturbance.amplitude", "disturbance.offset",
                      "disturbance.values")
"""The parameters that are a level of d [m/s], each bounded by :func:`reachable_velocity`."""


def _reach_text(reach: float) -> str:
    return (f"a finite number with |d| <= {reach:.6g} m/s (the rod speed the valve drives at "
            "its rated current, k rated_current sqrt(Ps - Pr) / S)")


def dk_l_allowed(servo: ServoParams) -> str:
    """The one-line error's "allowed" text of dk_l, with this servo's k_l.

    Args:
        servo: The servo parameters (k_l may be an array: its largest value is used).

    Returns:
        The allowed range of dk_l [N/m] as text.
    """
    kl = float(np.max(np.asarray(servo.kl)))
    return (f"a finite number in (-model.kl, {DK_L_MULTIPLE:g} model.kl] = "
            f"({-kl:g}, {DK_L_MULTIPLE * kl:g}]")


def reachable_velocity(servo: ServoParams, rated_current: float) -> Scalar:
    """The fastest the valve moves the rod, k I sqrt(P_s - P_r) / S.

    The bound of a plausible velocity perturbation |d| (docs/safety.md, "Plausibility bounds").

    Args:
        servo: the nominal parameters.
        rated_current: the valve's rated current I [A].

    Returns:
        The velocity [m/s] (per run for a batch).
    """
    value: Scalar = servo.k * rated_current * np.sqrt(servo.Pd) / servo.S
    return value


@dataclass(frozen=True)
class Plant:
    """The true plant: nominal parameters plus the uncertainty dk_l and the perturbation d(t).

    `u_max` is the paper's optional current saturation; 0 turns it off (the paper has none).
    `rated_current` is the valve's physical limit (hydro_plant.limits), always on.
    """

    servo: ServoParams = field(default_factory=ServoParams)
    dk_l: Scalar = 25000.0
    disturbance: Disturbance = field(default_factory=Constant)
    substeps: int = 1
    u_max: float = 0.0
    rated_current: float = RATED_CURRENT
    valve_bandwidth: float = 0.0

    def __post_init__(self) -> None:
        as_scalar("dk_l", self.dk_l)
        if not (math.isfinite(self.valve_bandwidth)
                and 0.0 <= self.valve_bandwidth <= VALVE_BANDWIDTH_MAX):
            raise ParameterError("valve.bandwidth", self.valve_bandwidth,
                                 f"a frequency in [0, {VALVE_BANDWIDTH_MAX:g}] Hz")
        kl = np.asarray(self.servo.kl)
        if not np.all((kl + self.dk_l > 0.0) & (self.dk_l <= DK_L_MULTIPLE * kl)):
            raise ParameterError("dk_l", self.dk_l, dk_l_allowed(self.servo))
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int) \
                or not 1 <= self.substeps <= 1000:
            raise ParameterError("substeps", self.substeps, "an integer in [1, 1000]")
        require_nonnegative("u_max", self.u_max)
        if not (math.isfinite(self.rated_current) and self.rated_current > 0.0):
            raise ParameterError("rated_current", self.rated_current, "a finite number > 0")
        reach = reachable_velocity(self.servo, self.rated_current)
        if not np.all(np.asarray(self.disturbance.bound) <= reach):
            raise ParameterError(_DISTURBANCE_LEVEL.get(type(self.disturbance).__name__,
                                                        "disturbance.value"),
                                 np.asarray(self.disturbance.bound).tolist(),
                                 _reach_text(float(np.min(reach))))

    @property
    def current_limit(self) -> float:
        """The saturation that acts: u_max when set below the rated current, else the rated."""
        return self.u_max if 0.0 < self.u_max < self.rated_current else self.rated_current

    def saturate(self, u: Scalar) -> tuple[Scalar, Guard]:
        """The current the valve really gets.

        Args:
            u: the commanded current [A].

        Returns:
            (u limited by u_max and by the rated current, always on; whether a limit acted). A
            current within both comes back unchanged, bit for bit.
        """
        return saturate(u, self.current_limit)

    def physical(self, x: Array) -> Any:
        """Whether each state is finite with the rod within the stroke (hydro_plant.limits).

        Args:
            x: the state x[..., 3].

        Returns:
            A bool per run: the run fails at the first sample where it is False.
        """
        return physical_state(x, self.servo)

    def step(self, x: Array, u: Scalar, t: float, te: float) -> tuple[Array, Scalar]:
        """Integrate [t, t + te] under the held current u: `substeps` classic RK4 steps.

        Args:
            x: the state x[..., 3] at t.
            u: the valve current [A], held over the step (already saturated).
            t: the start time [s], t_k = k*te.
            te: the step [s].

        Returns:
            (the state at t + te, per run how many derivative evaluations hit the guard).
        """
        x1, x2, x3, guards = rk4(self, *components(x), u, t, te)
        return pack(x1, x2, x3), guards


def step_valve(plant: Plant, x: Array, i_v: Scalar, u: Scalar, t: float, te: float
               ) -> tuple[Array, Scalar, Scalar]:
    """Plant.step with the spool lag's state: the new state, the valve's current at t + te
    and the guard hits (i_v: the valve's current at t; ignored without a lag).

    Args:
        plant: The plant.
        x: The state at ``t``, shape (3,) or (..., 3).
        i_v: The valve's current at ``t`` [A].
        u: The held command [A].
        t: The time at the start of the step [s].
        te: The step [s].

    Returns:
        The state at ``t + te`` (shape of ``x``), the valve's current then [A] and the number
        of guard hits.
    """
    x1, x2, x3, i_next, guards = rk4_valve(plant, *components(x), i_v, u, t, te)
    return pack(x1, x2, x3), i_next, guards


def valve_current(plant: Any, i_v: Scalar, u: Scalar, s: float) -> Scalar:
    """The current through the valve s seconds into a sample that began at i_v under the held
    command u: u itself without a lag (valve_bandwidth 0), else the first-order spool lag's
    u + (i_v - u) exp(-2 pi f s).

    Args:
        plant: the Plant (or its compiled image, same field names).
        i_v: the valve's current at the sample's start [A].
        u: the held command [A].
        s: the time into the sample [s].

    Returns:
        The valve's current [A].
    """
    if plant.valve_bandwidth == 0.0:
        return u
    current: Scalar = u + (i_v - u) * math.exp(-2.0 * math.pi * plant.valve_bandwidth * s)
    return current


def saturate(u: Scalar, limit: float) -> tuple[Scalar, Guard]:
    """Plant.saturate for a given limit.

    Args:
        u: the current [A].
        limit: the limit [A].

    Returns:
        (u clipped to +-limit, whether the clip acted).
    """
    if isinstance(u, float):
        clipped = min(max(u, -limit), limit)
        return clipped, clipped != u
    clipped_a = np.clip(u, -limit, limit)
    return clipped_a, np.asarray(clipped_a != u)


def disturbance_at(disturbance: Disturbance, t: float) -> Scalar:
    """d(t) (hydro_bringup.closed_loop.compiled_loop gives the compiled loop its own form of
    this one call).

    Args:
        disturbance: The perturbation.
        t: The simulated time [s].

    Returns:
        d(t) [m/s].
    """
    return disturbance.value(t)


def rk4(
    plant: Any, x1: Scalar, x2: Scalar, x3: Scalar, u: Scalar, t: float, te: float
) -> tuple[Scalar, Scalar, Scalar, Scalar]:
    """Plant.step on the components: `substeps` classic RK4 steps of `rates` over [t, t + te]
    under the held current u; the new state and the guard hits. `plant` is the Plant (or the
    compiled loop's image of it, same field names).

    Each step ends with x1 projected onto [-P_d, P_d]: each chamber's pressure lies between
    P_r and P_s, so |P1 - P2| <= P_d, where the valve root of (1) is zero. RK4 steps toward
    that zero overshoot it (0.5-3 % of P_d where the pressure saturates, with absurd gains far
    more), which a measurement check downstream (|x1| <= P_s) then refuses; a projection that
    acts is counted with the guard hits.

    Args:
        plant: The plant or its compiled image.
        x1: The pressure difference at ``t`` [Pa].
        x2: The velocity [m/s].
        x3: The position [m].
        u: The held current [A].
        t: The time at the start of the step [s].
        te: The step [s].

    Returns:
        x1, x2, x3 at ``t + te`` and the number of guard hits.
    """
    y1, y2, y3, _, guards = rk4_valve(plant, x1, x2, x3, u, u, t, te)
    return y1, y2, y3, guards


def rk4_valve(
    plant: Any, x1: Scalar, x2: Scalar, x3: Scalar, i_v: Scalar, u: Scalar, t: float,
    te: float
) -> tuple[Scalar, Scalar, Scalar, Scalar, Scalar]:
    """rk4 with the spool lag: each stage evaluates (1) at the valve's current of that instant
    (valve_current, exact for the lag under the held u); (x1, x2, x3, the valve's current at
    t + te, guard hits). Without a lag the current is u and this is rk4 bit for bit.

    Args:
        plant: The plant or its compiled image.
        x1: The pressure difference at ``t`` [Pa].
        x2: The velocity [m/s].
        x3: The position [m].
        i_v: The valve's current at ``t`` [A].
        u: The held command [A].
        t: The time at the start of the step [s].
        te: The step [s].

    Returns:
        x1, x2, x3 and the valve's current [A] at ``t + te``, and the number of guard hits.
    """
    h = te / plant.substeps
    p, dk, dist = plant.servo, plant.dk_l, plant.disturbance
    guards: Scalar = 0
    for i in range(plant.substeps):
        ti = t + i * h
        s0 = i * h
        d_mid = disturbance_at(dist, ti + 0.5 * h)
        u_mid = valve_current(plant, i_v, u, s0 + 0.5 * h)
        a1, a2, a3, g1 = rates(x1, x2, x3, valve_current(plant, i_v, u, s0),
                               disturbance_at(dist, ti), p, dk)
        b1, b2, b3, g2 = rates(x1 + 0.5 * h * a1, x2 + 0.5 * h * a2, x3 + 0.5 * h * a3,
                               u_mid, d_mid, p, dk)
        c1, c2, c3, g3 = rates(x1 + 0.5 * h * b1, x2 + 0.5 * h * b2, x3 + 0.5 * h * b3,
                               u_mid, d_mid, p, dk)
        e1, e2, e3, g4 = rates(x1 + h * c1, x2 + h * c2, x3 + h * c3,
                               valve_current(plant, i_v, u, s0 + h),
                               disturbance_at(dist, ti + h), p, dk)
        x1, g5 = clamped(x1 + (h / 6.0) * (a1 + 2.0 * b1 + 2.0 * c1 + e1), p.Pd)
        x2 = x2 + (h / 6.0) * (a2 + 2.0 * b2 + 2.0 * c2 + e2)
        x3 = x3 + (h / 6.0) * (a3 + 2.0 * b3 + 2.0 * c3 + e3)
        guards = guards + g1 + g2 + g3 + g4 + g5
    return x1, x2, x3, valve_current(plant, i_v, u, te), guards


def plant_from_params(params: Mapping[str, Any]) -> Plant:
    """Build the plant from the hydro_plant node's flattened parameters.

    Args:
        params: flat parameters ('model.B', 'dk_l', 'disturbance.kind', 'u_max', ...); missing
            ones keep their defaults.

    Returns:
        The plant.

    Raises:
        ParameterError: a value out of its range or bound (docs/safety.md, "Plausibility
            bounds").
    """
    substeps = params.get("substeps", 1)
    servo, rated = ServoParams.from_params(params), rated_current_param(params)
    reach = float(np.min(reachable_velocity(servo, rated)))
    for name in DISTURBANCE_LEVELS:  # each level given, whichever kind uses it
        if name in params and not np.all(np.abs(as_scalar(name, params[name])) <= reach):
            raise ParameterError(name, params[name], _reach_text(reach))
    return Plant(
        servo=servo,
        dk_l=as_scalar("dk_l", params.get("dk_l", 25000.0)),
        disturbance=disturbance_from_params(params),
        substeps=substeps,
        u_max=float(require_nonnegative("u_max", params.get("u_max", 0.0))),
        rated_current=rated,
        valve_bandwidth=float(as_scalar("valve.bandwidth", params.get("valve.bandwidth", 0.0))),
    )


def rated_current_param(params: Mapping[str, Any]) -> float:
    """The ``rated_current`` parameter, checked.

    A valve's rating may be lower than the rig's valve's, never above it (hydro_plant.limits).

    Args:
        params: flat parameters.

    Returns:
        The rated current [A], RATED_CURRENT when absent.

    Raises:
        ParameterError: not a finite number in (0, RATED_CURRENT].
    """
    value = float(as_scalar("rated_current", params.get("rated_current", RATED_CURRENT)))
    if not 0.0 < value <= RATED_CURRENT:
        raise ParameterError("rated_current", value, f"a finite number in (0, {RATED_CURRENT:g}]")
    return value


def initial_state(params: Mapping[str, Any], name: str = "initial_state") -> Array:
    """x(0) (or z(0)) from a 3-element parameter list.

    Args:
        params: flat parameters.
        name: the parameter's name.

    Returns:
        [x1 Pa, x2 m/s, x3 m] as a float64 array; zeros when absent.

    Raises:
        ParameterError: not a list of 3 finite numbers.
    """
    value = params.get(name, [0.0, 0.0, 0.0])
    arr = np.asarray(as_scalar(name, value), dtype=np.float64)
    if arr.shape[-1:] != (3,):
        raise ParameterError(name, value, "a list of 3 numbers [x1 Pa, x2 m/s, x3 m]")
    return arr
