"""Direct collocation of the planning problem: the NLP's blocks and its index layout.

Formulation. The actuated motion is written in task space: the pose
p = [x_H, y_H, phi] of the cutting edge (undeformed base frame), with p, p_d,
p_dd as states and the jerk as control, so the joint angles and rates follow
exactly from the analytic IK (``kinematics.ik_rates_function``). With
piecewise-constant jerk the task states are exactly cubic on each interval.
The passive coordinates theta1, theta5, s obey the split (16) with bilateral
supports; the rows N_A, N_B >= 0 and dy_A, dy_B <= 0 at every collocation
point keep that model valid. They are collocated as a second-order system:
their accelerations at the collocation points are the variables, the equations
of motion are residuals there, and positions and rates are the exact integrals
of the interpolated acceleration (``Collocation``). Every nonlinear term lives
in one interval (the stage block) or at the end (the terminal block), which is
what ``stagenlp`` needs to take exact derivatives per block.

``Transcription`` is built once per machine geometry and settings and is
immutable: it gives the bounds of a request, packs a guess and unpacks a
solution, all through one index layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .. import kinematics as kin
from ..model import SCENARIO_PARAMS, Excavator
from ..scene import FACES
from ..stability import restoring_overturning
from .request import PathMode, PlanRequest
from .rows import (
    CONSTANTS,
    PATH_ROWS,
    BoundsContext,
    NamedVector,
    ParameterLayout,
    PointValues,
    passive_indices,
    path_bounds,
    path_expressions,
    path_rows,
)
from .stagenlp import Block

NX = 15  #: state: p (3), p_d (3), p_dd (3), passive xp (6)
NU = 3   #: control: task jerk
#: scale of each state (decision variables are state / scale)
X_SCALE = np.array([1, 1, 1, 1, 1, 1, 1, 1, 1, 0.01, 0.1, 0.01, 0.05, 0.2, 0.05])
#: scale of the passive accelerations (algebraic variables)
A_SCALE = np.array([0.2, 1.0, 0.2])


@dataclass(frozen=True)
class Collocation:
    """Second-order collocation on one interval, local time tau in [0, 1].

    The passive accelerations at the d collocation points define a polynomial
    of degree d - 1 (the Lagrange interpolant); velocity and position are its
    exact first and second integrals from the interval's start state:
    v(tau) = v0 + h sum_j a_j L1_j(tau), q(tau) = q0 + h tau v0 + h^2 sum_j a_j L2_j(tau).
    """

    tau: np.ndarray  #: 0 and the collocation points, shape (d + 1,)
    A1: np.ndarray   #: L1_j(tau_i), shape (d, d)
    A2: np.ndarray   #: L2_j(tau_i), shape (d, d)
    b1: np.ndarray   #: L1_j(1), shape (d,)
    b2: np.ndarray   #: L2_j(1), shape (d,)
    B: np.ndarray    #: quadrature weights of the collocation points, shape (d,)

    @classmethod
    def of(cls, degree: int, scheme: str) -> "Collocation":
        """The collocation of ``degree`` at the points of ``scheme`` ("radau" or "legendre")."""
        pts = np.asarray(ca.collocation_points(degree, scheme))
        d = degree
        A1, A2, b1, b2, B = np.zeros((d, d)), np.zeros((d, d)), np.zeros(d), np.zeros(d), np.zeros(d)
        for j in range(d):
            basis = np.polynomial.Polynomial([1.0])
            for r in range(d):
                if r != j:
                    basis *= np.polynomial.Polynomial([-pts[r], 1.0]) / (pts[j] - pts[r])
            L1 = basis.integ(lbnd=0.0)
            L2 = L1.integ(lbnd=0.0)
            A1[:, j], A2[:, j], b1[j], b2[j], B[j] = L1(pts), L2(pts), L1(1.0), L2(1.0), L1(1.0)
        return cls(np.append(0.0, pts), A1, A2, b1, b2, B)


def cubic(x, u, s):
    """Task state (p, p_d, p_dd), 9 values, after time s from x = (p, p_d, p_dd) under constant jerk u."""
    p, v, a = x[0:3], x[3:6], x[6:9]
    return ca.vertcat(p + v * s + a * s**2 / 2 + u * s**3 / 6, v + a * s + u * s**2 / 2, a + u * s)


def point_function(model: Excavator, smoothing: float, rows: tuple = PATH_ROWS, scene_size: int = 0) -> ca.Function:
    """One collocation point, in implicit form: (x, a, u, sp, z, c, sc) -> residual, path, costs, u_s, swing.

    The passive accelerations ``a`` are algebraic variables and the equations of
    motion (15) of theta1, theta5, s are residuals, written with the cheap
    d'Alembert inverse dynamics. ``path`` stacks ``rows``; ``c`` is the constants
    part of the NLP parameters (``rows.CONSTANTS``), ``sc`` its scene part.
    """
    m, fn = model, model.parametric
    x, a, u = ca.SX.sym("x", NX), ca.SX.sym("a", 3), ca.SX.sym("u", NU)  # a: [theta1_dd, theta5_dd, s_dd]
    sp, z, c = ca.SX.sym("sp", len(SCENARIO_PARAMS)), ca.SX.sym("z"), ca.SX.sym("c", len(CONSTANTS))
    sc = ca.SX.sym("sc", scene_size)
    named = NamedVector(CONSTANTS, c)
    p, pd, pdd, xp = x[0:3], x[3:6], x[6:9], x[9:15]
    qa, qad, qadd = m.ik_rates(p, pd, pdd)
    q = ca.vertcat(xp[0], qa, xp[1], xp[2])
    qd = ca.vertcat(xp[3], qad, xp[4], xp[5])
    qdd = ca.vertcat(a[0], qadd, a[1], a[2])
    q_id = fn["inverse_dynamics"](q, qd, qdd, sp)
    f_raw, _, dy, _ = fn["support_forces"](q, qd, sp)
    residual = (q_id + fn["support_jacobian"](q, sp).T @ f_raw)[list(kin.PASSIVE)] * 1e-4
    us_exact, _, _, moments = fn["stability"](q, qd, qdd, sp)
    res, ov = restoring_overturning(moments, smoothing)
    psi_raw = kin.sling_angle(m.params, q)
    psi = ca.atan2(ca.sin(psi_raw), ca.cos(psi_raw))  # wrapped: theta5 is kept in (-pi, pi]
    psi_d = qd[0] + qd[1] + qd[2] + qd[3] + qd[4]
    gx = p[0] - m.params.L4x * ca.cos(p[2]) - m.params.L1x
    gy = p[1] - m.params.L4x * ca.sin(p[2]) - m.params.L1y
    points = _world_points(m.params, q, sp[1]) if scene_size else None
    values = PointValues(x=x, z=z, restoring=res, overturning=ov, f_raw=f_raw, dy=dy, qad=qad, tau=q_id[1:4],
                         reach2=gx**2 + gy**2, c=named, points=points, scene=sc, qa=qa)
    jerk_scale = ca.vertcat(named["task_jerk"], named["task_jerk"], named["phi_jerk"])
    outs = [residual, path_expressions(values, rows), psi**2 + psi_d**2 / (m.params.g / sp[1]),
            ca.sumsqr(u / jerk_scale), us_exact, psi]
    cse = ca.cse(ca.vertcat(*[ca.vec(o) for o in outs]))
    sizes = np.cumsum([0] + [int(o.numel()) for o in outs])
    outs = [cse[int(sizes[i]):int(sizes[i + 1])] for i in range(len(outs))]
    return ca.Function("point", [x, a, u, sp, z, c, sc], outs, ["x", "a", "u", "sp", "z", "c", "sc"],
                       ["residual", "path", "cost_swing", "cost_jerk", "us", "psi"])


def _world_points(params, q, sling_length) -> dict:
    """H, P and R (the payload, on a sling of ``sling_length``) in the world frame, each a CasADi 2-vector."""
    pts = kin.points(params, q, kin.CA)
    angle = q[0] + q[1] + q[2] + q[3] + params.delta + q[4]
    p = ca.vertcat(*pts["P"])
    return {"H": ca.vertcat(*pts["H"]), "P": p, "R": p + sling_length * ca.vertcat(ca.cos(angle), ca.sin(angle))}


@dataclass(frozen=True)
class Layout:
    """Where every decision variable and constraint row sits in the NLP.

    Variables node after node: node k's state (``nx``: the task state and one
    passive state per sling length), then interval k's passive accelerations
    (3 d per sling length) and jerk (3); z and T are the last two variables.
    """

    n: int                  #: intervals
    d: int                  #: collocation degree
    n_models: int           #: sling lengths (1 + the robust errors)
    ix_x: np.ndarray        #: state variables, shape (n + 1, nx)
    ix_ac: np.ndarray       #: passive accelerations, shape (n, 3 d n_models)
    ix_u: np.ndarray        #: jerk, shape (n, 3)
    ix_z: int               #: the floor z
    ix_T: int               #: the duration T
    nw: int                 #: number of variables
    row_kind: np.ndarray    #: per constraint row: -1 dynamics (equalities), else its index in the path rows
    xscale: np.ndarray      #: scale of a node's variables, shape (nx,)

    @property
    def nx(self) -> int:
        return 9 + 6 * self.n_models

    @classmethod
    def of(cls, n: int, d: int, n_models: int, rows: tuple = PATH_ROWS) -> "Layout":
        nx = 9 + 6 * n_models
        stride = nx + 3 * d * n_models + NU
        nodes = np.arange(n + 1)[:, None] * stride
        passive = passive_indices(rows)
        point_kind = np.r_[np.arange(len(rows)), np.tile(passive, n_models - 1)].astype(int)
        stage_kind = np.r_[np.full(nx + 3 * d * n_models, -1), np.tile(point_kind, d)]
        return cls(n=n, d=d, n_models=n_models, ix_x=nodes + np.arange(nx),
                   ix_ac=nodes[:n] + nx + np.arange(3 * d * n_models),
                   ix_u=nodes[:n] + nx + 3 * d * n_models + np.arange(NU),
                   ix_z=n * stride + nx, ix_T=n * stride + nx + 1, nw=n * stride + nx + 2,
                   row_kind=np.r_[np.tile(stage_kind, n), np.full(3 * n_models, -1)],
                   xscale=np.concatenate([X_SCALE[:9]] + [X_SCALE[9:]] * n_models))

    def expand(self, x) -> np.ndarray:
        """States [task 9, passive 6] (last axis) with the passive part repeated for every sling length."""
        x = np.asarray(x, dtype=float)
        return np.concatenate([x[..., :9]] + [x[..., 9:15]] * self.n_models, axis=-1)

    def pack(self, xs, ac, us, z: float, t_f: float) -> np.ndarray:
        """Scaled variables from nominal states ``xs`` (n + 1, 15), accelerations ``ac`` (n d, 3),
        jerk ``us`` (n, 3), z and t_f; every sling length starts from the nominal guess."""
        w = np.zeros(self.nw)
        w[self.ix_x] = self.expand(xs) / self.xscale
        w[self.ix_ac] = np.tile((np.asarray(ac) / A_SCALE).reshape(self.n, -1), (1, self.n_models))
        w[self.ix_u] = us
        w[self.ix_z], w[self.ix_T] = z, t_f
        return w

    def unpack(self, w) -> dict:
        """The nominal solution: ``xs`` (n + 1, 15), ``ac`` (n d, 3), ``us`` (n, 3), ``z``, ``t_f``."""
        xs = (w[self.ix_x] * self.xscale)[:, :NX]
        ac = w[self.ix_ac][:, :3 * self.d].reshape(self.n * self.d, 3) * A_SCALE
        return {"xs": xs, "ac": ac, "us": np.array(w[self.ix_u]), "z": float(w[self.ix_z]),
                "t_f": float(w[self.ix_T])}


def state_bounds(req: PlanRequest, limits) -> tuple:
    """Bounds of the nodes' states (lo, hi, each (15,)), of the jerk (ulo, uhi, each (3,)) and the end state (9,)."""
    (_, y_s, phi_s), (xf, yf, pf) = req.start_pose, req.end_pose
    lo, hi = np.full(NX, -np.inf), np.full(NX, np.inf)
    ylo, yhi = min(y_s, yf), max(y_s, yf)
    plo, phi_ = min(phi_s, pf), max(phi_s, pf)
    dphi = 0.0 if req.mode is PathMode.PAPER else req.dphi
    if req.mode in (PathMode.PAPER, PathMode.LINE):
        xlo = xhi = xf
    elif req.mode is PathMode.CORRIDOR:
        xlo, xhi = xf - req.corridor_width, xf + req.corridor_width
    else:
        xlo, xhi, ylo, yhi = -np.inf, np.inf, -np.inf, np.inf
    lo[0:3], hi[0:3] = [xlo, ylo, plo - dphi], [xhi, yhi, phi_ + dphi]
    speed = np.array([limits.task_speed, limits.task_speed, limits.phi_speed])
    accel = np.array([limits.task_accel, limits.task_accel, limits.phi_accel])
    lo[3:6], hi[3:6], lo[6:9], hi[6:9] = -speed, speed, -accel, accel
    uhi = np.array([limits.task_jerk, limits.task_jerk, limits.phi_jerk])
    ulo = -uhi
    for i in (0, 2):  # a coordinate fixed in place has no rate, acceleration or jerk
        if lo[i] == hi[i]:
            lo[[i + 3, i + 6]] = hi[[i + 3, i + 6]] = 0.0
            ulo[i] = uhi[i] = 0.0
    end = np.concatenate([[xf, yf, pf], np.zeros(6)])
    return lo, hi, ulo, uhi, end


