"""Symbolic Lagrangian dynamics of the slewing machine, built with CasADi like ``swingfree.dynamics``.

``build_symbolic(sp)`` derives the kinetic energy of the six bodies (each mass
centre's translation plus 1/2 w' I w with w the body-frame angular velocity and
I its 3x3 tensor), the gravitational potential, and from them the mass matrix
M(q), the Coriolis/centrifugal vector V(q, qd), the gravity vector G(q) and the
tyre kinematics. The equation of motion is the planar model's,

    M(q) qdd + V(q, qd) + G(q) = Q - J_s(q)^T F_s,

with F_s the four tyres' spring-damper forces (k/2 dy + b/2 dyd each, negative
in compression) and J_s = d dy / dq, shape (4, 9).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from . import kinematics as kin3
from .params import SlewingParams


@dataclass(frozen=True)
class SlewingSymbolic:
    """Symbolic expressions of the 3-D model in ``q, qd, qdd`` (SX, shape (9,))."""

    q: ca.SX
    qd: ca.SX
    qdd: ca.SX
    rotations: dict       #: rotating body -> R (3, 3), body to world
    centres: dict         #: body -> mass centre (3,)
    points: dict          #: name -> position (3,)
    omegas: dict          #: rotating body -> angular velocity in its own axes (3,)
    M: ca.SX              #: mass matrix (9, 9)
    V: ca.SX              #: Coriolis and centrifugal terms (9,)
    G: ca.SX              #: gravity terms dP_G/dq (9,)
    T: ca.SX              #: kinetic energy [J]
    PG: ca.SX             #: gravitational potential energy [J]
    dy: ca.SX             #: tyre deformations (4,), order kinematics.SUPPORTS
    dyd: ca.SX            #: their rates (4,)
    Js: ca.SX             #: d dy / dq (4, 9)


def body_rate(rot: ca.SX, q: ca.SX, qd: ca.SX) -> ca.SX:
    """Angular velocity in body axes, vee(R' dR/dt), shape (3,)."""
    rd = ca.reshape(ca.jtimes(ca.vec(rot), q, qd), 3, 3)
    w = rot.T @ rd
    return ca.vertcat(w[2, 1], w[0, 2], w[1, 0])


def build_symbolic(sp: SlewingParams) -> SlewingSymbolic:
    """Derive the Lagrangian model of the slewing machine for parameters ``sp``."""
    q = ca.SX.sym("q", kin3.N)
    qd = ca.SX.sym("qd", kin3.N)
    qdd = ca.SX.sym("qdd", kin3.N)
    rotations, centres, points = kin3.frames(sp, q)
    masses = kin3.body_masses(sp)
    inertias = kin3.body_inertias(sp)
    g = sp.planar.g
    T = 0.0
    PG = 0.0
    omegas = {}
    for body in kin3.BODIES:
        v = ca.jtimes(centres[body], q, qd)
        T += 0.5 * masses[body] * ca.dot(v, v)
        PG += masses[body] * g * centres[body][1]
        if body in rotations:
            w = body_rate(rotations[body], q, qd)
            omegas[body] = w
            T += 0.5 * ca.dot(w, ca.DM(inertias[body]) @ w)
    dT_dqd = ca.gradient(T, qd)
    M = ca.jacobian(dT_dqd, qd)
    V = ca.jtimes(dT_dqd, q, qd) - ca.gradient(T, q)
    G = ca.gradient(PG, q)
    dy = kin3.support_deformations(sp, points)
    Js = ca.jacobian(dy, q)
    return SlewingSymbolic(q=q, qd=qd, qdd=qdd, rotations=rotations, centres=centres, points=points,
                           omegas=omegas, M=M, V=V, G=G, T=T, PG=PG, dy=dy, dyd=Js @ qd, Js=Js)


def support_force_raw(sp: SlewingParams, sym: SlewingSymbolic) -> ca.SX:
    """Bilateral tyre forces (k/2) dy + (b/2) dyd [N] (4,), negative in compression: half the paper's per axle."""
    return 0.5 * sp.planar.k * sym.dy + 0.5 * sp.planar.b * sym.dyd


def contact_gap(sp: SlewingParams, sym: SlewingSymbolic) -> ca.SX:
    """Per tyre max(dy, dy + b/k dyd) [m]: the tyre carries load exactly where this is < 0."""
    return ca.fmax(sym.dy, sym.dy + (sp.planar.b / sp.planar.k) * sym.dyd)


def mass_centre_accelerations(sym: SlewingSymbolic) -> dict:
    """Body -> mass-centre acceleration (3,) in q, qd, qdd."""
    acc = {}
    for body, c in sym.centres.items():
        v = ca.jtimes(c, sym.q, sym.qd)
        acc[body] = ca.jtimes(v, sym.q, sym.qd) + ca.jtimes(v, sym.qd, sym.qdd)
    return acc


def angular_accelerations(sym: SlewingSymbolic) -> dict:
    """Rotating body -> d/dt of its body-frame angular velocity (3,), in q, qd, qdd."""
    return {b: ca.jtimes(w, sym.q, sym.qd) + ca.jtimes(w, sym.qd, sym.qdd) for b, w in sym.omegas.items()}


def inertia_couples(sp: SlewingParams, sym: SlewingSymbolic) -> dict:
    """Rotating body -> I alpha + w x I w in body axes (3,) [N m]: minus its d'Alembert couple (Euler)."""
    inertias = kin3.body_inertias(sp)
    alpha = angular_accelerations(sym)
    out = {}
    for body, w in sym.omegas.items():
        tensor = ca.DM(inertias[body])
        out[body] = tensor @ alpha[body] + ca.cross(w, tensor @ w)
    return out


def inverse_dynamics(sp: SlewingParams, sym: SlewingSymbolic) -> ca.SX:
    """M qdd + V + G by the d'Alembert (Kane) form, shape (9,), in q, qd, qdd.

    Q_j = sum_i m_i (a_i + g e_y) . d r_i / d q_j + sum_i (I_i alpha_i + w_i x I_i w_i) . d w_i / d qd_j,
    identical to the Lagrangian left side and cheaper to evaluate.
    """
    acc = mass_centre_accelerations(sym)
    couples = inertia_couples(sp, sym)
    masses = kin3.body_masses(sp)
    gvec = ca.vertcat(0.0, sp.planar.g, 0.0)
    total = 0.0
    for body, c in sym.centres.items():
        total += ca.jacobian(c, sym.q).T @ (masses[body] * (acc[body] + gvec))
    for body, w in sym.omegas.items():
        total += ca.jacobian(w, sym.qd).T @ couples[body]
    return total
