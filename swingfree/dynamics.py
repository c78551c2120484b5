"""Symbolic Lagrangian dynamics, equations (2)-(17) of the paper, built with CasADi.

``build_symbolic(p)`` derives, once per parameter set, the kinetic and
potential energies (3), (5), (11), (12), the mass matrix M(q), the
Coriolis/centrifugal vector V(q, qd), the gravity vector G(q) and the support
kinematics (9), (10), (14). ``model.Excavator`` compiles them into CasADi
Functions; nothing here is evaluated numerically.

The equation of motion is

    M(q) qdd + V(q, qd) + G(q) = Q - J_s(q)^T F_s

with Q = [0, tau2, tau3, tau4, 0, 0] and F_s = [F_A, F_B] the spring-damper
forces (14) (negative in compression), J_s = d[dy_A, dy_B]/dq.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from . import kinematics as kin
from .params import ExcavatorParams

#: inertia of each body about its own mass centre, and its absolute angle key
_ROTATING = {"base": ("J1", "base"), "boom": ("J2", "boom"), "stick": ("J3", "stick"), "bucket": ("J4", "bucket")}
_MASS = {"base": "m1", "boom": "m2", "stick": "m3", "bucket": "m4", "payload": "m5"}


@dataclass(frozen=True)
class SymbolicModel:
    """Symbolic expressions of the model in the variables ``q, qd, qdd`` (SX, shape (n,))."""

    q: ca.SX
    qd: ca.SX
    qdd: ca.SX
    points: dict          #: name -> (x, y) SX expressions in q
    centres: dict         #: body -> (x, y) of its mass centre
    omegas: dict          #: body -> absolute angular velocity (rotating bodies)
    M: ca.SX              #: mass matrix, (n, n)
    V: ca.SX              #: Coriolis and centrifugal terms, (n,)
    G: ca.SX              #: gravity terms dP_G/dq, (n,)
    T: ca.SX              #: kinetic energy (3)
    PG: ca.SX             #: gravitational potential energy (12)
    dy: ca.SX             #: support deformations [dy_A, dy_B] (9)-(10)
    dyd: ca.SX            #: their rates
    Js: ca.SX             #: d dy / dq, (2, n)


def build_symbolic(p: ExcavatorParams, surge: bool = False, stretch: bool = False) -> SymbolicModel:
    """Derive the Lagrangian model for parameters ``p``.

    Parameters
    ----------
    p : ExcavatorParams
        Physical parameters.
    surge : bool
        Append a 7th coordinate x, a horizontal translation of the whole
        machine. The paper's model has none (it is constrained to zero); the
        tests use it as an independent oracle for the horizontal ground reaction.
    stretch : bool
        Append a coordinate eps (the last one), the stretch of an elastic sling:
        the payload R hangs at L6x + eps from the lifting point P along the sling
        (``plantmodel``). Its spring (potential k_s eps^2 / 2) is applied by the caller.
    """
    n = 6 + int(surge) + int(stretch)
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    qdd = ca.SX.sym("qdd", n)
    x0 = q[6] if surge else 0.0
    rigid = kin.points(p, q, kin.CA)
    if stretch:  # R on the sling P -> R at the stretched length
        a = kin.absolute_angles(q)["bucket"] + p.delta + q[4]
        length = p.L6x + q[n - 1]
        rigid["R"] = (rigid["P"][0] + length * ca.cos(a), rigid["P"][1] + length * ca.sin(a))
    pts = {name: (xy[0] + x0, xy[1]) for name, xy in rigid.items()}
    centres = {body: pts[kin.BODY_CENTRES[body]] for body in kin.BODIES}
    angles = kin.absolute_angles(q)

    T = 0.0
    PG = 0.0
    omegas = {}
    for body in kin.BODIES:
        m = getattr(p, _MASS[body])
        r = ca.vertcat(*centres[body])
        v = ca.jtimes(r, q, qd)
        T += 0.5 * m * ca.dot(v, v)
        PG += m * p.g * r[1]
        if body in _ROTATING:
            inertia, key = _ROTATING[body]
            w = ca.jtimes(angles[key], q, qd)
            omegas[body] = w
            T += 0.5 * getattr(p, inertia) * w**2

    dT_dqd = ca.gradient(T, qd)
    M = ca.jacobian(dT_dqd, qd)
    V = ca.jtimes(dT_dqd, q, qd) - ca.gradient(T, q)
    G = ca.gradient(PG, q)
    dy = ca.vertcat(*kin.support_deformations(p, q, kin.CA))
    Js = ca.jacobian(dy, q)
    dyd = Js @ qd
    return SymbolicModel(
        q=q, qd=qd, qdd=qdd, points=pts, centres=centres, omegas=omegas,
        M=M, V=V, G=G, T=T, PG=PG, dy=dy, dyd=dyd, Js=Js,
    )


def support_force_raw(p: ExcavatorParams, sym: SymbolicModel) -> ca.SX:
    """Bilateral spring-damper forces F = k dy + b dyd (14), [F_A, F_B] [N], negative in compression."""
    return p.k * sym.dy + p.b * sym.dyd


def contact_gap(p: ExcavatorParams, sym: SymbolicModel) -> ca.SX:
    """Per support, max(dy, dy + b/k dyd) [m]: the support carries load exactly where this is < 0.

    A support that has lifted off (dy > 0) carries nothing, and the damper
    never pulls the ground (k dy + b dyd > 0 means zero force). In metres, so
    the simulator can compare it with a length tolerance.
    """
    return ca.fmax(sym.dy, sym.dy + (p.b / p.k) * sym.dyd)


def mass_centre_accelerations(sym: SymbolicModel) -> dict:
    """Body -> SX 2-vector of its mass-centre acceleration, d/dt of J(q) qd, in q, qd, qdd."""
    acc = {}
    for body, c in sym.centres.items():
        r = ca.vertcat(*c)
        v = ca.jtimes(r, sym.q, sym.qd)
        acc[body] = ca.jtimes(v, sym.q, sym.qd) + ca.jtimes(v, sym.qd, sym.qdd)
    return acc


def angular_accelerations(sym: SymbolicModel) -> dict:
    """Body -> absolute angular acceleration (rotating bodies), in qd, qdd."""
    return {body: ca.jtimes(w, sym.qd, sym.qdd) for body, w in sym.omegas.items()}


def inverse_dynamics(p, sym: SymbolicModel) -> ca.SX:
    """M(q) qdd + V(q, qd) + G(q) by the d'Alembert (Kane) form, shape (n,), in q, qd, qdd.

    Q_j = sum_i m_i (a_i + g e_y) . d r_i / d q_j + sum_i J_i alpha_i d omega_i / d qd_j,
    identical to the Lagrangian left side (15) but an order of magnitude cheaper
    to evaluate and differentiate, since it reuses the mass-centre accelerations.
    """
    acc = mass_centre_accelerations(sym)
    alpha = angular_accelerations(sym)
    masses = {"base": p.m1, "boom": p.m2, "stick": p.m3, "bucket": p.m4, "payload": p.m5}
    inertias = {"base": p.J1, "boom": p.J2, "stick": p.J3, "bucket": p.J4}
    gvec = ca.vertcat(0.0, p.g)
    total = 0.0
    for body, c in sym.centres.items():
        jac = ca.jacobian(ca.vertcat(*c), sym.q)
        total += jac.T @ (masses[body] * (acc[body] + gvec))
    for body, w in sym.omegas.items():
        total += ca.jacobian(w, sym.qd).T * (inertias[body] * alpha[body])
    return total
