"""Flat outputs (position xi^I and yaw psi) with exact derivatives: y_ref^(0:r) of eq:ref_diff.

Every generator returns a *jet*: the position and its first four time derivatives (velocity,
acceleration, jerk, snap; relative degree r = 4 of position for a quadrotor) and the yaw with two
derivatives (relative degree 2). All derivatives are closed form; the from_hover start composes
a closed-form curve with a closed-form time scaling by the exact chain rule (Faà di Bruno).
Nothing here differentiates numerically.

The functions work on Python floats (``ops=SCALAR``) and on numpy arrays of times
(``ops=ARRAY``); vectors are 3-tuples of components.
"""

from __future__ import annotations

import math

from ea_reference._ops import SCALAR, Num, Ops, Vec
from ea_reference.smoothstep import smooth_edge

PositionJet = tuple[Vec, Vec, Vec, Vec, Vec]  # (xi, xi', xi'', xi''', xi'''')
YawJet = tuple[Num, Num, Num]  # (psi, psi', psi'')
ScalarJet = tuple[Num, Num, Num, Num, Num]  # (tau, tau', tau'', tau''', tau'''')

TWO_PI = 2.0 * math.pi
HALF_PI = 0.5 * math.pi

#: :func:`lemniscate_arc_length` of the amplitudes the shipped presets fly (config/*.yaml: paper_text
#: (5, 2.5, 2.5) m, paper_code and paper_code_literal (5, 2, 0.75) m), exactly as scipy's quad returns them
#: (ea_flight/test/test_flight_config_light.py checks every preset's against quad, bit for bit). Looking them up
#: spares a process that only reads a configuration (scoring a recording) the import of scipy.integrate
#: (~0.5 s, half of scoring a 20 s flight); any other amplitude is integrated.
QUAD_ARC_LENGTHS: dict[tuple[float, float, float], float] = {
    (5.0, 2.5, 2.5): 32.34594873139038,
    (5.0, 2.0, 0.75): 27.77809734478638,
}


# --- tilted lemniscate (Baseline Analysis) ------------------------------------------------------------


def lemniscate_jet(
    t: Num, period: float, amplitude: tuple[float, float, float], center: tuple[float, float, float],
    ops: Ops = SCALAR,
) -> PositionJet:
    """x = cx + ax sin wt, y = cy + ay sin 2wt, z = cz + az sin wt, w = 2 pi / T, and 4 derivatives.

    The figure eight of the Baseline Analysis: a 2R x R x R box for amplitudes (R, R/2, R/2),
    tilted because z moves in phase with x. d^n/dt^n a sin(kwt) = a (kw)^n sin(kwt + n pi/2).
    """
    w1 = TWO_PI / period
    w2 = 2.0 * w1
    s1, c1 = ops.sin(w1 * t), ops.cos(w1 * t)
    s2, c2 = ops.sin(w2 * t), ops.cos(w2 * t)
    ax, ay, az = amplitude
    cx, cy, cz = center
    k1, k2, k3, k4 = w1, w1 * w1, w1 * w1 * w1, w1 * w1 * w1 * w1
    m1, m2, m3, m4 = w2, w2 * w2, w2 * w2 * w2, w2 * w2 * w2 * w2
    return (
        (cx + ax * s1, cy + ay * s2, cz + az * s1),
        (ax * k1 * c1, ay * m1 * c2, az * k1 * c1),
        (-ax * k2 * s1, -ay * m2 * s2, -az * k2 * s1),
        (-ax * k3 * c1, -ay * m3 * c2, -az * k3 * c1),
        (ax * k4 * s1, ay * m4 * s2, az * k4 * s1),
    )


