"""Overturning stability over the support polygon: u_s per tipping edge, with d'Alembert loads in 3-D.

The four tyres span a quadrilateral; the machine can tip about each of its
edges (the line through two adjacent tyres, at their *current* positions):
front (BL-BR, the planar paper's tipping point B), right, rear and left. For
each edge and each body take the moment about the edge of its weight plus its
d'Alembert loads, the force -m a of its mass centre and the couple
-(I alpha + w x I w); positive moments (towards the polygon's inside) add to
M_res, negative ones to M_ov, per body as the paper's (18) does, with
undercarriage and upper structure together as the paper's "base" body. Then
u_s(edge) = M_res / M_ov and u_s^dyn = min over the edges (inf where nothing
overturns). With the front edge at slew 0 and no roll this is the planar u_s.
"""

from __future__ import annotations

import casadi as ca

from . import kinematics as kin3
from .dynamics import SlewingSymbolic, inertia_couples, mass_centre_accelerations
from .params import SlewingParams

#: bodies of the moment split, the paper's: the base is undercarriage + upper structure
STABILITY_BODIES = ("base", "boom", "stick", "bucket", "payload")


def edge_axes(sym: SlewingSymbolic) -> list:
    """Per edge (order kinematics.EDGES) a point (3,) and unit direction (3,), oriented: positive is restoring."""
    out = []
    n = len(kin3.SUPPORTS)
    for i in range(n):
        p0 = sym.points[kin3.SUPPORTS[i]]
        p1 = sym.points[kin3.SUPPORTS[(i + 1) % n]]
        d = p1 - p0
        out.append((p0, d / ca.norm_2(d)))
    return out


def edge_moments(sp: SlewingParams, sym: SlewingSymbolic) -> ca.SX:
    """Net moment [N m] of each body's weight and inertia loads about each edge, shape (4, 5), in q, qd, qdd.

    Rows: kinematics.EDGES; columns: STABILITY_BODIES. Positive is restoring.
    """
    acc = mass_centre_accelerations(sym)
    couples = inertia_couples(sp, sym)
    masses = kin3.body_masses(sp)
    g = sp.planar.g
    loads = {}  # body -> (force (3,), couple (3,) in world axes, point of the force)
    for body in kin3.BODIES:
        force = -masses[body] * (acc[body] + ca.vertcat(0.0, g, 0.0))
        couple = -(sym.rotations[body] @ couples[body]) if body in couples else ca.SX.zeros(3)
        loads[body] = (force, couple, sym.centres[body])
    rows = []
    for p0, e in edge_axes(sym):
        per = {b: ca.dot(e, ca.cross(c - p0, f) + m) for b, (f, m, c) in loads.items()}
        per["base"] = per.pop("undercarriage") + per.pop("upper")
        rows.append(ca.horzcat(*[per[b] for b in STABILITY_BODIES]))
    return ca.vertcat(*rows)


def restoring_overturning(moments: ca.SX):
    """Per edge (M_res, M_ov) >= 0 (4,) from the (4, 5) body moments: sums of their positive and negative parts."""
    return ca.sum2(ca.fmax(moments, 0.0)), ca.sum2(ca.fmax(-moments, 0.0))
