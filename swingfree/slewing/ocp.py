"""Direct collocation of the slewing lift: the NLP's blocks, its index layout and its settings.

Formulation (the planar OCP's, ``plan.transcription``, made 3-D and written in joint space):

- the four actuated joints qa = [theta2, theta3, theta4, theta0] with their rates and
  accelerations are states and their jerk the control, piecewise constant: on each interval the
  joints are exactly cubic (``motion.CubicSplineMotion``, which the simulator re-runs);
- the passive coordinates [theta1, theta5, s, phi, psi] obey the 3-D equations of motion on
  *bilateral* tyres, collocated as a second-order system (``plan.transcription.Collocation``:
  their accelerations at the collocation points are variables, the equations of motion residuals);
- per collocation point the path rows: per tipping edge M_res - z M_ov >= 0 (smooth max of each
  body's moment, as the planar rows), per tyre a compressive force N >= 0 and a deformation
  dy <= 0, which keep the bilateral model valid (all four tyres carry load);
- the end: the joints at the end pose at rest, the passive rates zero and their accelerations
  zero (static equilibrium), so neither swing angle nor the base keeps moving;
- objective: -w_stability z + w_swing mean(spherical swing energy) + w_jerk mean(jerk^2), z the
  floor of u_s^dyn, capped by the ceiling (u_s at rest in the end and start poses).

Every nonlinear term lives in one interval or at the end, so ``plan.stagenlp`` takes the exact
derivatives per block and compiles them (cached on disk by hash).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import SwingfreeError
from ..model import SCENARIO_PARAMS
from ..plan.settings import SolverOptions
from ..plan.stagenlp import Block
from ..plan.transcription import Collocation
from . import kinematics as kin3
from .model import SlewingExcavator, full_coordinates

NA = 4                      #: actuated joints
NP = len(kin3.PASSIVE)      #: passive coordinates
NX = 3 * NA + 2 * NP        #: node state: qa, qad, qadd, passive positions and rates
#: scale of each node state (decision variables are state / scale)
X_SCALE = np.r_[np.ones(NA), np.full(NA, 0.3), np.full(NA, 0.3), [0.01, 1.0, 0.01, 0.01, 0.1],
                [0.05, 0.2, 0.05, 0.05, 0.2]]
A_SCALE = np.array([0.2, 1.0, 0.2, 0.2, 1.0])  #: scale of the passive accelerations
#: path rows of a collocation point, in order, with their scaling
ROW_NAMES = tuple([f"stability-{e}" for e in kin3.EDGES] + [f"tyre-load-{s}" for s in kin3.SUPPORTS]
                  + [f"tyre-lift-{s}" for s in kin3.SUPPORTS])
ROW_SUGGESTIONS = {"stability": "lower u_min, lighten the payload or shorten the radius",
                   "tyre-load": "a tyre unloads: shorten the radius or lighten the payload (the OCP keeps all "
                                "four tyres on the ground)",
                   "tyre-lift": "a tyre lifts: shorten the radius or lighten the payload",
                   "dynamics": "lengthen t_f or relax the joint limits"}
STAB_SCALE, FORCE_SCALE, DY_SCALE, RES_SCALE = 1e-5, 1e-5, 1e2, 1e-4
#: the NLP parameters after the scenario parameters (m5, L6x, k, b): re-planning with other values never rebuilds
PARAMS = ("h", "inv_n", "w_stability", "w_swing", "w_jerk", "joint_jerk", "slew_jerk")
NPAR = len(SCENARIO_PARAMS) + len(PARAMS)


def parameter_values(model: SlewingExcavator, settings: "SlewingPlanSettings", t_f: float) -> np.ndarray:
    """The NLP parameter vector (NPAR,) of a plan of duration ``t_f`` [s] on ``model``."""
    named = {"h": t_f / settings.N, "inv_n": 1.0 / settings.N, **{k: getattr(settings, k) for k in PARAMS[2:]}}
    return np.r_[model.scenario_values, [named[k] for k in PARAMS]]


def _named(P) -> dict:
    """The scenario part and each named parameter of the NLP parameter symbol ``P``."""
    ns = len(SCENARIO_PARAMS)
    return {"sp": P[:ns], **{k: P[ns + i] for i, k in enumerate(PARAMS)}}


def _positive(owner, name, value):
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0 and np.isfinite(value)):
        raise SwingfreeError(f"{owner}.{name} must be a finite number > 0, got {value!r}")


@dataclass(frozen=True)
class SlewingPlanSettings:
    """Transcription, limits, weights and verification of the slewing planner (SI, radians)."""

    N: int = 40                   #: collocation intervals
    degree: int = 3               #: collocation polynomial degree
    scheme: str = "radau"         #: collocation points, "radau" or "legendre"
    smoothing: float = 100.0      #: smooth-max width of the body moments in the stability rows [N m]
    joint_speed: float = 0.8      #: |theta2..4_d| [rad/s]
    joint_accel: float = 1.0      #: |theta2..4_dd| [rad/s^2]
    joint_jerk: float = 3.0       #: |theta2..4_ddd| [rad/s^3]
    slew_jerk: float = 1.0        #: |theta0_ddd| [rad/s^3] (rate and acceleration limits: the machine data)
    joint_margin: float = 0.35    #: theta2..4 stay within this of the box spanned by start and end [rad]
    min_tyre_force: float = 0.0   #: every tyre's compressive force stays above this [N]
    w_stability: float = 100.0    #: weight of -z, z the floor of u_s^dyn [-]
    w_swing: float = 1.0          #: weight of the mean spherical swing energy [1/rad^2]
    w_jerk: float = 1e-2          #: weight of the mean squared normalised jerk [-]
    us_tol: float = 0.005         #: allowed |predicted - re-simulated| min u_s and slack below a floor [-]
    rest: float = 3.0             #: time re-simulated after t_f [s]
    solver: SolverOptions = field(default_factory=lambda: SolverOptions(max_iter=500))  #: IPOPT options

    def __post_init__(self):
        owner = "SlewingPlanSettings"
        for name in ("N", "degree"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= (2 if name == "N" else 1)):
                raise SwingfreeError(f"{owner}.{name} must be a whole number >= {2 if name == 'N' else 1}, "
                                     f"got {value!r}")
        if self.scheme not in ("radau", "legendre"):
            raise SwingfreeError(f"{owner}.scheme must be 'radau' or 'legendre', got {self.scheme!r}")
        for name in ("smoothing", "joint_speed", "joint_accel", "joint_jerk", "slew_jerk", "joint_margin",
                     "w_stability", "w_swing", "us_tol", "rest"):
            _positive(owner, name, getattr(self, name))
        for name in ("min_tyre_force", "w_jerk"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise SwingfreeError(f"{owner}.{name} must be a finite number >= 0, got {value!r}")


def point_function(model: SlewingExcavator, smoothing: float) -> ca.Function:
    """One collocation point: (x (NX,), a (5,), u (4,), sp (4,), z) -> residual, path rows, costs, u_s, swing.

    ``x`` unscaled node-type state, ``a`` the passive accelerations; ``residual`` the passive equations of
    motion on bilateral tyres (scaled), ``path`` the rows ``ROW_NAMES`` (scaled, each >= 0 or <= 0 as
    ``path_bounds``), ``cost_swing`` the spherical swing energy (h^2 + h_d^2 / omega^2, h the sling's
    horizontal deflection per length), ``cost_jerk`` sum u^2, ``us`` the exact u_s^dyn, ``swing`` the
    sling's angle from the downward vertical [rad].
    """
    fn = model.parametric
    x, a, u = ca.SX.sym("x", NX), ca.SX.sym("a", NP), ca.SX.sym("u", NA)
    sp, z = ca.SX.sym("sp", len(SCENARIO_PARAMS)), ca.SX.sym("z")
    qa, qad, qadd = x[0:NA], x[NA:2 * NA], x[2 * NA:3 * NA]
    xp = x[3 * NA:]
    q = full_coordinates(xp[:NP], qa)
    qd = full_coordinates(xp[NP:], qad)
    qdd = full_coordinates(a, qadd)
    q_id = fn["inverse_dynamics"](q, qd, qdd, sp)
    f_raw, _, dy, _ = fn["support_forces"](q, qd, sp)
    residual = (q_id + fn["support_jacobian"](q, sp).T @ f_raw)[list(kin3.PASSIVE)] * RES_SCALE
    us_exact, _, _, _, moments = fn["stability"](q, qd, qdd, sp)
    pos = 0.5 * (moments + ca.sqrt(moments**2 + smoothing**2))
    m_res, m_ov = ca.sum2(pos), ca.sum2(pos - moments)
    path = ca.vertcat((m_res - z * m_ov) * STAB_SCALE, -f_raw * FORCE_SCALE, dy * DY_SCALE)
    pts = fn["points"](q, sp)
    sling = (pts[kin3.POINTS.index("R"), :] - pts[kin3.POINTS.index("P"), :]).T
    sling_d = ca.jtimes(sling, q, qd)
    length, g = sp[1], model.params.planar.g
    horiz, horiz_d = ca.vertcat(sling[0], sling[2]) / length, ca.vertcat(sling_d[0], sling_d[2]) / length
    cost_swing = ca.sumsqr(horiz) + ca.sumsqr(horiz_d) * length / g
    swing = ca.atan2(ca.norm_2(horiz), -sling[1] / length)
    outs = [residual, path, cost_swing, ca.sumsqr(u), us_exact, swing]
    flat = ca.cse(ca.vertcat(*[ca.vec(o) for o in outs]))
    sizes = np.cumsum([0] + [int(o.numel()) for o in outs])
    outs = [flat[int(sizes[i]):int(sizes[i + 1])] for i in range(len(outs))]
    return ca.Function("slew_point", [x, a, u, sp, z], outs, ["x", "a", "u", "sp", "z"],
                       ["residual", "path", "cost_swing", "cost_jerk", "us", "swing"])


@dataclass(frozen=True)
class Layout:
    """Where every variable and row sits: node k's state (NX), interval k's passive accelerations
    (NP d) and jerk (NA), ...; z is the last variable. Rows: per interval the gap to the next node (NX),
    the equations of motion (NP d), the path rows per collocation point; then the end (NP)."""

    n: int                  #: intervals
    d: int                  #: collocation degree
    ix_x: np.ndarray        #: node states, (n + 1, NX)
    ix_ac: np.ndarray       #: passive accelerations, (n, NP d)
    ix_u: np.ndarray        #: jerks, (n, NA)
    ix_z: int               #: the floor z
    nw: int                 #: number of variables
    row_kind: np.ndarray    #: per row: -1 dynamics (equality), else its index in ROW_NAMES

    @classmethod
    def of(cls, n: int, d: int) -> "Layout":
        stride = NX + NP * d + NA
        nodes = np.arange(n + 1)[:, None] * stride
        stage = np.r_[np.full(NX + NP * d, -1), np.tile(np.arange(len(ROW_NAMES)), d)]
        return cls(n=n, d=d, ix_x=nodes + np.arange(NX), ix_ac=nodes[:n] + NX + np.arange(NP * d),
                   ix_u=nodes[:n] + NX + NP * d + np.arange(NA), ix_z=n * stride + NX, nw=n * stride + NX + 1,
                   row_kind=np.r_[np.tile(stage, n), np.full(NP, -1)].astype(int))

    def pack(self, xs, ac, us, z: float) -> np.ndarray:
        """Scaled variables from states ``xs`` (n + 1, NX), accelerations ``ac`` (n d, NP), jerks (n, NA), z."""
        w = np.zeros(self.nw)
        w[self.ix_x] = np.asarray(xs) / X_SCALE
        w[self.ix_ac] = (np.asarray(ac) / A_SCALE).reshape(self.n, -1)
        w[self.ix_u] = us
        w[self.ix_z] = z
        return w

    def unpack(self, w) -> dict:
        """``xs`` (n + 1, NX), ``ac`` (n d, NP), ``us`` (n, NA) and ``z`` from the scaled variables."""
        w = np.asarray(w, dtype=float)
        return {"xs": w[self.ix_x] * X_SCALE, "ac": w[self.ix_ac].reshape(self.n * self.d, NP) * A_SCALE,
                "us": np.array(w[self.ix_u]), "z": float(w[self.ix_z])}


def _stage_function(point: ca.Function, col: Collocation, lay: Layout) -> ca.Function:
    """One interval: (local variables [x_k, z, acc, u, x_k+1] scaled; P (``PARAMS``)) -> (rows, running cost)."""
    d = lay.d
    w = ca.SX.sym("w", 2 * NX + 1 + NP * d + NA)
    P = ca.SX.sym("P", NPAR)
    par = _named(P)
    sp, h, inv_n = par["sp"], par["h"], par["inv_n"]
    xk = w[0:NX] * ca.DM(X_SCALE)
    z = w[NX]
    acc = ca.reshape(w[NX + 1:NX + 1 + NP * d], NP, d) * ca.repmat(ca.DM(A_SCALE), 1, d)
    u = w[NX + 1 + NP * d:NX + 1 + NP * d + NA]
    xn = w[NX + 1 + NP * d + NA:]
    jerk_scale = ca.vertcat(par["joint_jerk"], par["joint_jerk"], par["joint_jerk"], par["slew_jerk"])
    q0, v0 = xk[3 * NA:3 * NA + NP], xk[3 * NA + NP:]
    residuals, paths, cost = [], [], 0
    for i in range(d):
        s = h * col.tau[i + 1]
        q_i = q0 + s * v0 + h**2 * (acc @ ca.DM(col.A2[i]))
        v_i = v0 + h * (acc @ ca.DM(col.A1[i]))
        x_i = ca.vertcat(_cubic(xk[:3 * NA], u, s), q_i, v_i)
        res, path, cs, _ = point(x_i, acc[:, i], u, sp, z)[0:4]
        residuals.append(res)
        paths.append(path)
        cost += col.B[i] * par["w_swing"] * cs * inv_n
    cost += par["w_jerk"] * ca.sumsqr(u / jerk_scale) * inv_n
    q1 = q0 + h * v0 + h**2 * (acc @ ca.DM(col.b2))
    v1 = v0 + h * (acc @ ca.DM(col.b1))
    gap = xn - ca.vertcat(_cubic(xk[:3 * NA], u, h), q1, v1) / ca.DM(X_SCALE)
    return ca.Function("slew_stage", [w, P], [ca.vertcat(gap, *residuals, *paths), cost])


def _terminal_function(point: ca.Function) -> ca.Function:
    """The end: (last node, z; P) -> (static equilibrium rows (NP); -w_stability z)."""
    w = ca.SX.sym("w", NX + 1)
    P = ca.SX.sym("P", NPAR)
    par = _named(P)
    res = point(w[:NX] * ca.DM(X_SCALE), ca.DM.zeros(NP), ca.DM.zeros(NA), par["sp"], w[NX])[0]
    return ca.Function("slew_terminal", [w, P], [res, -par["w_stability"] * w[NX]])


def _cubic(x, u, s):
    """(qa, qad, qadd) after time s from x = (qa, qad, qadd) (12,) under constant jerk u (4,)."""
    p, v, a = x[0:NA], x[NA:2 * NA], x[2 * NA:3 * NA]
    return ca.vertcat(p + v * s + a * s**2 / 2 + u * s**3 / 6, v + a * s + u * s**2 / 2, a + u * s)


@dataclass(frozen=True)
class SlewingTranscription:
    """The NLP of one slewing machine geometry and settings: collocation, point function, blocks, layout."""

    collocation: Collocation
    layout: Layout
    point: ca.Function
    blocks: tuple
    settings: SlewingPlanSettings

    @classmethod
    def build(cls, model: SlewingExcavator, settings: SlewingPlanSettings) -> "SlewingTranscription":
        col = Collocation.of(settings.degree, settings.scheme)
        lay = Layout.of(settings.N, settings.degree)
        point = point_function(model, settings.smoothing)
        n = lay.n
        z = np.full((n, 1), lay.ix_z)
        stage_index = np.hstack([lay.ix_x[:n], z, lay.ix_ac, lay.ix_u, lay.ix_x[1:]])
        blocks = (Block(_stage_function(point, col, lay), stage_index),
                  Block(_terminal_function(point), np.r_[lay.ix_x[n], lay.ix_z][None, :]))
        return cls(col, lay, point, blocks, settings)

    def path_bounds(self) -> tuple:
        """(lo, hi) of the path rows ``ROW_NAMES`` (scaled)."""
        ne, ns = len(kin3.EDGES), len(kin3.SUPPORTS)
        lo = np.r_[np.zeros(ne), np.full(ns, self.settings.min_tyre_force * FORCE_SCALE), np.full(ns, -np.inf)]
        hi = np.r_[np.full(ne, np.inf), np.full(ns, np.inf), np.zeros(ns)]
        return lo, hi

    def row_bounds(self) -> tuple:
        """(lbg, ubg) of every row: dynamics rows are equalities, path rows take ``path_bounds``."""
        lo, hi = self.path_bounds()
        kind = self.layout.row_kind
        return np.where(kind < 0, 0.0, lo[np.maximum(kind, 0)]), np.where(kind < 0, 0.0, hi[np.maximum(kind, 0)])

    def row_times(self, t_f: float) -> np.ndarray:
        """Time [s] of every row: a path row its collocation point's, the others their interval's end."""
        lay, col = self.layout, self.collocation
        h = t_f / lay.n
        local = np.r_[np.full(NX + NP * lay.d, 1.0), np.repeat(col.tau[1:], len(ROW_NAMES))]
        return np.r_[((np.arange(lay.n)[:, None] + local[None, :]) * h).ravel(), np.full(NP, t_f)]

    def collocation_states(self, sol: dict, t_f: float) -> tuple:
        """States (n d, NX), passive accelerations (n d, NP), jerks (n d, NA) and times (n d,) at the points."""
        lay, col = self.layout, self.collocation
        n, d, h = lay.n, lay.d, t_f / lay.n
        xs, ac, us = sol["xs"], sol["ac"], sol["us"]
        s = np.tile(col.tau[1:] * h, n)[:, None]
        xk, uk = np.repeat(xs[:n], d, axis=0), np.repeat(us, d, axis=0)
        qa, v, a = xk[:, :NA], xk[:, NA:2 * NA], xk[:, 2 * NA:3 * NA]
        act = np.hstack([qa + v * s + a * s**2 / 2 + uk * s**3 / 6, v + a * s + uk * s**2 / 2, a + uk * s])
        ak = ac.reshape(n, d, NP)
        q0, v0 = xk[:, 3 * NA:3 * NA + NP], xk[:, 3 * NA + NP:]
        qc = q0 + s * v0 + h**2 * np.einsum("ij,kjc->kic", col.A2, ak).reshape(n * d, NP)
        vc = v0 + h * np.einsum("ij,kjc->kic", col.A1, ak).reshape(n * d, NP)
        ts = (np.arange(n)[:, None] + col.tau[None, 1:]).ravel() * h
        return np.hstack([act, qc, vc]), ac, uk, ts