def lemniscate_tangent_yaw(velocity: Vec, acceleration: Vec, jerk: Vec, ops: Ops = SCALAR) -> YawJet:
    """psi = atan2(y', x') of the lemniscate, continuous in time, with psi' and psi''.

    Derivatives (w.r.t. whatever parameter the jet is taken in): with N = x'y'' - y'x'' and
    D = x'^2 + y'^2, psi' = N / D and psi'' = (N' D - N D') / D^2, N' = x'y''' - y'x''',
    D' = 2 (x'x'' + y'y'').

    Continuity: for a_x, a_y > 0 the horizontal tangent of the lemniscate never points along +y
    (x' = 0 only where cos wt = 0, and there y' = 2 a_y w cos 2wt = -2 a_y w < 0), and the figure
    eight has turning number 0. Putting the branch cut of atan2 at +pi/2 therefore gives the
    unwrapped, T-periodic heading psi in (-3pi/2, pi/2) for all t.
    """
    vx, vy = velocity[0], velocity[1]
    ax, ay = acceleration[0], acceleration[1]
    jx, jy = jerk[0], jerk[1]
    psi = ops.atan2(vy, vx)
    psi = psi - TWO_PI * (psi > HALF_PI)
    n = vx * ay - vy * ax
    d = vx * vx + vy * vy
    n_dot = vx * jy - vy * jx
    d_dot = 2.0 * (vx * ax + vy * ay)
    rate = n / d
    return psi, rate, (n_dot - rate * d_dot) / d


def lemniscate_arc_length(amplitude: tuple[float, float, float]) -> float:
    """Length of one cycle of the lemniscate [m] (independent of the period).

    |xi'| = w sqrt((ax^2 + az^2) cos^2 th + 4 ay^2 cos^2 2th) with th = wt, so the length is
    the integral over th in [0, 2 pi] of the square root (4 times the quarter [0, pi/2] by symmetry),
    by scipy's adaptive quadrature (the presets' lengths come from :data:`QUAD_ARC_LENGTHS`, the same numbers).
    """
    ax, ay, az = (float(a) for a in amplitude)
    known = QUAD_ARC_LENGTHS.get((ax, ay, az))
    if known is not None:
        return known
    from scipy.integrate import quad  # heavy (~0.5 s): imported only when a length is really integrated

    a = ax * ax + az * az
    b = 4.0 * ay * ay

    def speed(th: float) -> float:
        c1, c2 = math.cos(th), math.cos(2.0 * th)
        return math.sqrt(a * c1 * c1 + b * c2 * c2)

    # The integrand has a kink at pi/4 when a = 0 (|cos 2th|); tell quad.
    quarter, _ = quad(speed, 0.0, HALF_PI, points=[0.25 * math.pi], limit=200, epsabs=1e-13, epsrel=1e-13)
    return 4.0 * quarter


def lemniscate_mean_speed(period: float, amplitude: tuple[float, float, float]) -> float:
    """Mean speed v_xi = arc length of one cycle / T [m/s]."""
    if not period > 0.0:
        raise ValueError(f"period must be > 0, got {period}")
    return lemniscate_arc_length(amplitude) / period


def lemniscate_max_speed(period: float, amplitude: tuple[float, float, float]) -> float:
    """Peak speed over a cycle [m/s]: (2 pi / T) sqrt(ax^2 + az^2 + 4 ay^2), reached at the crossing.

    With c = cos^2 th, |xi'|^2 / w^2 = (ax^2 + az^2) c + 4 ay^2 (2c - 1)^2 is convex in c in [0, 1],
    so its maximum is at c = 0 (4 ay^2) or c = 1 (ax^2 + az^2 + 4 ay^2), i.e. the latter.
    """
    if not period > 0.0:
        raise ValueError(f"period must be > 0, got {period}")
    ax, ay, az = amplitude
    return TWO_PI / period * math.sqrt(ax * ax + az * az + 4.0 * ay * ay)


def lemniscate_period_for_speed(speed: float, amplitude: tuple[float, float, float]) -> float:
    """The period T whose mean speed is ``speed``: T = arc length / speed (exact inverse)."""
    if not speed > 0.0:
        raise ValueError(f"speed must be > 0, got {speed}")
    length = lemniscate_arc_length(amplitude)
    if not length > 0.0:
        raise ValueError(f"amplitude {amplitude} gives a path of zero length")
    return length / speed


