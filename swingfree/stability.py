"""Overturning stability, equation (18): u_s = M_res / M_ov about the tipping point B.

Definition used everywhere in swingfree (simulator, planners, checks):
for each of the five bodies (base, boom, stick, bucket, payload) take the
moment about the *current* position of B of its weight plus its d'Alembert
inertia load (-m a of its mass centre, and -J alpha for the links).
Counter-clockwise moments turn the machine backwards (press A down) and add
to M_res; clockwise ones add to M_ov.

With a rigid support and the horizontal ground reaction acting at ground
level, moment balance about B gives N_A (x_B - x_A) = M_res - M_ov, so
u_s = 1 exactly where the reaction at A vanishes.
"""

from __future__ import annotations

import casadi as ca

from . import kinematics as kin
from .dynamics import SymbolicModel, angular_accelerations, mass_centre_accelerations
from .params import ExcavatorParams

_MASS = {"base": "m1", "boom": "m2", "stick": "m3", "bucket": "m4", "payload": "m5"}
_INERTIA = {"base": "J1", "boom": "J2", "stick": "J3", "bucket": "J4"}


def body_moments(p: ExcavatorParams, sym: SymbolicModel) -> ca.SX:
    """Net moment [N m] about B of each body's weight and inertia load, shape (5,), in q, qd, qdd.

    Order of ``kinematics.BODIES``; positive (counter-clockwise) is restoring.
    """
    bx, by = sym.points["B"]
    acc = mass_centre_accelerations(sym)
    alpha = angular_accelerations(sym)
    moments = []
    for body in kin.BODIES:
        m = getattr(p, _MASS[body])
        cx, cy = sym.centres[body]
        fx = -m * acc[body][0]
        fy = -m * (p.g + acc[body][1])
        mom = (cx - bx) * fy - (cy - by) * fx
        if body in _INERTIA:
            mom -= getattr(p, _INERTIA[body]) * alpha[body]
        moments.append(mom)
    return ca.vertcat(*moments)


def restoring_overturning(moments, smoothing: float = 0.0):
    """Split body moments into (M_res, M_ov) >= 0.

    ``smoothing`` [N m] > 0 replaces max(m, 0) by the smooth
    (m + sqrt(m^2 + eps^2)) / 2, for gradient-based optimisation.
    """
    if smoothing > 0.0:
        pos = 0.5 * (moments + ca.sqrt(moments**2 + smoothing**2))
        neg = pos - moments
    else:
        pos = ca.fmax(moments, 0.0)
        neg = ca.fmax(-moments, 0.0)
    return ca.sum1(pos), ca.sum1(neg)
