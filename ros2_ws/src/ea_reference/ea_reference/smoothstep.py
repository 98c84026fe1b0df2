"""The C^4 smoothstep used for the velocity edges of the lateral step and the from_hover ramp.

sigma(u) = 126 u^5 - 420 u^6 + 540 u^7 - 315 u^8 + 70 u^9 on [0, 1] (0 before, 1 after) is the
lowest-order polynomial step whose first four derivatives vanish at both ends, so a velocity
profile made of it has continuous acceleration, jerk and snap (the flat outputs are C^4, as
eq:ref_diff requires for the relative degree r = 4 of position; the position is even C^5).
With w = u (1 - u) the derivatives factor neatly:

    sigma'   = 630 w^4
    sigma''  = 2520 w^3 (1 - 2u)
    sigma''' = 2520 w^2 (3 - 14 w)

and the antiderivative with Sigma(0) = 0 is Sigma(u) = 21 u^6 - 60 u^7 + 67.5 u^8 - 35 u^9 + 7 u^10,
Sigma(1) = 1/2 (the step is point-symmetric about u = 1/2).
"""

from __future__ import annotations

from ea_reference._ops import SCALAR, Num, Ops


def smoothstep(u: Num) -> Num:
    """sigma(u) for u in [0, 1] (clip u first)."""
    return u**5 * (126.0 + u * (-420.0 + u * (540.0 + u * (-315.0 + 70.0 * u))))


def smoothstep_integral(u: Num) -> Num:
    """Sigma(u) = integral of sigma from 0 to u, for u in [0, 1]."""
    return u**6 * (21.0 + u * (-60.0 + u * (67.5 + u * (-35.0 + 7.0 * u))))


def smoothstep_derivatives(u: Num) -> tuple[Num, Num, Num]:
    """(sigma', sigma'', sigma''') at u in [0, 1]; all vanish at u = 0 and u = 1."""
    w = u * (1.0 - u)
    w2 = w * w
    return 630.0 * w2 * w2, 2520.0 * w2 * w * (1.0 - 2.0 * u), 2520.0 * w2 * (3.0 - 14.0 * w)


def smooth_edge(t: Num, t_mid: float, rise: float, ops: Ops = SCALAR) -> tuple[Num, Num, Num, Num, Num]:
    """Jet (I, I', I'', I''', I'''') of the integral of a smoothed unit step.

    The unit step at ``t_mid`` is replaced by sigma((t - t_mid) / rise + 1/2), which rises over
    [t_mid - rise/2, t_mid + rise/2]; I(t) is its exact integral from -inf (0 before the rise,
    t - t_mid after it, since Sigma(1) = 1/2). Used as a velocity edge (I is the displacement of a
    unit velocity step) and as the from_hover time scaling tau(t).
    """
    t_start = t_mid - 0.5 * rise
    u = ops.clip01((t - t_start) / rise)
    d1, d2, d3 = smoothstep_derivatives(u)
    integral = rise * smoothstep_integral(u) + ops.positive(t - t_start - rise)
    return integral, smoothstep(u), d1 / rise, d2 / (rise * rise), d3 / (rise * rise * rise)