# --- hover and the lateral velocity step (Awareness Analysis) ----------------------------------------


def hover_jet(t: Num, center: tuple[float, float, float], ops: Ops = SCALAR) -> PositionJet:
    """At rest at ``center``."""
    zero = ops.zeros_like(t)
    still = (zero, zero, zero)
    return (center[0] + zero, center[1] + zero, center[2] + zero), still, still, still, still


def lateral_step_jet(
    t: Num, center: tuple[float, float, float], velocity: float, start: float, duration: float,
    rise: float, ops: Ops = SCALAR,
) -> PositionJet:
    """Hover, then v_y = ``velocity`` for ``duration`` from ``start``, then hover (Awareness Analysis).

    The paper's ideal step would make the acceleration a Dirac impulse (not C^r, eq:ref_diff), so each
    edge is the C^4 smoothstep of :mod:`ea_reference.smoothstep` centred on the ideal edge and lasting
    ``rise``: v_y = V [sigma_0(t) - sigma_1(t)]. Centring keeps the ideal displacement V * duration
    and the half-velocity crossing times. The position is the exact integral; v_y = V exactly on
    [start + rise/2, start + duration - rise/2] and 0 outside [start - rise/2, start + duration + rise/2].
    """
    up = smooth_edge(t, start, rise, ops)
    down = smooth_edge(t, start + duration, rise, ops)
    zero = ops.zeros_like(t)
    cx, cy, cz = center
    jet = [(cx + zero, cy + velocity * (up[0] - down[0]), cz + zero)]
    for k in range(1, 5):
        jet.append((zero, velocity * (up[k] - down[k]), zero))
    return (jet[0], jet[1], jet[2], jet[3], jet[4])


# --- from_hover: C^4 time scaling and the exact chain rule --------------------------------------------


def time_scaling_jet(t: Num, ramp: float, ops: Ops = SCALAR) -> ScalarJet:
    """tau(t) and 4 derivatives: tau' rises from 0 to 1 over [0, ramp] by the C^4 smoothstep.

    tau = 0 for t <= 0 (held at rest), tau = t - ramp / 2 for t >= ramp (the curve, delayed).
    """
    return smooth_edge(t, 0.5 * ramp, ramp, ops)


def compose_position(jet: PositionJet, tau: ScalarJet) -> PositionJet:
    """Jet of p(tau(t)) from the jet of p in tau (evaluated at tau(t)) and the jet of tau (Faà di Bruno).

        d/dt p     = p1 t1
        d2/dt2 p   = p2 t1^2 + p1 t2
        d3/dt3 p   = p3 t1^3 + 3 p2 t1 t2 + p1 t3
        d4/dt4 p   = p4 t1^4 + 6 p3 t1^2 t2 + p2 (3 t2^2 + 4 t1 t3) + p1 t4
    """
    _, t1, t2, t3, t4 = tau
    t1_2 = t1 * t1
    c22, c33, c32 = t1_2, t1_2 * t1, 3.0 * t1 * t2
    c44, c43, c42 = t1_2 * t1_2, 6.0 * t1_2 * t2, 3.0 * t2 * t2 + 4.0 * t1 * t3
    p0, p1, p2, p3, p4 = jet
    return (
        p0,
        tuple(p1[i] * t1 for i in range(3)),
        tuple(p2[i] * c22 + p1[i] * t2 for i in range(3)),
        tuple(p3[i] * c33 + p2[i] * c32 + p1[i] * t3 for i in range(3)),
        tuple(p4[i] * c44 + p3[i] * c43 + p2[i] * c42 + p1[i] * t4 for i in range(3)),
    )


def compose_yaw(yaw: YawJet, tau: ScalarJet) -> YawJet:
    """Jet of psi(tau(t)) to second order: (psi, psi1 t1, psi2 t1^2 + psi1 t2)."""
    psi, d1, d2 = yaw
    t1, t2 = tau[1], tau[2]
    return psi, d1 * t1, d2 * t1 * t1 + d1 * t2
