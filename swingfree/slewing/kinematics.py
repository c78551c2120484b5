"""Kinematics of the slewing machine, symbolic (CasADi SX).

Coordinates (the planar paper's six first, so that they keep their indices)::

    q = [theta1, theta2, theta3, theta4, theta5, s, phi, theta0, psi]

theta1 base pitch and s base heave as in the paper, phi base roll, theta0 the
slew angle of the upper structure, theta2..theta4 boom, stick, bucket (in the
boom plane), theta5 the sling's angle in the bucket's plane (the paper's) and
psi its tilt out of that plane. World axes: x forward, y up, z = x cross y
(right). The base (undercarriage) turns as R_b = Rz(theta1) Rx(phi) about C1 =
(0, s, 0); it neither surges, sways nor yaws (the ground holds it, as the
planar model holds C1 horizontally). The upper structure turns about the base's
vertical axis through (slew_axis_x, 0, 0): R_u = R_b Ry(theta0) (positive slew
turns the boom to the left). The sling direction is

    d = R_bucket Rz(delta + theta5) Ry(-psi) e_x

two successive rotations, about the boom plane's normal and then about the
in-plane axis normal to the sling: regular at the vertical rest state (where
theta5 and psi move the payload along two orthogonal horizontal directions);
singular only with the sling horizontal across the plane (|psi| = 90 deg).
"""

from __future__ import annotations

import casadi as ca

from .params import SlewingParams

Q_NAMES = ("theta1", "theta2", "theta3", "theta4", "theta5", "s", "phi", "theta0", "psi")
N = len(Q_NAMES)
PASSIVE = (0, 4, 5, 6, 8)   #: theta1, theta5, s, phi, psi (integrated)
ACTUATED = (1, 2, 3, 7)     #: theta2, theta3, theta4, theta0 (prescribed)
PLANAR = (0, 1, 2, 3, 4, 5)  #: the planar paper's coordinates
#: bodies with their mass; undercarriage and upper structure together are the planar "base"
BODIES = ("undercarriage", "upper", "boom", "stick", "bucket", "payload")
ROTATING = BODIES[:-1]
#: support names in the order of the polygon's boundary; edge i runs from SUPPORTS[i] to SUPPORTS[i + 1]
SUPPORTS = ("BL", "BR", "AR", "AL")
EDGES = ("front", "right", "rear", "left")
#: named points of ``frames``, in this order
POINTS = ("C1", "S", "E", "F", "G", "H", "P", "R", *SUPPORTS)


def rot_x(a) -> ca.SX:
    """Rotation matrix about x by ``a`` [rad]."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.blockcat([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a) -> ca.SX:
    """Rotation matrix about y by ``a`` [rad]."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.blockcat([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a) -> ca.SX:
    """Rotation matrix about z by ``a`` [rad]."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.blockcat([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _v(x, y, z=0.0) -> ca.SX:
    return ca.vertcat(x, y, z)


def frames(sp: SlewingParams, q) -> tuple[dict, dict, dict]:
    """Rotations, mass centres and named points of the machine for coordinates ``q`` (SX 9-vector).

    Returns
    -------
    rotations : dict
        Rotating body -> R (3, 3), body axes to world.
    centres : dict
        Body -> mass centre (3,) [m] in the world.
    points : dict
        Name -> position (3,) [m]: C1, S (slew axis at C1's height), E, F, G, H, P, R and the supports.
    """
    p = sp.planar
    t1, t2, t3, t4, t5, s, phi, t0, psi = (q[i] for i in range(N))
    c1 = _v(0.0, s, 0.0)
    r_b = rot_z(t1) @ rot_x(phi)
    r_u = r_b @ rot_y(t0)
    slew = c1 + r_b @ _v(sp.slew_axis_x, 0.0)
    r_2 = r_u @ rot_z(t2)
    r_3 = r_2 @ rot_z(t3)
    r_4 = r_3 @ rot_z(t4)
    e = slew + r_u @ _v(p.L1x - sp.slew_axis_x, p.L1y)
    f = e + r_2 @ _v(p.L2x, 0.0)
    g = f + r_3 @ _v(p.L3x, 0.0)
    r_p = r_4 @ rot_z(p.delta)
    lift = g + r_p @ _v(p.L5x, 0.0)
    sling = r_p @ rot_z(t5) @ rot_y(-psi)
    payload = lift + sling @ _v(p.L6x, 0.0)
    rotations = {"undercarriage": r_b, "upper": r_u, "boom": r_2, "stick": r_3, "bucket": r_4}
    c_uc = sp.uc_centre()
    centres = {
        "undercarriage": c1 + r_b @ _v(c_uc[0], c_uc[1]),
        "upper": slew + r_u @ _v(sp.x_up - sp.slew_axis_x, sp.y_up),
        "boom": e + r_2 @ _v(p.LC2x, p.LC2y),
        "stick": f + r_3 @ _v(p.LC3x, p.LC3y),
        "bucket": g + r_4 @ _v(p.LC4x, p.LC4y),
        "payload": payload,
    }
    points = {"C1": c1, "S": slew, "E": e, "F": f, "G": g, "H": g + r_4 @ _v(p.L4x, 0.0), "P": lift, "R": payload}
    for name, (x, y, z) in sp.supports().items():
        points[name] = c1 + r_b @ _v(x, y, z)
    return rotations, centres, points


def support_deformations(sp: SlewingParams, points: dict) -> ca.SX:
    """Vertical deformations of the four tyres (order SUPPORTS) [m], negative in compression (the paper's (9)-(10))."""
    rest = sp.supports()
    return ca.vertcat(*[points[name][1] - rest[name][1] for name in SUPPORTS])


def body_inertias(sp: SlewingParams) -> dict:
    """Rotating body -> inertia tensor (3, 3) [kg m^2] about its centre, in its own axes."""
    return {"undercarriage": sp.uc_inertia(), "upper": sp.up_inertia(),
            **{b: sp.link_inertia(b) for b in ("boom", "stick", "bucket")}}


def body_masses(sp: SlewingParams) -> dict:
    """Body -> mass [kg]."""
    p = sp.planar
    return {"undercarriage": sp.m_uc, "upper": sp.m_up, "boom": p.m2, "stick": p.m3, "bucket": p.m4,
            "payload": p.m5}