@dataclass(frozen=True)
class Transcription:
    """The NLP of one machine geometry and settings: collocation, blocks, layout and parameters."""

    collocation: Collocation    #: the interval's collocation
    layout: Layout              #: variable and row indices
    params: ParameterLayout     #: named NLP parameters
    errors: tuple               #: relative sling-length error of the nominal (0) and each extra sling length
    point: ca.Function          #: one collocation point (``point_function``)
    blocks: tuple               #: the stage and terminal ``stagenlp.Block``
    reach: tuple                #: (inner, outer) radius of the boom+stick annulus [m]
    rows: tuple = PATH_ROWS     #: the path rows of a collocation point
    slots: int = 0              #: scene polygons the clearance rows have room for
    mass_errors: tuple = ()     #: relative payload-mass error of each extra model after the sling lengths

    @classmethod
    def build(cls, model: Excavator, n: int, degree: int, scheme: str, smoothing: float,
              robust_sling: tuple = (), slots: int = 0, robust_mass: tuple = (),
              hydraulics=None) -> "Transcription":
        col = Collocation.of(degree, scheme)
        errors = (0.0, *robust_sling)
        rows = path_rows(slots, FACES, hydraulics)
        layout = Layout.of(n, degree, len(errors) + len(robust_mass), rows)
        params = ParameterLayout(len(robust_sling), len(robust_mass), slots * FACES * 3 + 1 if slots else 0)
        point = point_function(model, smoothing, rows, params.scene_size)
        node = np.hstack([layout.ix_x, np.full((n + 1, 2), [layout.ix_z, layout.ix_T])])
        stage_index = np.hstack([node[:n], layout.ix_ac, layout.ix_u, layout.ix_x[1:]])
        passive = passive_indices(rows)
        blocks = (Block(_stage_function(point, col, layout, params, passive), stage_index),
                  Block(_terminal_function(point, layout, params), node[n][None, :]))
        return cls(col, layout, params, errors, point, blocks, tuple(kin.reach(model.params)), rows, slots,
                   tuple(robust_mass))

    def bounds(self, req: PlanRequest, limits, x0, ceiling: float) -> dict:
        """Bounds of the variables and rows of ``req`` from the start state ``x0`` (15,).

        Returns ``lbx``, ``ubx`` (nw,), ``lbg``, ``ubg`` (all rows) and ``keep``: the
        rows bounded for this request (the others are left out of the NLP).
        """
        lay = self.layout
        lo, hi, ulo, uhi, end = state_bounds(req, limits)
        lbx_s = np.tile(lay.expand(lo) / lay.xscale, (lay.n + 1, 1))
        ubx_s = np.tile(lay.expand(hi) / lay.xscale, (lay.n + 1, 1))
        lbx_s[0] = ubx_s[0] = lay.expand(x0) / lay.xscale  # every sling length starts from the same state
        lbx_s[lay.n, :3] = ubx_s[lay.n, :3] = end[:3]
        lbx_s[lay.n, 3:9] = ubx_s[lay.n, 3:9] = 0.0
        rates = (9 + 6 * np.arange(lay.n_models)[:, None] + np.arange(3, 6)).ravel()
        lbx_s[lay.n, rates] = ubx_s[lay.n, rates] = 0.0
        lbx, ubx = np.full(lay.nw, -np.inf), np.full(lay.nw, np.inf)
        lbx[lay.ix_x], ubx[lay.ix_x] = lbx_s, ubx_s
        lbx[lay.ix_u], ubx[lay.ix_u] = np.tile(ulo, (lay.n, 1)), np.tile(uhi, (lay.n, 1))
        lbx[lay.ix_z], ubx[lay.ix_z] = (req.u_min if req.u_min is not None else 0.0), ceiling
        lbx[lay.ix_T], ubx[lay.ix_T] = req.t_f_bounds if req.free_time else (req.t_f, req.t_f)
        scene = req.scene
        ctx = BoundsContext(limits, self.reach, lo, hi, clearance=req.clearance if scene is not None else None,
                            used_slots=len(scene.polygons) if scene is not None else 0)
        plo, phi = path_bounds(ctx, self.rows)
        kind = lay.row_kind  # dynamics rows are equalities, path rows take their point's bounds
        lbg = np.where(kind < 0, 0.0, plo[kind])
        ubg = np.where(kind < 0, 0.0, phi[kind])
        return {"lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg, "keep": np.isfinite(lbg) | np.isfinite(ubg),
                "end": end}

    def row_times(self, t_f: float, t0: float = 0.0) -> np.ndarray:
        """The time [s] of every NLP row (a path row: its collocation point; a gap or the end: the interval's end)."""
        lay = self.layout
        h = t_f / lay.n
        n_point = (lay.row_kind.size - 3 * lay.n_models) // lay.n - (lay.nx + 3 * lay.d * lay.n_models)
        per_point = n_point // lay.d
        local = np.r_[np.full(lay.nx + 3 * lay.d * lay.n_models, 1.0), np.repeat(self.collocation.tau[1:], per_point)]
        stage = (np.arange(lay.n)[:, None] + local[None, :]) * h
        return t0 + np.r_[stage.ravel(), np.full(3 * lay.n_models, t_f)]

    def collocation_states(self, sol: dict) -> tuple:
        """States (n d, 15), accelerations (n d, 3) and jerk (n d, 3) of the nominal model at the collocation points."""
        lay, col = self.layout, self.collocation
        n, d = lay.n, lay.d
        xs, ac, us = sol["xs"], sol["ac"], sol["us"]
        h = sol["t_f"] / n
        s = np.tile(col.tau[1:] * h, n)[:, None]
        xk, uk = np.repeat(xs[:n, 0:9], d, axis=0), np.repeat(us, d, axis=0)
        p, v, acc = xk[:, 0:3], xk[:, 3:6], xk[:, 6:9]
        task = np.hstack([p + v * s + acc * s**2 / 2 + uk * s**3 / 6, v + acc * s + uk * s**2 / 2, acc + uk * s])
        ak = ac.reshape(n, d, 3)
        q0, v0 = np.repeat(xs[:n, 9:12], d, axis=0), np.repeat(xs[:n, 12:15], d, axis=0)
        qc = q0 + s * v0 + h**2 * np.einsum("ij,kjc->kic", col.A2, ak).reshape(n * d, 3)
        vc = v0 + h * np.einsum("ij,kjc->kic", col.A1, ak).reshape(n * d, 3)
        return np.hstack([task, qc, vc]), ac, uk


