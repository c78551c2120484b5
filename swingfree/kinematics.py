"""Planar kinematics of the excavator: forward kinematics of every named point
and the analytic inverse kinematics of the cutting edge H with bucket angle phi.

Coordinates are exactly the paper's, ``q = [theta1, theta2, theta3, theta4,
theta5, s]``: relative joint angles (the absolute angle of a link is the
cumulative sum), counter-clockwise positive, base pitch theta1 about C1 and
base heave s. Every formula is written once against a small math backend so
it serves both numpy (vectorised numerics) and CasADi (symbolic models).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import casadi as ca
import numpy as np

from .errors import UnreachableError
from .params import ExcavatorParams

Q_NAMES = ("theta1", "theta2", "theta3", "theta4", "theta5", "s")
PASSIVE = (0, 4, 5)   #: indices of theta1, theta5, s (integrated by the simulator)
ACTUATED = (1, 2, 3)  #: indices of theta2, theta3, theta4 (prescribed by a trajectory)
POINTS = ("C1", "E", "C2", "F", "C3", "G", "C4", "H", "P", "R", "A", "B")
BODIES = ("base", "boom", "stick", "bucket", "payload")
#: mass centre of each body
BODY_CENTRES = {"base": "C1", "boom": "C2", "stick": "C3", "bucket": "C4", "payload": "R"}

NP = SimpleNamespace(cos=np.cos, sin=np.sin, atan2=np.arctan2, acos=np.arccos, sqrt=np.sqrt)
CA = SimpleNamespace(cos=ca.cos, sin=ca.sin, atan2=ca.atan2, acos=ca.acos, sqrt=ca.sqrt)


def _rot(lib, angle, lx, ly):
    """Local vector (lx, ly) rotated by ``angle``."""
    c, s = lib.cos(angle), lib.sin(angle)
    return lx * c - ly * s, lx * s + ly * c


def _add(a, b):
    return a[0] + b[0], a[1] + b[1]


def absolute_angles(q) -> dict:
    """Absolute angles [rad] of the base, boom, stick and bucket axes."""
    t1, t2, t3, t4 = q[0], q[1], q[2], q[3]
    return {"base": t1, "boom": t1 + t2, "stick": t1 + t2 + t3, "bucket": t1 + t2 + t3 + t4}


def points(p: ExcavatorParams, q, lib=NP) -> dict:
    """Positions (x, y) [m] of every named point for coordinates ``q``.

    ``q`` may be a numpy array of shape (6,) or (6, N) (then every coordinate
    is an array of N samples) or a CasADi 6-vector with ``lib=CA``.
    """
    t5, s = q[4], q[5]
    ang = absolute_angles(q)
    c1 = (0.0 * s, s)
    e = _add(c1, _rot(lib, ang["base"], p.L1x, p.L1y))
    f = _add(e, _rot(lib, ang["boom"], p.L2x, 0.0))
    g = _add(f, _rot(lib, ang["stick"], p.L3x, 0.0))
    pp = _add(g, _rot(lib, ang["bucket"] + p.delta, p.L5x, 0.0))
    return {
        "C1": c1,
        "E": e,
        "C2": _add(e, _rot(lib, ang["boom"], p.LC2x, p.LC2y)),
        "F": f,
        "C3": _add(f, _rot(lib, ang["stick"], p.LC3x, p.LC3y)),
        "G": g,
        "C4": _add(g, _rot(lib, ang["bucket"], p.LC4x, p.LC4y)),
        "H": _add(g, _rot(lib, ang["bucket"], p.L4x, 0.0)),
        "P": pp,
        "R": _add(pp, _rot(lib, ang["bucket"] + p.delta + t5, p.L6x, 0.0)),
        "A": _add(c1, _rot(lib, ang["base"], p.xA, p.yA)),
        "B": _add(c1, _rot(lib, ang["base"], p.xB, p.yB)),
    }


def sling_angle(p: ExcavatorParams, q):
    """Angle of the sling P->R from the downward vertical [rad], counter-clockwise positive.

    Zero when theta1 + theta2 + theta3 + theta4 + delta + theta5 = -90 deg. Not wrapped.
    """
    return q[0] + q[1] + q[2] + q[3] + p.delta + q[4] + math.pi / 2


def theta5_vertical(p: ExcavatorParams, q):
    """theta5 [rad] at which the payload hangs vertically for the other coordinates of ``q``."""
    return -math.pi / 2 - p.delta - (q[0] + q[1] + q[2] + q[3])


def support_deformations(p: ExcavatorParams, q, lib=NP):
    """Vertical deformations (dy_A, dy_B) [m] of the supports, equations (9)-(10).

    Negative is compression (the tyre carries load); positive means the support has lifted off.
    """
    t1, s = q[0], q[5]
    dya = s + p.yA * (lib.cos(t1) - 1.0) + p.xA * lib.sin(t1)
    dyb = s + p.yB * (lib.cos(t1) - 1.0) + p.xB * lib.sin(t1)
    return dya, dyb


def reach(p: ExcavatorParams) -> tuple[float, float]:
    """Smallest and largest distance [m] from the boom pivot E to the bucket joint G."""
    return abs(p.L2x - p.L3x), p.L2x + p.L3x


def _ik(p: ExcavatorParams, x_h, y_h, phi, lib):
    """Analytic IK in the undeformed base frame (theta1 = s = 0), stick folded below the boom."""
    gx = x_h - p.L4x * lib.cos(phi) - p.L1x
    gy = y_h - p.L4x * lib.sin(phi) - p.L1y
    c3 = (gx * gx + gy * gy - p.L2x**2 - p.L3x**2) / (2.0 * p.L2x * p.L3x)
    t3 = -lib.acos(c3)
    t2 = lib.atan2(gy, gx) - lib.atan2(p.L3x * lib.sin(t3), p.L2x + p.L3x * lib.cos(t3))
    t4 = phi - t2 - t3
    return t2, t3, t4


def inverse_kinematics(p: ExcavatorParams, x_h, y_h, phi) -> np.ndarray:
    """Actuated joint angles that put the cutting edge H at (x_h, y_h) with bucket angle phi.

    Works in the undeformed base frame (theta1 = s = 0); phi is the absolute
    bucket angle theta2 + theta3 + theta4 [rad]. Inputs broadcast.

    Returns
    -------
    numpy.ndarray
        Shape (3,) for scalar input, else (N, 3): [theta2, theta3, theta4] [rad].

    Raises
    ------
    UnreachableError
        If the bucket joint G lies outside the annulus reachable by boom and stick.
    """
    x_h, y_h, phi = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x_h, y_h, phi)))
    gx = x_h - p.L4x * np.cos(phi) - p.L1x
    gy = y_h - p.L4x * np.sin(phi) - p.L1y
    dist = np.hypot(gx, gy)
    lo, hi = reach(p)
    bad = (dist < lo) | (dist > hi) | ~np.isfinite(dist)
    if np.any(bad):
        i = int(np.flatnonzero(bad.ravel())[0])
        raise UnreachableError(
            f"point H = ({x_h.ravel()[i]:.3f}, {y_h.ravel()[i]:.3f}) m with bucket angle "
            f"phi = {math.degrees(phi.ravel()[i]):.1f} deg is unreachable: the bucket joint G is "
            f"{dist.ravel()[i]:.3f} m from the boom pivot E, the reach of boom and stick is "
            f"{lo:.3f} to {hi:.3f} m"
        )
    qa = np.stack(_ik(p, x_h, y_h, phi, NP), axis=-1)
    return qa


def inverse_kinematics_symbolic(p: ExcavatorParams, pose):
    """CasADi expression of [theta2, theta3, theta4] for a pose [x_H, y_H, phi] (no reach check)."""
    return ca.vertcat(*_ik(p, pose[0], pose[1], pose[2], CA))


def task_pose(p: ExcavatorParams, qa, lib=NP):
    """Pose [x_H, y_H, phi] of the cutting edge in the undeformed base frame for actuated angles ``qa``."""
    q = [0.0 * qa[0], qa[0], qa[1], qa[2], 0.0 * qa[0], 0.0 * qa[0]]
    h = points(p, q, lib)["H"]
    return h[0], h[1], qa[0] + qa[1] + qa[2]


def cutting_edge_for_lift_point(p: ExcavatorParams, x_p, y_p, phi):
    """(x_H, y_H) [m] of the cutting edge when the lifting point P is at (x_p, y_p) with bucket angle phi [rad].

    Undeformed base frame. Both hang off the bucket joint G: P = G + L5x e(phi + delta)
    and H = G + L4x e(phi), with e(a) = (cos a, sin a). Inputs broadcast.
    """
    gx = x_p - p.L5x * np.cos(phi + p.delta)
    gy = y_p - p.L5x * np.sin(phi + p.delta)
    return gx + p.L4x * np.cos(phi), gy + p.L4x * np.sin(phi)


def ik_rates_function(p: ExcavatorParams) -> ca.Function:
    """CasADi Function (pose, pose_d, pose_dd) -> (qa, qa_d, qa_dd) of the actuated joints.

    Pose is [x_H, y_H, phi] in the undeformed base frame. The rates come from
    the analytic task Jacobian J = d pose / d qa: qa_d = J^-1 pose_d and
    qa_dd = J^-1 (pose_dd - Jdot qa_d), exact for any smooth task-space motion.
    """
    pose, pose_d, pose_dd = (ca.SX.sym(n, 3) for n in ("pose", "pose_d", "pose_dd"))
    qa_s = ca.SX.sym("qa", 3)
    qad_s = ca.SX.sym("qad", 3)
    fk = ca.vertcat(*task_pose(p, qa_s, CA))
    jac = ca.jacobian(fk, qa_s)
    jdot_qd = ca.jtimes(jac @ qad_s, qa_s, qad_s)
    rates = ca.Function("rates", [qa_s, qad_s], [jac, jdot_qd])
    qa = inverse_kinematics_symbolic(p, pose)
    j_num, _ = rates(qa, ca.DM.zeros(3))
    qad = ca.solve(j_num, pose_d)
    _, jdq = rates(qa, qad)
    qadd = ca.solve(j_num, pose_dd - jdq)
    return ca.Function("ik_rates", [pose, pose_d, pose_dd], [qa, qad, qadd],
                       ["pose", "pose_d", "pose_dd"], ["qa", "qad", "qadd"])
