"""Linear time-varying MPC on the deviation from the nominal plan: one condensed QP per control period.

The decision variables are corrections of the task jerk (the planner's control)
over the rest of the motion, piecewise constant on blocks of periods (``blocks``);
the state is the period state ``z = [p, p_d, p_dd, xp]`` (``stepmodel``). Each
update solves, from the estimated state, the remaining motion linearised about a
trajectory of the machine with the current parameter estimates:

    min  w_swing  mean over 3 s after t_f of (psi / 1 mrad)^2        (the residual swing)
       + w_jerk   mean of (jerk correction / jerk limit)^2
       + w_task   mean of ((pose, rate) - plan)^2 / TASK_REF^2        (stay near the plan)
       + slack penalties
    s.t. the task state ends exactly at the plan's end at rest       (equality)
         jerk within its limits                                      (box)
         u_s >= u_min + us_margin, N_A, N_B >= force_floor           (one slack <= us_margin - hard_margin,
           over the motion and ``tail_rows`` seconds after it        unbounded only if infeasible: "soft")
         |theta_j_d| <= joint_speed, task pose/rate/acceleration in their bounds (soft, a second slack)

The swing after t_f is evaluated exactly for the linear model: the free motion
from the end state is ``A_rest^m`` of the period model at rest, so its mean square
is a quadratic form of the end state (``tail_weight``). Rows are taken every
``row_every`` periods, at most ``max_rows`` of them: the stability and support
rows within ``near_margin`` of their bounds first, then such limit rows, then
the others, each by smallest margin. The QP has a fixed size (unused blocks and
rows are padded), so one qpOASES instance (``casadi.conic``) serves every period.

Linearisation: about the rollout of the period model from the current estimate
with the corrections the last QP planned (so the QP step is one real-time SQP
iteration of the remaining-motion problem); it is renewed when an estimate moved
by more than ``relinearise_theta``, every ``relinearise_every`` seconds, and every
period in the last ``relinearise_end`` seconds, where it is cheap. In between the
last one is reused, as a time-varying linear model.

Recursive feasibility: blocks are aligned to absolute multiples of ``block`` and
``coarse_block`` periods and the last three periods are single blocks, so each new
block partition refines the last one and the previous solution stays feasible for
the terminal equality; the task dynamics are exact (piecewise-cubic task states).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import SwingfreeError
from .linear import Linearisation, safety_sensitivities, sigma, step_jacobians, tail_weight, two_sided
from .qp import quiet_stdout as _quiet_stdout
from .stepmodel import NZ, StepModel, rest_state

#: what one unit of the task deviation cost is: (x_H, y_H, phi) [m, m, rad], their rates, accelerations
TASK_REF = np.array([0.1, 0.1, 0.05, 0.1, 0.1, 0.05, 0.2, 0.2, 0.1])
PSI_REF = 1e-3  #: the swing of one unit of the swing cost [rad]
END_WEIGHT = 1e4  #: weight of the end's deviation from rest (in TASK_REF units) when its equality is out of reach
QP_SOLVERS = ("qpoases", "osqp")


@dataclass(frozen=True)
class MPCSettings:
    """Weights, grid and schedule of the tracking MPC (times in seconds)."""

    block: int = 4                    #: periods per jerk block within ``fine_horizon``
    coarse_block: int = 8             #: periods per jerk block beyond it (a multiple of ``block``)
    fine_horizon: float = 3.0         #: span of the fine blocks [s]
    row_every: int = 2                #: constraint and cost rows every this many periods
    max_rows: int = 160               #: inequality rows per QP at most (the nearest to their bounds are kept)
    near_margin: float = 0.3          #: a row is near its bound within this margin (u_s, N / payload weight, relative)
    w_swing: float = 10.0             #: weight of the mean square swing after t_f, in units of 1 mrad
    w_jerk: float = 1.0               #: weight of the mean square jerk correction / jerk limit
    w_task: float = 1.0               #: weight of the mean square task deviation from the plan / TASK_REF
    us_margin: float = 0.01           #: stability rows hold u_s >= u_min + us_margin
    force_floor: float = 1000.0       #: normal forces kept above this [N] (both supports loaded)
    slack_weight: float = 1e3         #: L1 weight of a unit of slack (u_s, or N / payload weight)
    tail: float = 3.0                 #: free motion after t_f in the swing cost [s]
    relinearise_every: float = 0.5    #: renew the linearisation at least this often [s]
    relinearise_end: float = 2.0      #: ... and every period in the motion's last seconds [s]
    relinearise_theta: float = 0.003  #: ... and when an estimate moved by more than this (relative)
    solver: str = "qpoases"           #: CasADi conic plugin: "qpoases" (dense active set) or "osqp"
    qp_time_limit: float = 0.1        #: qpOASES CPU time per QP [s]; a QP stopped by it keeps the last solution
    hard_tip: bool = True             #: u_s >= u_min + hard_margin and the supports loaded are hard (the slack
    #: <= us_margin - hard_margin), the soft QP only if that one fails; "soft": the solution breaks the hard rows
    hard_margin: float = 0.005        #: the hard rows' margin above u_min (room for the model's nonlinearity)
    relax_end: float = 1.0            #: in the motion's last seconds a QP whose end at rest is out of reach keeps
    #: the end as a penalty instead of its equality rows (the landing reaches it after t_f) [s]
    confidence: float = 0.0           #: the stability and support rows hold at this many standard deviations of
    #: the parameter errors (first order, the estimator's covariance; 0: on the estimate)
    tail_rows: float = 1.5            #: the stability and support rows also hold this long after t_f, on the free
    #: motion from the end state (a base still rocking when the arm stops can lift a tyre), from relinearise_end
    #: seconds before t_f on [s]
    end_margin: float = 0.02          #: in the motion's last relinearise_end seconds the stability and support
    #: rows hold this much more where feasible (u_s; supports: times the payload's weight; see ``_rows``)

    def __post_init__(self):
        ints = ("block", "coarse_block", "row_every", "max_rows")
        for name in ints:
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise SwingfreeError(f"MPCSettings.{name} = {v!r}: expected a whole number >= 1")
        if self.coarse_block % self.block:
            raise SwingfreeError(f"MPCSettings.coarse_block = {self.coarse_block}: expected a multiple of "
                                 f"block = {self.block}")
        for name in ("fine_horizon", "w_swing", "w_jerk", "w_task", "slack_weight", "tail", "relinearise_every",
                     "near_margin", "qp_time_limit", "relinearise_end", "relinearise_theta"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise SwingfreeError(f"MPCSettings.{name} = {v!r}: expected a finite number > 0")
        for name in ("us_margin", "force_floor", "tail_rows", "end_margin", "confidence", "relax_end"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise SwingfreeError(f"MPCSettings.{name} = {v!r}: expected a finite number >= 0")
        if not 0 <= self.hard_margin <= self.us_margin:
            raise SwingfreeError(f"MPCSettings.hard_margin = {self.hard_margin!r}: expected a number in "
                                 f"[0, us_margin = {self.us_margin}]")
        if not isinstance(self.hard_tip, bool):
            raise SwingfreeError(f"MPCSettings.hard_tip = {self.hard_tip!r}: expected true or false")
        if self.solver not in QP_SOLVERS:
            raise SwingfreeError(f"MPCSettings.solver = {self.solver!r}: expected one of {list(QP_SOLVERS)}")


@dataclass(frozen=True)
class Reference:
    """The nominal plan on the control grid: K periods of length h from t = 0 to t_f."""

    h: float              #: control period [s]
    zs: np.ndarray        #: period states at the grid times (K + 1, 15): the plan's task states, its passive motion
    us: np.ndarray        #: the plan's task jerk per period (K, 3)
    lo: np.ndarray        #: lower bounds of the task state (9,) (the request's mode and the limits)
    hi: np.ndarray        #: upper bounds of the task state (9,)
    ulo: np.ndarray       #: lower jerk bounds (3,)
    uhi: np.ndarray       #: upper jerk bounds (3,)
    free: tuple           #: the task coordinates that move (0 x_H, 1 y_H, 2 phi)
    u_min: float          #: the floor on u_s^dyn
    joint_speed: float    #: |theta2..4_d| limit [rad/s]

    @property
    def K(self) -> int:
        return int(self.us.shape[0])


def blocks(k: int, K: int, settings: MPCSettings, h: float) -> list:
    """Jerk blocks (arrays of period indices) covering periods k + 1 .. K - 1, or None if fewer than 3."""
    first = k + 1
    if K - first < 3:
        return None
    fine_end = first + int(round(settings.fine_horizon / h))
    cuts = [j for j in range(first + 1, K) if j >= K - 3 or j % settings.coarse_block == 0
            or (j < fine_end and j % settings.block == 0)]
    edges = [first, *cuts, K]
    return [np.arange(a, b) for a, b in zip(edges[:-1], edges[1:])]


@dataclass(frozen=True)
class Prediction:
    """What one update's QP predicts for the safety outputs over the rest of the motion."""

    ks: np.ndarray      #: period indices of the points (m,): the current one first, then the row points
    y: np.ndarray       #: predicted u_s, N_A [N], N_B [N] there (m, 3) with the planned corrections
    theta: np.ndarray   #: the parameters of the linearisation (4,) (SI)
    lin: "Linearisation | None" = None  #: the linearisation it was made on ...
    rows: np.ndarray | None = None      #: ... and the points' indices in it (m,)
    Ye: np.ndarray | None = None        #: sensitivities to theta (m, 3, 4) if given (else from lin, by the limiter)