def _sling_params(params: ParameterLayout, P, m: int):
    """Scenario parameters of model m: the nominal ones, then per extra model the sling length or the
    payload mass scaled by its error (NLP parameters)."""
    sp = params.scenario(P)
    if m == 0:
        return sp
    if m > params.n_errors:
        return ca.vertcat(sp[0] * (1 + params.mass_error(P, m - params.n_errors)), sp[1], sp[2], sp[3])
    return ca.vertcat(sp[0], sp[1] * (1 + params.sling_error(P, m)), sp[2], sp[3])


def _stage_function(point: ca.Function, col: Collocation, lay: Layout, params: ParameterLayout,
                    passive: list) -> ca.Function:
    """One interval: (local variables, NLP parameters) -> (constraints, running cost).

    Local variables (scaled): the interval's start node (``nx``), z and T, the
    passive accelerations at its collocation points ((3, d) per sling length),
    its jerk (3), and the next node. Constraint rows: the gap to the next node
    (``nx``), the equations of motion (3 d per sling length), then per
    collocation point its path rows (all of them for the nominal sling, the
    ``passive`` ones for each other length).
    """
    d, nx, mm = lay.d, lay.nx, lay.n_models
    n_acc = 3 * d * mm
    w = ca.SX.sym("w", 2 * nx + 2 + n_acc + NU)
    P = ca.SX.sym("P", params.size)
    named = params.named(P)
    xs, z, T = w[0:nx], w[nx], w[nx + 1]
    acc_all = w[nx + 2:nx + 2 + n_acc]
    u = w[nx + 2 + n_acc:nx + 2 + n_acc + NU]
    xn = w[nx + 2 + n_acc + NU:]
    inv_n, c, sc = named["inv_n"], params.constants(P), params.scene(P)
    h = T * inv_n
    scale = ca.DM(lay.xscale)
    ends, residuals, paths, cost = [], [], [[] for _ in range(d)], 0
    for m in range(mm):
        sp_m = _sling_params(params, P, m)
        o = 9 + 6 * m
        q0, v0 = xs[o:o + 3] * scale[o:o + 3], xs[o + 3:o + 6] * scale[o + 3:o + 6]
        acc = ca.reshape(acc_all[3 * d * m:3 * d * (m + 1)], 3, d) * ca.repmat(ca.DM(A_SCALE), 1, d)
        for i in range(d):
            q_i = q0 + h * col.tau[i + 1] * v0 + h**2 * (acc @ ca.DM(col.A2[i]))
            v_i = v0 + h * (acc @ ca.DM(col.A1[i]))
            x_i = ca.vertcat(cubic(xs[0:9], u, col.tau[i + 1] * h), q_i, v_i)
            res, path, cs, cj = point(x_i, acc[:, i], u, sp_m, z, c, sc)[0:4]
            residuals.append(res)
            paths[i].append(path if m == 0 else path[passive])
            cost += col.B[i] * named["w_swing"] * cs * inv_n / mm
            if m == 0:
                cost += col.B[i] * named["w_jerk"] * cj * inv_n
        q1 = q0 + h * v0 + h**2 * (acc @ ca.DM(col.b2))
        v1 = v0 + h * (acc @ ca.DM(col.b1))
        ends += [q1 / scale[o:o + 3], v1 / scale[o + 3:o + 6]]
    gap = xn - ca.vertcat(cubic(xs[0:9], u, h), *ends)
    g = ca.vertcat(gap, *residuals, *[r for rows in paths for r in rows])
    return ca.Function("stage", [w, P], [g, cost])


def _terminal_function(point: ca.Function, lay: Layout, params: ParameterLayout) -> ca.Function:
    """The end: (last node, z, T; NLP parameters) -> (rest in equilibrium, 3 per sling length; linear objective)."""
    nx = lay.nx
    w = ca.SX.sym("w", nx + 2)
    P = ca.SX.sym("P", params.size)
    named = params.named(P)
    z, T, ft = w[nx], w[nx + 1], named["free_time"]
    x = w[0:nx] * ca.DM(lay.xscale)
    res = []
    for m in range(lay.n_models):
        x_m = ca.vertcat(x[0:9], x[9 + 6 * m:15 + 6 * m])
        res.append(point(x_m, ca.DM.zeros(3), ca.DM.zeros(NU), _sling_params(params, P, m), z,
                         params.constants(P), params.scene(P))[0])
    obj = (1 - ft) * (-named["w_stability"] * z) + ft * named["w_time"] * T
    return ca.Function("terminal", [w, P], [ca.vertcat(*res), obj])
