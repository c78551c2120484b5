"""The controller's whole update as one CasADi Function, generated as C (#19).

``build_update`` makes ``sf_controller_update(k, measurement, memory) -> (command, memory, diagnostics)``:

1. **The estimator**: the extended Kalman filter of ``estimate.ParameterEstimator`` (the same state, prior,
   noise, gust gate, state-only rule and Joseph-form update) written as CasADi expressions: the predict
   through the commanded periods since the last measurement (the sensors' fixed delay), the update, the
   forecast to the present. The arm is the commanded chain (the set-points are led by the told lag).
2. **The linearisation about the plan**: the plan's period model (``stepmodel``) rolled out on the told
   machine, its Jacobians in the state, the jerk and the relative parameter errors, the outputs and their
   Jacobians, the swing's cost-to-go after t_f, all per period — data baked into the Function (a CasADi
   linear interpolant over the period index, exact at the integers). The estimated parameters enter to
   first order (``P e``, ``D e``).
3. **Condensing** over a receding window of ``horizon`` periods (MX matrix products), the QP declared by
   name (``qp.NamedQP``), solved by a fixed number of interior-point iterations (``qp.ipm``).
4. **The last guard**: the jerk clipped to its limits, the correction halved or dropped if the period would
   break a task bound, the reach or a joint speed; the dead-beat landing after t_f; the brake on a sensor
   failure.

States, inputs and outputs are named (``STATE_NAMES``, ``INPUT_NAMES``, ``stepmodel.OUTPUTS``) and so are the
memory, the command and the diagnostics (``qp.Layout``). Memory is one fixed-size vector; the iteration
count is fixed: the generated C has static memory and a bounded run time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import SwingfreeError
from .estimate import BIAS, MEASURED, NE, NS, NXP, SWING_RATE
from .linear import tail_weight
from .mpc import PSI_REF, TASK_REF, MPCSettings
from .qp import BIG, IPMSettings, Layout
from .stepmodel import NTH, NU, NY, NZ, StepModel, rest_state

STATE_NAMES = ("x_H", "y_H", "phi", "x_H_d", "y_H_d", "phi_d", "x_H_dd", "y_H_dd", "phi_dd",
               "theta1", "theta5", "s", "theta1_d", "theta5_d", "s_d")  #: the period state z, by name
INPUT_NAMES = ("x_H_ddd", "y_H_ddd", "phi_ddd")  #: the task jerk u
MEASUREMENT_NAMES = ("pitch", "pitch_rate", "swing", "theta2", "theta3", "theta4")  #: the update's measurement
#: one period of the plan's table (the linearisation about the plan)
ROW = Layout([("zl", NZ), ("A", (NZ, NZ)), ("B", (NZ, NU)), ("Pe", (NZ, NTH)), ("d", NZ), ("y", NY),
              ("C", (NY, NZ)), ("De", (NY, NTH)), ("uref", NU), ("dulo", NU), ("duhi", NU), ("Wf", (NZ, NZ)),
              ("Ee", (NZ, NTH)), ("psi_target", 1), ("active", 1)])
#: one command: the task state at its start, its jerk, the set-points' lead [s] and its rate [s/s]
CMD = Layout([("task", 9), ("jerk", NU), ("lead", 1), ("lead_rate", 1)])
DIAG = Layout([("lag", 1), ("theta", NTH), ("sigma", NTH), ("bias", 1), ("xp", NXP), ("status", 1), ("slack", 2),
               ("primal", 1), ("us_min", 1), ("n_min", 1), ("ceiling", 1), ("ceiling_low", 1), ("warn", 1),
               ("stop", 1), ("reasons", 1),
               ("guarded", 1), ("learn", 1), ("gust", 1), ("tracking", 1)])
#: the diagnostics' status codes
STATUS = ("solved", "inaccurate", "soft", "frozen", "failed")
ARM_SUBSTEP = 0.01  #: the Python filter's piece of a lagging arm [s]: its process noise is added per piece
#: a jerk correction bound this far [in units of the jerk limit] is none (periods after t_f, where the
#: correction does nothing; the QP solver needs finite bounds of a moderate size)
FAR = 1e3
BRAKE_PERIODS = 6   #: the brake of a failed sensor: dead-beat over this many periods, clipped to the limits
#: the landing after t_f: dead-beat to the plan's end at rest by period K + this (at least 3 periods), re-planned
#: every period and clipped to the jerk limits (``controller.LANDING``, the Python controller's)
LANDING_PERIODS = 20


def _pos_int(owner, name, v):
    if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
        raise SwingfreeError(f"{owner}.{name} = {v!r}: expected a whole number >= 1")


@dataclass(frozen=True)
class GeneratedSettings:
    """The generated controller's window, QP and solver (the MPC's weights and margins come from ``mpc``)."""

    horizon: int = 24                 #: periods of the receding window (24 at 20 Hz: 1.2 s)
    #: periods per jerk block from period k + 1 (sum horizon - 1; (1, 1, 1, 2, 2, 4, 4, 8) until session 7: its single
    #: periods bang-banged between the jerk limits in the last second, measured worse on the corners)
    blocks: tuple = (4, 4, 4, 4, 4, 3)
    row_every: int = 4                #: constraint and cost rows every this many periods of the window
    w_path: float = 0.0               #: weight of the mean square swing deviation from the plan's, in 1 mrad
    relinearise: bool = False         #: the window's model relinearised about the plan on the estimated machine
    #: every update (False: the plan's linearisation on the told machine baked as data, the estimate to first
    #: order; measured better and faster on the real bench, docs/generated_controller.md)
    rollout: bool = False             #: the window's model relinearised every update about the rollout of the
    #: period model from the estimated state on the estimated machine with the last update's corrections (a
    #: real-time iteration, as the Python MPC's; measured not better on the real bench's corners and 1.3x slower,
    #: docs/generated_controller.md; False: ``relinearise`` or the baked linearisation)
    speed_rows: bool = False          #: joint-speed rows in the QP (False: the last guard alone keeps them)
    task_rows: bool = True            #: rows keeping the task state (pose, rate, acceleration of the moving
    #: coordinates) within its bounds at the row points, soft on the limit slack, as the Python MPC's (False:
    #: the last guard alone, which then fights the QP where the plan ends on a bound, measured)
    task_every: int = 8               #: ... at every this many periods of the window (a multiple of row_every)
    end_tail: bool = True             #: once the window ends after t_f, its terminal cost is the swing of the
    #: free motion over ``mpc.tail`` s on the *estimated* machine (its period model's Jacobian at rest, in the
    #: Function); False: the told machine's, baked in the plan's table
    w_end: float = 1e5                #: weight of the task state off the plan at the window's end / TASK_REF
    exact_rest: bool = True           #: the tail's swing measured from the estimated machine's rest state solved
    #: in the Function (Newton steps); False: its first-order estimate (a tyre stiffness 30 % low puts that 0.1
    #: deg of pitch off, which the tail's cost took for a swing it could not damp, measured)
    #: the jerk weight of the cost-to-go's future corrections, in units of the window's (``mpc.w_jerk``): above 1
    #: the rest of the motion is assumed to correct less (the LQ cost-to-go knows no jerk limits, the last
    #: second's corrections need them), so the window corrects earlier
    ctg_jerk: float = 1.0
    mpc: MPCSettings = field(default_factory=MPCSettings)    #: weights and margins (as the Python MPC's)
    ipm: IPMSettings = field(default_factory=IPMSettings)  #: the fixed-iteration QP solver

    def __post_init__(self):
        _pos_int("GeneratedSettings", "horizon", self.horizon)
        _pos_int("GeneratedSettings", "row_every", self.row_every)
        if not (isinstance(self.blocks, tuple) and self.blocks and all(isinstance(b, int) and b >= 1
                                                                        for b in self.blocks)):
            raise SwingfreeError(f"GeneratedSettings.blocks = {self.blocks!r}: expected a tuple of whole numbers >= 1")
        if sum(self.blocks) != self.horizon - 1 or self.horizon < 4:
            raise SwingfreeError(f"GeneratedSettings.blocks = {self.blocks!r}: expected a sum of horizon - 1 = "
                                 f"{self.horizon - 1} (horizon >= 4)")
        if self.horizon % self.row_every:
            raise SwingfreeError(f"GeneratedSettings.row_every = {self.row_every}: expected a divisor of "
                                 f"horizon = {self.horizon}")
        _pos_int("GeneratedSettings", "task_every", self.task_every)
        if self.task_every % self.row_every or self.horizon % self.task_every:
            raise SwingfreeError(f"GeneratedSettings.task_every = {self.task_every}: expected a multiple of "
                                 f"row_every = {self.row_every} that divides horizon = {self.horizon}")
        for name in ("w_path", "w_end"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise SwingfreeError(f"GeneratedSettings.{name} = {v!r}: expected a finite number >= 0")
        if not (isinstance(self.ctg_jerk, (int, float)) and math.isfinite(self.ctg_jerk) and self.ctg_jerk > 0):
            raise SwingfreeError(f"GeneratedSettings.ctg_jerk = {self.ctg_jerk!r}: expected a finite number > 0")
        for name in ("speed_rows", "relinearise", "end_tail", "task_rows", "rollout", "exact_rest"):
            if not isinstance(getattr(self, name), bool):
                raise SwingfreeError(f"GeneratedSettings.{name} = {getattr(self, name)!r}: expected true or false")
        for name, kind in (("mpc", MPCSettings), ("ipm", IPMSettings)):
            if not isinstance(getattr(self, name), kind):
                raise SwingfreeError(f"GeneratedSettings.{name}: expected a {kind.__name__}")


# ---------------------------------------------------------------------- the plan's table (offline)
def plan_table(sm: StepModel, model, ref, gs: "GeneratedSettings") -> np.ndarray:
    """The linearisation about the plan, one ``ROW`` per period j = 0 .. K + horizon + 2 (n, ROW.size).

    Periods j < K: the period model's rollout of the plan's jerk from its first state on the told machine;
    j >= K: the end pose at rest. ``Pe``/``De``: Jacobians in the relative parameter errors; ``Wf``: a factor
    of the cost-to-go from period j (``cost_to_go``, ``W = Wf Wf'``).
    """
    K, h = ref.K, ref.h
    theta = np.asarray(model.scenario_values, float)
    n = K + gs.horizon + 3
    us = np.zeros((n, NU))
    us[:K] = ref.us
    roll = sm.step.mapaccum(K)
    zs = np.zeros((n, NZ))
    zs[0] = ref.zs[0]
    zs[1:K + 1] = np.asarray(roll(ref.zs[0], ref.us.T, np.tile(theta, (K, 1)).T, np.full((1, K), h))).T
    qa = np.asarray(model.ik_rates(ref.zs[-1, 0:3], np.zeros(3), np.zeros(3))[0]).ravel()
    z_rest = np.r_[ref.zs[-1, :9], rest_state(model, qa, theta)]
    zs[K + 1:] = z_rest
    zn, A, B, P = (np.asarray(o) for o in sm.step_jac.map(n)(zs.T, us.T, theta, h))
    A = A.reshape(NZ, n, NZ).transpose(1, 0, 2)
    B = B.reshape(NZ, n, NU).transpose(1, 0, 2)
    P = P.reshape(NZ, n, NTH).transpose(1, 0, 2) * theta
    d = np.zeros((n, NZ))
    d[:-1] = zn.T[:-1] - zs[1:]
    y, C = (np.asarray(o) for o in sm.outputs_jac.map(n)(zs.T, theta))
    y, C = y.T, C.reshape(NY, n, NZ).transpose(1, 0, 2)
    De = _output_theta_jacobian(sm, zs, theta) * theta
    usc = usc_of(ref)
    X = np.vstack([np.zeros((9, NTH)), rest_sensitivity(model, ref, theta)])
    W, E = cost_to_go(A, B, ref, usc, tail_weight(sm, z_rest, theta, h, gs.mpc.tail)[0], gs, P, X)
    rows = []
    for j in range(n):
        active = 1.0 if j < K else 0.0
        lo = np.where(np.isfinite(ref.ulo), (ref.ulo - us[j]), -FAR * usc) if active else -FAR * usc
        hi = np.where(np.isfinite(ref.uhi), (ref.uhi - us[j]), FAR * usc) if active else FAR * usc
        rows.append(ROW.pack({"zl": zs[j], "A": A[j], "B": B[j], "Pe": P[j], "d": d[j], "y": y[j], "C": C[j],
                              "De": De[j], "uref": us[j], "dulo": np.minimum(lo / usc, 0.0),
                              "duhi": np.maximum(hi / usc, 0.0), "Wf": _factor(W[j]),
                              "Ee": E[j], "psi_target": y[j, 6] if active else 0.0, "active": active}, module=np))
    return np.vstack(rows)


def rest_sensitivity(model, ref, theta) -> np.ndarray:
    """d xp_rest / d e (6, 4): the end pose's rest state per relative parameter error (differences)."""
    qa = np.asarray(model.ik_rates(ref.zs[-1, 0:3], np.zeros(3), np.zeros(3))[0]).ravel()
    x0 = rest_state(model, qa, theta)
    out = np.zeros((NXP, NTH))
    for i in range(NTH):
        de = 1e-5
        out[:, i] = (rest_state(model, qa, theta * (1 + de * np.eye(NTH)[i])) - x0) / de
    return out


def cost_to_go(A, B, ref, usc, W_tail, gs, Pe=None, X=None) -> tuple:
    """The cost-to-go ``r' W_j r + 2 (E_j e)' r`` of a deviation r of the period state from the plan at period j
    on a machine with the relative parameter errors e: the unconstrained LQ problem of the rest of the motion
    (backward Riccati on the plan's linearisation, W (n, 15, 15)) with the window's jerk and task costs per
    period and, at t_f, the swing after it (``W_tail`` (6, 6), the mean square psi over ``tail`` s) and the
    task state off the plan's end (``w_end``); its linear term E (n, 15, 4) is the affine recursion of the
    parameters' drift ``Pe`` (n, 15, 4) per period to first order, with the end's rest moved by ``X`` (15, 4)
    (None: E = 0). For j >= K: the cost at t_f. The window's terminal cost: the rest of the motion can still
    correct what the window leaves, on the estimated machine (to first order)."""
    s, K, h = gs.mpc, ref.K, ref.h
    T = K * h
    free = list(ref.free)
    Q_end = np.zeros((NZ, NZ))
    Q_end[9:, 9:] = s.w_swing / PSI_REF**2 * W_tail
    for c in free:
        for off in (0, 3, 6):
            Q_end[c + off, c + off] += gs.w_end / TASK_REF[c + off] ** 2
    Q = np.zeros((NZ, NZ))
    for c in free:
        for off in (0, 3):
            Q[c + off, c + off] = s.w_task * h / T / TASK_REF[c + off] ** 2
    R = gs.ctg_jerk * s.w_jerk * h / T * np.eye(len(free))
    out = np.zeros((A.shape[0], NZ, NZ))
    lin = np.zeros((A.shape[0], NZ, NTH))
    out[K:] = Q_end
    E = -Q_end @ X if X is not None else np.zeros((NZ, NTH))
    lin[K:] = E
    P = Q_end
    for j in range(K - 1, -1, -1):
        Bf = B[j][:, free] * usc[free]
        if Pe is not None:  # before P becomes P_j: E_j = A' (I - P B G^-1 B') (P Pe_j + E_{j+1})
            M = np.eye(NZ) - P @ Bf @ np.linalg.solve(R + Bf.T @ P @ Bf, Bf.T)
            E = A[j].T @ M @ (P @ Pe[j] + E)
            lin[j] = E
        AP = A[j].T @ P
        P = Q + AP @ A[j] - AP @ Bf @ np.linalg.solve(R + Bf.T @ P @ Bf, Bf.T @ AP.T)
        P = 0.5 * (P + P.T)
        out[j] = P
    return out, lin


def _factor(W) -> np.ndarray:
    """F with F F' = W for a symmetric positive semidefinite W."""
    lam, V = np.linalg.eigh(0.5 * (W + W.T))
    return V * np.sqrt(np.maximum(lam, 0.0))


def _output_theta_jacobian(sm: StepModel, zs, theta) -> np.ndarray:
    """dy/dtheta (n, NY, NTH) at the states ``zs`` (n, 15), by central differences of ``sm.outputs``."""
    out = np.zeros((zs.shape[0], NY, NTH))
    f = sm.outputs.map(zs.shape[0])
    for i in range(NTH):
        dth = 1e-6 * theta[i]
        e = np.zeros(NTH)
        e[i] = dth
        out[:, :, i] = (np.asarray(f(zs.T, theta + e)) - np.asarray(f(zs.T, theta - e))).T / (2 * dth)
    return out


def usc_of(ref) -> np.ndarray:
    """The jerk scale of the QP's variables (3,): the jerk limits (1 where none)."""
    return np.array([abs(v) if (v and np.isfinite(v)) else 1.0 for v in ref.uhi])


# ---------------------------------------------------------------------- the estimator as expressions
def _cubic(task, jerk, s):
    """The task state (9,) at ``s`` [s] into a period from ``task`` with constant ``jerk``."""
    p, v, a = task[0:3], task[3:6], task[6:9]
    return ca.vertcat(p + v * s + a * s**2 / 2 + jerk * s**3 / 6, v + a * s + jerk * s**2 / 2, a + jerk * s)


class _Filter:
    """The EKF of ``estimate.ParameterEstimator`` as CasADi SX Functions (the same equations)."""

    def __init__(self, sm: StepModel, theta_nominal, settings, lagged: bool):
        self.sm, self.s = sm, settings
        self.thn = ca.DM(theta_nominal)
        self.lagged = lagged
        noise = settings.noise
        self.R = ca.DM(np.diag(noise**2))
        Hm = np.zeros((len(MEASURED), NS))
        for row, i in enumerate(MEASURED):
            Hm[row, i] = 1.0
        Hm[2, BIAS] = 1.0
        self.H = ca.DM(Hm)
        sd = np.array([noise[0], np.hypot(noise[2], settings.sigma_bias), settings.sigma_heave, noise[1],
                       settings.sigma_swing_rate, settings.sigma_heave])
        P0 = np.diag(np.r_[sd**2, settings.sigmas**2, settings.sigma_bias**2])
        P0[1, BIAS] = P0[BIAS, 1] = -settings.sigma_bias**2
        self.P0 = P0

    def theta(self, x):
        return self.thn * (1.0 + x[NXP:NXP + NE])

    def predict(self, x, P, task, jerk, dt, pieces: int):
        """Through one commanded piece of ``dt`` [s] (none if dt = 0); ``pieces``: the Python filter's count."""
        s = self.s
        zn, A, _, Pth = self.sm.step_jac(ca.vertcat(task, x[:NXP]), jerk, self.theta(x), dt)
        F = ca.SX.eye(NS)
        F[:NXP, :NXP] = A[9:, 9:]
        F[:NXP, NXP:NXP + NE] = Pth[9:, :] * ca.repmat(self.thn.T, NXP, 1)
        on = dt > 0
        q = ca.vertcat(ca.DM.zeros(3), on * pieces * ca.DM([s.state_noise**2, s.swing_state_noise**2,
                                                            s.state_noise**2]),
                       ca.DM.ones(NE) * s.drift**2 * dt, s.bias_drift**2 * dt)
        xn = ca.vertcat(ca.if_else(on, zn[9:], x[:NXP]), x[NXP:])
        Pn = ca.if_else(on, ca.mtimes([F, P, F.T]) + ca.diag(q), P)
        return xn, Pn

    def update(self, x, P, y, learn):
        """The measurement update (gust gate, state-only rule, Joseph form, clipped errors)."""
        s, H, R = self.s, self.H, self.R
        innov = y - ca.mtimes(H, x)
        S = ca.mtimes([H, P, H.T]) + R
        gust = innov[2] ** 2 > ca.fmax(s.gate**2 * S[2, 2], s.gust_floor**2)
        Pg = ca.SX(P)
        for i, scale in ((1, 1.0), (SWING_RATE, 3.0)):  # ParameterEstimator.model_rate = 3 rad/s
            keep = ca.DM.ones(NS)
            keep[i] = 0.0
            Pg = Pg * ca.mtimes(keep, keep.T)
            Pg[i, i] = (innov[2] * scale) ** 2
        P = ca.if_else(gust, Pg, P)
        S = ca.mtimes([H, P, H.T]) + R
        gain = ca.solve(S, ca.mtimes(H, P)).T
        only = ca.logic_or(ca.logic_not(learn), innov[2] ** 2 > s.state_only**2 * S[2, 2])
        mask = ca.vertcat(ca.DM.ones(NXP), ca.DM.zeros(NS - NXP))
        gain = ca.if_else(only, gain * ca.repmat(mask, 1, 3), gain)
        gain = gain * ca.repmat(ca.DM(s.learned), 1, 3)  # the considered parameters keep their value
        xn = x + ca.mtimes(gain, innov)
        IKH = ca.SX.eye(NS) - ca.mtimes(gain, H)
        Pn = ca.mtimes([IKH, P, IKH.T]) + ca.mtimes([gain, R, gain.T])
        Pn = 0.5 * (Pn + Pn.T)
        xn = ca.vertcat(xn[:NXP], ca.fmin(ca.fmax(xn[NXP:NXP + NE], -0.8), ca.DM(s.error_max)), xn[BIAS])
        return xn, Pn, gust, only


# ---------------------------------------------------------------------- the guard, landing and brake
def _jerk_maps(h: float, most: int = 3) -> list:
    """Rows g_n (3,) with jerk = g_n . (pos, rate, acc) deviation of a dead-beat landing over n = 1 .. ``most``
    periods (``command.land_jerk``)."""
    phi = np.array([[1.0, h, h * h / 2], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    gamma = np.array([h**3 / 6, h * h / 2, h])
    land = []
    for n in range(1, most + 1):
        M = np.column_stack([np.linalg.matrix_power(phi, n - 1 - i) @ gamma for i in range(n)])
        land.append(-(np.linalg.pinv(M) @ np.linalg.matrix_power(phi, n))[0])
    return land


def brake_expression(x0, h: float, ulo, uhi):
    """``command.brake_jerk`` as an expression: the jerk (3,) of the next period of the shortest dead-beat stop
    (rate and acceleration to zero; n = 6, 8, 10, 13, ... periods, x 1.25 up to 400) whose least-squares jerks
    (every period's, every coordinate's) stay within the limits, clipped to them (n = 400 if none does)."""
    phi2, gamma2 = np.array([[1.0, h], [0.0, 1.0]]), np.array([h * h / 2, h])
    lo, hi = np.where(np.isfinite(ulo), ulo, -BIG), np.where(np.isfinite(uhi), uhi, BIG)
    state = [x0[[c + 3, c + 6]] for c in range(3)]
    ns, n = [], BRAKE_PERIODS
    while n < 400:
        ns.append(n)
        n = int(math.ceil(n * 1.25))
    ns.append(400)
    choice = None
    for n in reversed(ns):  # the smallest n that fits wins: built from the largest down
        M = np.column_stack([np.linalg.matrix_power(phi2, n - 1 - i) @ gamma2 for i in range(n)])
        G = -(np.linalg.pinv(M) @ np.linalg.matrix_power(phi2, n))  # (n, 2): jerks per (rate, acc)
        jerks = [ca.mtimes(ca.DM(G), st) for st in state]  # per coordinate (n,)
        first = ca.vertcat(*[j[0] for j in jerks])
        if choice is None:
            choice = first
            continue
        fits = 1
        for c in range(3):
            within = ca.logic_and(ca.mmin(jerks[c]) >= lo[c] - 1e-12, ca.mmax(jerks[c]) <= hi[c] + 1e-12)
            fits = ca.logic_and(fits, within)
        choice = ca.if_else(fits, first, choice)
    return ca.fmin(ca.fmax(choice, lo), hi)


def _violation(x0, u, ref, h: float, model, limits):
    """``controller._period_violation`` as an expression: how far a period breaks the limits (0: within)."""
    out = 0
    span = np.where(np.isfinite(ref.hi - ref.lo) & (ref.hi > ref.lo), ref.hi - ref.lo, 1.0)
    lo = np.where(np.isfinite(ref.lo), ref.lo, -BIG)
    hi = np.where(np.isfinite(ref.hi), ref.hi, BIG)
    lo_r, hi_r = (float(v) for v in _reach(model))
    qmax = 0
    for s in (0.0, 0.5 * h, h):
        x = _cubic(x0, u, s)
        out = ca.fmax(out, ca.mmax(ca.fmax(lo - x, 0) / span) + ca.mmax(ca.fmax(x - hi, 0) / span))
        gx = x[0] - model.params.L4x * ca.cos(x[2]) - model.params.L1x
        gy = x[1] - model.params.L4x * ca.sin(x[2]) - model.params.L1y
        dist = ca.sqrt(gx**2 + gy**2)
        out += ca.fmax(lo_r + limits.reach_margin - dist, 0) + ca.fmax(dist - hi_r + limits.reach_margin, 0)
        qad = model.ik_rates(x[0:3], x[3:6], x[6:9])[1]
        qmax = ca.fmax(qmax, ca.mmax(ca.fabs(qad)))
    return out + ca.fmax(qmax - limits.joint_speed, 0) / limits.joint_speed


def _reach(model):
    from .. import kinematics as kin

    return kin.reach(model.params)


def _guard(x0, uref, du, ref, h: float, model, limits):
    """(jerk, guarded): the plan's jerk plus the correction, its half or none, clipped to the limits: the
    first within the limits, else the least violating (``controller._guard`` without the floor)."""
    ulo = np.where(np.isfinite(ref.ulo), ref.ulo, -BIG)
    uhi = np.where(np.isfinite(ref.uhi), ref.uhi, BIG)
    cands = [ca.fmin(ca.fmax(uref + f * du, ulo), uhi) for f in (1.0, 0.5, 0.0)]
    viol = [_violation(x0, c, ref, h, model, limits) for c in cands]
    ok = [v <= 1e-6 for v in viol]
    least = ca.if_else(viol[0] <= ca.fmin(viol[1], viol[2]), cands[0],
                       ca.if_else(viol[1] <= viol[2], cands[1], cands[2]))
    jerk = ca.if_else(ok[0], cands[0], ca.if_else(ok[1], cands[1], ca.if_else(ok[2], cands[2], least)))
    clipped = ca.mmax(ca.fabs(cands[0] - (uref + du))) > 1e-12
    guarded = ca.logic_or(ca.logic_not(ok[0]), clipped)
    return jerk, guarded


# ---------------------------------------------------------------------- the servo lag, identified online
#: the lag identifier's memory: the sums of ``actuators.LagIdentifier``, its estimate, whether identified,
#: the last measured joints and their time
LAG = Layout([("yy", 1), ("py", 1), ("n", 1), ("tau", 1), ("identified", 1), ("q_last", 3), ("t_last", 1)])


def _setpoint_integral(setpoints, c, s_a, s_b):
    """Integral of one command's set-points (3,) [rad s] over its offsets [s_a, s_b] [s] (Simpson, 5 points,
    as ``Command.setpoint_integral``)."""
    task, jerk = CMD.get(c, "task"), CMD.get(c, "jerk")
    lead, rate = CMD.get(c, "lead"), CMD.get(c, "lead_rate")
    total = 0
    for i, wgt in enumerate((1.0, 4.0, 2.0, 4.0, 1.0)):
        s = s_a + (s_b - s_a) * i / 4.0
        x = _cubic(task, jerk, s)
        total += wgt * setpoints(x[0:3], x[3:6], x[6:9], jerk, lead + rate * s, rate)[0]
    return total * (s_b - s_a) / 12.0


def lag_observe(lag_settings, setpoints, mem, k, t_m, q, c_prev2, c_prev, h: float, ok):
    """``LagIdentifier.observe`` as expressions: the lag's memory after the joints ``q`` (3,) measured at
    ``t_m`` [s] (``ok``: the measurement is usable); the commands of periods k - 2 and k - 1 give the set-points."""
    s = lag_settings
    t_a, q_a = LAG.get(mem, "t_last"), LAG.get(mem, "q_last")
    pieces = []
    for c, start in ((c_prev2, (k - 2) * h), (c_prev, (k - 1) * h)):
        a = ca.fmax(t_a, start)
        b = ca.fmax(ca.fmin(t_m, start + h), a)
        pieces.append(_setpoint_integral(setpoints, c, a - start, b - start))
    y = q - q_a
    phi = pieces[0] + pieces[1] - (t_m - t_a) * (q + q_a) / 2
    new = ca.logic_and(ca.logic_and(ok, k >= 1), ca.logic_and(t_m > t_a + 1e-12, float(s.identify)))
    yy = LAG.get(mem, "yy") + ca.if_else(new, ca.dot(y, y), 0)
    py = LAG.get(mem, "py") + ca.if_else(new, ca.dot(phi, y), 0)
    n = LAG.get(mem, "n") + ca.if_else(new, 3, 0)
    excess = yy - n * 2 * s.joint_noise**2
    enough = ca.logic_and(new, excess > s.min_travel**2)
    tau = ca.if_else(enough, ca.fmin(ca.fmax(py / ca.fmax(excess, 1e-300), 0.0), s.max_lag), LAG.get(mem, "tau"))
    ident = ca.logic_or(LAG.get(mem, "identified"), enough)
    keep = ca.logic_not(ok)
    return LAG.pack({"yy": yy, "py": py, "n": n, "tau": tau, "identified": ident,
                     "q_last": ca.if_else(keep, q_a, q), "t_last": ca.if_else(keep, t_a, t_m)})


def lag_initial(lag_settings) -> np.ndarray:
    """The lag identifier's initial memory."""
    return LAG.pack({"yy": 0.0, "py": 0.0, "n": 0.0, "tau": lag_settings.prior,
                     "identified": float(not lag_settings.identify), "q_last": np.zeros(3), "t_last": -1.0},
                    module=np)