class TrackingMPC:
    """The LTV MPC of a reference (see the module docstring); ``solve`` is one control update."""

    def __init__(self, step_model: StepModel, reference: Reference, model, settings: MPCSettings | None = None):
        self.sm, self.ref, self.model = step_model, reference, model
        self.s = settings or MPCSettings()
        self.free = list(reference.free)
        self.usc = np.array([abs(v) if v else 1.0 for v in reference.uhi])
        self.lin: Linearisation | None = None
        self._rest_cache = {}
        nb = len(blocks(0, reference.K, self.s, reference.h) or [])
        self.nv = nb * len(self.free) + 2
        self.nc = self.s.max_rows + 3 * len(self.free)
        self.qp = self._new_qp()
        self.relinearisations = 0
        self.failures = 0
        self.ceiling = float("nan")  #: u_s at rest in the end pose with the last linearisation's parameters
        self.soft = 0                #: QPs that could keep the tip constraints only softly (hard QP infeasible)
        self.prediction: Prediction | None = None  #: the last update's predicted u_s and support forces
        self._cov = None  # the covariance of the robust rows in this update (None: rows on the estimate)

    # ------------------------------------------------------------------ linearisation
    def _rest(self, theta):
        key = tuple(np.round(theta, 12))
        if key not in self._rest_cache:
            ref = self.ref
            z_end = ref.zs[-1, :9]
            qa = np.asarray(self.model.ik_rates(z_end[0:3], np.zeros(3), np.zeros(3))[0]).ravel()
            xp = rest_state(self.model, qa, theta)
            W, y_rest, T = tail_weight(self.sm, np.r_[z_end, xp], theta, ref.h, self.s.tail, self.s.tail_rows,
                                       self.s.row_every)
            self._rest_cache = {key: (xp, W, y_rest, T)}
            y = np.asarray(self.sm.outputs(np.r_[z_end, xp], theta)).ravel()
            self.ceiling = float(y[0])  # u_s at rest in the end pose for these parameters
        return self._rest_cache[key]

    def linearise(self, k: int, z_k, du_plan, theta) -> None:
        """Renew the linear model at period k about the rollout from ``z_k`` with the corrections ``du_plan`` (K, 3)."""
        ref = self.ref
        n = ref.K - k
        us = ref.us[k:] + du_plan[k:]
        roll = self.sm.step.mapaccum(n)
        zs = np.asarray(roll(np.asarray(z_k, float), us.T, np.tile(theta, (n, 1)).T, np.full((1, n), ref.h))).T
        zs = np.vstack([z_k, zs])
        A, B, P = step_jacobians(self.sm, zs[:-1], us, theta, ref.h)
        y, C = self.sm.output_rows(zs, theta)
        xp_rest, W, tail_y, tail_T = self._rest(theta)
        self.lin = Linearisation(k, np.array(theta, float), zs, us, A, B, y, C, xp_rest, W, tail_y, tail_T, P)
        self.relinearisations += 1

    def needs_linearisation(self, k: int, theta) -> bool:
        lin, s, h = self.lin, self.s, self.ref.h
        return (lin is None or np.max(np.abs(np.asarray(theta) / lin.theta - 1.0)) > s.relinearise_theta
                or (k - lin.k0) * h >= s.relinearise_every - 1e-9 or (self.ref.K - k) * h <= s.relinearise_end)

    # ------------------------------------------------------------------ the QP
    def solve(self, k: int, z_k, du_plan, theta, cov=None) -> tuple:
        """One update at period k from the estimated state ``z_k`` (15,).

        ``du_plan`` (K, 3) are the jerk corrections planned so far; period k's is
        committed; ``cov`` (4, 4) is the covariance of the relative parameter errors (the robust rows'
        ``confidence``; None: none). Returns the new corrections (K, 3) (periods after k changed) and
        a dict: status, slack, predicted residual swing [rad] (RMS of the tail), the wall times of the
        linearisation, condensing and QP [s] and the QP's iterations.
        """
        bl = blocks(k, self.ref.K, self.s, self.ref.h)
        if bl is None:
            self.prediction = None
            return du_plan, {"status": "frozen", "slack": 0.0}
        t0 = time.perf_counter()
        renewed = self.needs_linearisation(k, theta)
        if renewed:
            self.linearise(k, z_k, du_plan, theta)
        if self.s.confidence > 0 and cov is not None and self.lin.sens is None:
            self.lin.sens = safety_sensitivities(self.sm, self.lin)
        self._cov = None if cov is None or self.s.confidence == 0 else np.asarray(cov, float)
        t1 = time.perf_counter()
        qp, info = self._condense(k, np.asarray(z_k, float), du_plan, bl)
        if not _finite(qp):  # the corrections lead out of the model's validity: start again from the plan's jerk
            du_plan = du_plan.copy()
            du_plan[k + 1:] = 0.0
            self.linearise(k, z_k, du_plan, theta)
            renewed = True
            qp, info = self._condense(k, np.asarray(z_k, float), du_plan, bl)
        t2 = time.perf_counter()
        if not _finite(qp):  # e.g. a state far outside the model's validity
            self.failures += 1
            return du_plan, {"status": "failed: the linearised QP is not finite", "slack": float("nan")}
        near_end = (self.ref.K - k) * self.ref.h <= self.s.relax_end + 1e-9
        sol, st, hard, relaxed = self._solve_qp(qp, (info["end_rows"], *info["end_penalty"]) if near_end else None,
                                                info["robust_shift"])
        info["times"] = (t1 - t0, t2 - t1, time.perf_counter() - t2)  # linearise, condense, QP [s]
        info["iterations"] = int(st.get("iter_count", -1))
        info["relinearised"] = renewed
        v = np.asarray(sol["x"]).ravel()
        if not st.get("success", False) or not np.all(np.isfinite(v)):
            self.failures += 1
            self.prediction = _prediction(self.lin, k, self.ref.K, self.s.row_every, info, None)
            return du_plan, {**info, "status": f"failed: {st.get('return_status', '')}", "slack": float("nan")}
        self.prediction = _prediction(self.lin, k, self.ref.K, self.s.row_every, info, v)
        out = du_plan.copy()
        lin, nf = self.lin, len(self.free)
        for b, js in enumerate(bl):
            out[js[:, None], self.free] = lin.us[js - lin.k0][:, self.free] - self.ref.us[js][:, self.free] \
                + self.usc[self.free] * v[b * nf:(b + 1) * nf]
        tail = info["tail_const"] + info["tail_lin"] @ v + v @ info["tail_quad"] @ v
        status = ("solved" if hard else "soft") + ("_end_relaxed" if relaxed else "")
        return out, {"status": status, "slack": float(v[-2] + v[-1]), "times": info["times"],
                     "iterations": info["iterations"], "relinearised": renewed,
                     "predicted_swing": math.sqrt(max(tail, 0.0))}

    def _new_qp(self) -> ca.Function:
        """A fresh QP solver (qpOASES hot-starts from its last QP and cannot after a failed one)."""
        opts = {"printLevel": "none", "error_on_fail": False, "CPUtime": self.s.qp_time_limit} \
            if self.s.solver == "qpoases" else \
            {"error_on_fail": False, "osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "polish": True}}
        with _quiet_stdout():  # qpOASES prints its licence banner when it is made
            return ca.conic("tracking_mpc", self.s.solver, {"h": ca.Sparsity.dense(self.nv, self.nv),
                                                           "a": ca.Sparsity.dense(self.nc, self.nv)}, opts)

    def _solve_qp(self, qp: dict, end_rows, shift) -> tuple:
        """The QP with the tip constraints hard (the safety slack <= us_margin - hard_margin) on the rows' lower
        bounds (robust rows: ``confidence``), else hard on their estimates (the rows' bounds lowered by
        ``shift``), else soft, else (the end at rest out of the jerk limits' reach, e.g. after the guard changed a
        late command) soft with the end's equality rows dropped for a penalty (``end_rows``: the rows, the
        penalty's H and g; None: never; the landing then reaches the end within the limits): (solution, stats,
        whether the hard rows hold, whether the end was dropped).
        qpOASES reports an infeasible QP on stdout: silenced."""
        cap = self.s.us_margin - self.s.hard_margin
        hard_ubx = qp["ubx"].copy()
        hard_ubx[-2] = cap
        on_estimate = {**qp, "lba": qp["lba"] - shift}
        tries = [{**qp, "ubx": hard_ubx}, {**on_estimate, "ubx": hard_ubx}] if self.s.hard_tip else []
        if self.s.hard_tip and not np.any(shift > 0):
            tries.pop()
        tries.append(on_estimate)
        if end_rows is not None:
            rows, end_H, end_g = end_rows
            lba, uba = on_estimate["lba"].copy(), qp["uba"].copy()
            lba[rows], uba[rows] = -np.inf, np.inf
            tries.append({**on_estimate, "lba": lba, "uba": uba, "h": qp["h"] + end_H, "g": qp["g"] + end_g})
        i = 0
        with _quiet_stdout():
            while True:
                sol = self.qp(**tries[i])
                st = self.qp.stats()
                if not st.get("success", False):
                    self.qp = self._new_qp()  # (qpOASES cannot hot-start after a failed QP)
                if st.get("success", False) or i == len(tries) - 1:
                    break
                i += 1
        hard = i < len(tries) - (2 if end_rows is not None else 1)
        if not hard and self.s.hard_tip:  # (as before: the hard QPs that failed are counted)
            self.soft += 1
        relaxed = end_rows is not None and i == len(tries) - 1
        # a hard QP that failed numerically: its soft one holds the cap
        return sol, st, hard or bool(float(np.asarray(sol["x"]).ravel()[-2]) <= cap + 1e-7), relaxed

    def _predict(self, k: int, z_k, du_plan, bl) -> tuple:
        """Affine prediction of the state deviation from the linearisation: r (n + 1, 15) + S (n + 1, 15, nv) v."""
        lin, ref, nf = self.lin, self.ref, len(self.free)
        o = k - lin.k0
        n = ref.K - k
        col = np.full(n, -1)
        for b, js in enumerate(bl):
            col[js - k] = b
        S = np.zeros((n + 1, NZ, self.nv))
        r = np.zeros((n + 1, NZ))
        r[0] = z_k - lin.zs[o]
        du0 = ref.us[k] + du_plan[k] - lin.us[o]
        Bf = lin.B[o:, :, self.free] * self.usc[self.free]
        for i in range(n):
            A = lin.A[o + i]
            r[i + 1] = A @ r[i]
            S[i + 1] = A @ S[i]
            if i == 0:
                r[1] += lin.B[o] @ du0
            else:
                b = col[i]
                S[i + 1, :, b * nf:(b + 1) * nf] += Bf[i]
        return r, S

    def _condense(self, k: int, z_k, du_plan, bl) -> tuple:
        lin, ref, s, nf = self.lin, self.ref, self.s, len(self.free)
        o, n, T = k - lin.k0, ref.K - k, ref.K * ref.h
        r, S = self._predict(k, z_k, du_plan, bl)
        H = np.zeros((self.nv, self.nv))
        g = np.zeros(self.nv)
        # the swing after t_f
        wt = s.w_swing / PSI_REF**2
        Sp, ep = S[n, 9:], r[n, 9:] + lin.zs[o + n, 9:] - lin.xp_rest
        tail_quad, tail_lin, tail_const = Sp.T @ lin.W @ Sp, 2 * Sp.T @ lin.W @ ep, float(ep @ lin.W @ ep)
        H += 2 * wt * tail_quad
        g += wt * tail_lin
        # jerk corrections (relative to the plan), per block
        for b, js in enumerate(bl):
            c0 = (lin.us[js[0] - lin.k0] - ref.us[js[0]])[self.free] / self.usc[self.free]
            w = 2 * s.w_jerk * len(js) * ref.h / T
            idx = slice(b * nf, (b + 1) * nf)
            H[idx, idx] += w * np.eye(nf)
            g[idx] += w * c0
        # task deviation from the plan at the row points
        sel = np.unique(np.r_[np.arange(s.row_every, n + 1, s.row_every), n])
        task = [c + off for c in self.free for off in (0, 3)]
        wx = 2 * s.w_task * s.row_every * ref.h / T
        St = S[sel][:, task, :] / TASK_REF[task][:, None]
        et = (r[sel][:, task] + lin.zs[o + sel][:, task] - ref.zs[k + sel][:, task]) / TASK_REF[task]
        H += wx * np.einsum("mic,mid->cd", St, St)
        g += wx * np.einsum("mic,mi->c", St, et)
        H[-2, -2] += 1.0
        H[-1, -1] += 1.0
        g[-2:] += s.slack_weight
        rows, lba, uba, raised, y_safe, G_safe = self._rows(o, k, sel, r, S)
        # the task state ends at the plan's end at rest
        end = [c + off for c in self.free for off in (0, 3, 6)]
        eq = S[n][end]
        rhs = ref.zs[-1, end] - lin.zs[o + n, end] - r[n, end]
        # the same as a penalty, for a QP whose end at rest is out of reach (``_solve_qp``)
        scaled, target = eq / TASK_REF[end][:, None], rhs / TASK_REF[end]
        end_H, end_g = 2 * END_WEIGHT * scaled.T @ scaled, -2 * END_WEIGHT * scaled.T @ target
        A = np.zeros((self.nc, self.nv))
        lo, hi = np.full(self.nc, -np.inf), np.full(self.nc, np.inf)
        m = rows.shape[0]
        A[:m], lo[:m], hi[:m] = rows, lba, uba
        shift = np.zeros(self.nc)
        shift[:m] = raised
        A[m:m + len(end)], lo[m:m + len(end)], hi[m:m + len(end)] = eq, rhs, rhs
        lbx, ubx = np.zeros(self.nv), np.zeros(self.nv)
        for b, js in enumerate(bl):
            u_lin = lin.us[js - lin.k0][:, self.free]
            lbx[b * nf:(b + 1) * nf] = np.max((ref.ulo[self.free] - u_lin) / self.usc[self.free], axis=0)
            ubx[b * nf:(b + 1) * nf] = np.min((ref.uhi[self.free] - u_lin) / self.usc[self.free], axis=0)
        norm = np.linalg.norm(A, axis=1)  # rows of unit norm: the active-set solver's tolerances are absolute
        norm[norm == 0] = 1.0
        A, lo, hi, shift = A / norm[:, None], lo / norm, hi / norm, shift / norm
        lbx = np.minimum(lbx, 0.0)  # the linearisation's jerk is within the limits; guard rounding
        ubx = np.maximum(ubx, 0.0)
        lbx[-2:], ubx[-2:] = 0.0, np.inf
        qp = {"h": H, "g": g, "a": A, "lba": lo, "uba": hi, "lbx": lbx, "ubx": ubx}
        return qp, {"end_rows": slice(m, m + len(end)), "end_penalty": (end_H, end_g), "robust_shift": shift,
                    "tail_quad": tail_quad, "tail_lin": tail_lin, "tail_const": tail_const, "sel": sel, "r0": r[0],
                    "safety_y": y_safe, "safety_G": G_safe}

    def _rows(self, o: int, k: int, sel, r, S) -> tuple:
        """The inequality rows (A, lba, uba) at the row points and after t_f (``tail_rows``), smallest margins first
        (``max_rows``), and the predicted (u_s, N_A, N_B) there (m, 3) with their gradients in the QP's variables
        (m, 3, nv)."""
        lin, ref, s = self.lin, self.ref, self.s
        y = lin.y[o + sel] + np.einsum("mij,mj->mi", lin.C[o + sel], r[sel])
        G = np.einsum("mij,mjc->mic", lin.C[o + sel], S[sel])
        # the safety outputs also after t_f: the free motion from the end state (``tail_weight``)
        n = ref.K - k
        ep = r[n, 9:] + lin.zs[o + n, 9:] - lin.xp_rest
        # (only in the motion's last relinearise_end seconds: the free motion is linear about the rest state, and
        # an end state far from it, early in a lift, is no prediction of what follows t_f)
        end_phase = n * ref.h <= s.relinearise_end + 1e-9
        T = lin.tail_T if end_phase else lin.tail_T[:0]
        ys = np.vstack([y[:, 0:3], lin.tail_y + T @ ep])
        Gs = np.concatenate([G[:, 0:3, :], np.einsum("mij,jc->mic", T, S[n, 9:])])
        low = ys.copy()  # the rows' values: the estimate, or its lower bound (robust rows)
        if self._cov is not None and lin.sens is not None:
            points = np.r_[o + sel, np.full(T.shape[0], o + n)]  # after t_f: the sensitivity at t_f
            low -= s.confidence * sigma(lin.sens[points] * self.model.scenario_values, self._cov)
        weight = max(self.model.params.m5 * self.model.params.g, 1.0)
        if end_phase:  # (the model under-predicts the rocking at and after t_f; the rows' robust part: droppable)
            low -= s.end_margin * np.array([1.0, weight, weight])
        robust = ys - low
        blocks_ = []   # (rows, lo, hi, margin, raised): rows use slack column -2 (safety) or -1 (limits)
        a = Gs[:, 0, :].copy()
        a[:, -2] = 1.0
        blocks_.append((a, ref.u_min + s.us_margin - low[:, 0], np.full(len(ys), np.inf), low[:, 0] - ref.u_min,
                        robust[:, 0]))
        for i in (1, 2):
            a = Gs[:, i, :] / weight
            a[:, -2] = 1.0
            blocks_.append((a, (s.force_floor - low[:, i]) / weight, np.full(len(ys), np.inf),
                            (low[:, i] - s.force_floor) / weight, robust[:, i] / weight))
        lim = ref.joint_speed
        for i in (3, 4, 5):
            blocks_ += two_sided(G[:, i, :], y[:, i], -lim, lim, lim)
        if self.sm.cylinders is not None:  # [hydraulics]: the cylinders' forces and the pump flow (``hydrorows``)
            blocks_ += self.sm.cylinders.blocks(lin, o, sel, r, S)
        zt = lin.zs[o + sel] + r[sel]
        for c in self.free:
            for off in (0, 3, 6):
                j = c + off
                span = max(ref.hi[j] - ref.lo[j], 1e-9) if np.isfinite(ref.hi[j] - ref.lo[j]) else 1.0
                blocks_ += two_sided(S[sel][:, j, :], zt[:, j], ref.lo[j], ref.hi[j], span)
        A = np.vstack([b[0] for b in blocks_])
        lo = np.concatenate([b[1] for b in blocks_])
        hi = np.concatenate([b[2] for b in blocks_])
        margin = np.concatenate([b[3] for b in blocks_])
        raised = np.concatenate([b[4] if len(b) > 4 else np.zeros(len(b[1])) for b in blocks_])
        # near rows first: the stability and support rows, then the limit rows, then the far ones
        safety = np.arange(margin.size) < 3 * len(ys)
        near = margin < s.near_margin
        priority = np.where(near, np.where(safety, 0, 1), 2)
        keep = np.flatnonzero(np.isfinite(lo) | np.isfinite(hi))
        order = keep[np.lexsort((margin[keep], priority[keep]))][:s.max_rows]
        return A[order], lo[order], hi[order], raised[order], ys, Gs


def _prediction(lin: Linearisation, k: int, K: int, row_every: int, info: dict, v) -> Prediction:
    """u_s, N_A, N_B now and at the row points after the QP of update k (v None: without its correction)."""
    o, n = k - lin.k0, K - k
    tail = n + row_every * np.arange(1, info["safety_y"].shape[0] - info["sel"].size + 1)  # the points after t_f
    sel = np.r_[0, info["sel"], tail]
    y = np.vstack([(lin.y[o] + lin.C[o] @ info["r0"])[None, 0:3], info["safety_y"]])
    if v is not None:
        y[1:] += np.einsum("mic,c->mi", info["safety_G"], v)
    # (the sensitivities after t_f are taken as those at t_f: the free motion's own are not propagated)
    return Prediction(k + sel, y, lin.theta.copy(), lin, o + np.minimum(sel, n))


def _finite(qp: dict) -> bool:
    return all(np.all(~np.isnan(v)) for v in qp.values())
