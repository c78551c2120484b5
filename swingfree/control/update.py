"""``build_update``: the generated controller's update Function (see ``generated`` for its parts).

The QP is declared by name (``qp.NamedQP``): the variables ``jerk_b`` (one block of jerk corrections per
entry of ``GeneratedSettings.blocks``, in units of the jerk limits), ``safety_slack`` and ``limit_slack``;
the rows ``u_s_floor``, ``N_A_floor``, ``N_B_floor`` (and ``theta{2,3,4}_d_max``/``_min`` with
``speed_rows``) at every row point of the window, ``task_bounds`` at every ``task_every``-th period and the
box rows of each block; the costs ``cost_to_go`` (at the window's end: the unconstrained LQ cost of the rest
of the motion, with the swing after t_f and the task state off the plan's end at rest as a heavy penalty, not
an equality, so that the QP is always feasible; past t_f the swing of the free motion on the estimated
machine), ``cost_to_go_drift`` (its linear term in the estimated parameter errors), ``swing_path``,
``jerk_b``, ``task``, ``safety_slack``, ``limit_slack``. The window's model: the plan's table (default), or
relinearised every update (``relinearise``; ``rollout``: about the rollout from the estimate, an RTI step).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..errors import SwingfreeError
from .command import setpoint_function
from .estimate import NE, NS, NXP
from .generated import (
    CMD,
    DIAG,
    LAG,
    LANDING_PERIODS,
    ROW,
    STATUS,
    GeneratedSettings,
    _cubic,
    _Filter,
    _guard,
    _jerk_maps,
    brake_expression,
    lag_initial,
    lag_observe,
    plan_table,
    rest_sensitivity,
    usc_of,
)
from .limiter import rest_ceiling
from .mpc import PSI_REF, TASK_REF
from .qp import BIG, Layout, NamedQP, ipm
from .stepmodel import NTH, NU, NZ, OUTPUTS, StepModel, rest_state

#: the filter learns the parameters only while the set-points' lead is within this of the identified lag [s]
LEAD_TOLERANCE = 2e-3
#: the primal residual (scaled rows) above which a solve counts as inaccurate
PRIMAL_TOL = 1e-3
#: Newton steps of the estimated machine's rest state at the end pose (``_QPBuilder.rest``; from the first-order
#: estimate: measured within 1e-13 deg of ``stepmodel.rest_state`` after three
#: at k -30 %, where the first-order estimate is 0.12 deg off in theta1 and theta5)
REST_NEWTON = 3


class _QPBuilder:
    """The window's condensed QP from the plan's table (MX expressions of k, z_k, e and the committed jerk)."""

    def __init__(self, tab, ref, model, gs: GeneratedSettings, sm: StepModel):
        self.tab, self.ref, self.gs, self.sm = tab, ref, gs, sm
        self.theta_nominal = ca.DM(np.asarray(model.scenario_values, float))
        self.free = list(ref.free)
        nf = len(self.free)
        self.nf = nf
        self.variables = [(f"jerk_{b}", nf) for b in range(len(gs.blocks))] + [("safety_slack", 1),
                                                                              ("limit_slack", 1)]
        usc = usc_of(ref)
        self.Fsel = ca.DM.zeros(NU, nf)  # jerk (3) from a block's variables (nf)
        for i, c in enumerate(self.free):
            self.Fsel[c, i] = usc[c]
        self.block_of = {}
        i = 1
        for b, n in enumerate(gs.blocks):
            for _ in range(n):
                self.block_of[i] = b
                i += 1
        self.Xe = ca.DM(rest_sensitivity(model, ref, np.asarray(model.scenario_values, float)))
        qa = np.asarray(model.ik_rates(ref.zs[-1, 0:3], np.zeros(3), np.zeros(3))[0]).ravel()
        self.z_rest = ca.DM(np.r_[ref.zs[-1, :9], rest_state(model, qa, np.asarray(model.scenario_values, float))])
        self.qa_end = ca.DM(qa)
        self.equilibrium = model.parametric["equilibrium"]
        self.weight = max(model.params.m5 * model.params.g, 1.0)

    def rest(self, e):
        """The end pose's rest state (15,) on the estimated machine (relative parameter errors ``e`` (4,)):
        ``REST_NEWTON`` Newton steps on the potential's gradient (``model.parametric["equilibrium"]``, as
        ``stepmodel.rest_state``) from the first-order estimate (``Xe e``); with ``GeneratedSettings.exact_rest``
        False, the first-order estimate itself."""
        xp = self.z_rest[9:] + ca.mtimes(self.Xe, e)
        if self.gs.exact_rest:
            theta = self.theta_nominal * (1.0 + e)
            x = xp[0:3]
            for _ in range(REST_NEWTON):
                g, J = self.equilibrium(x, self.qa_end, theta)
                x = x - ca.solve(J, g)
            xp = ca.vertcat(x, ca.DM.zeros(3))
        return ca.vertcat(self.z_rest[:9], xp)

    def _end_cost(self, theta, e, dev, S):
        """The cost at the window's end after t_f as residual rows (M (9 + m, nv), c (9 + m,)): the task state off
        the plan's end (``w_end``) and the mean square swing of the free motion over ``mpc.tail`` s, linear
        about the rest state of the estimated machine ``theta`` (its rest to first order in ``e``); ``dev``
        (15,): the state's deviation from that rest, S (15, nv) its change with the variables."""
        gs, s, h = self.gs, self.gs.mpc, self.ref.h
        z_rest = self.rest(e)
        A = self.sm.step_jac(z_rest, ca.DM.zeros(NU), theta, h)[1][9:, 9:]
        c6 = self.sm.outputs_jac(z_rest, theta)[1][6, 9:]
        m = max(1, int(round(s.tail / h)))
        rows, row = [], c6
        for _ in range(m):
            row = ca.mtimes(row, A)
            rows.append(row)
        L = ca.vertcat(*rows) * (math.sqrt(s.w_swing / m) / PSI_REF)
        D = ca.DM.zeros(9, NZ)
        for c in self.free:
            for off in (0, 3, 6):
                D[c + off, c + off] = math.sqrt(gs.w_end) / TASK_REF[c + off]
        M = ca.vertcat(ca.mtimes(D, S), ca.mtimes(L, S[9:, :]))
        return M, ca.vertcat(ca.mtimes(D, dev), ca.mtimes(L, dev[9:]))

    def _predict(self, col, z_k, e, theta, du0, du_prev, E, nv) -> tuple:
        """The window's prediction: per period i = 0 .. horizon, (r_i, S_i) with the deviation from the plan's
        state r_i + S_i v, and (with ``rollout``) the linearisation's state and the prediction's deviation from it
        without v; ``col``: the plan's table at the window's periods, ``E``: each block's variable selector."""
        gs, ref, N = self.gs, self.ref, self.gs.horizon
        r = z_k - ROW.get(col[0], "zl")
        S = ca.MX(NZ, nv)
        states = [(r, S)]
        lins = [(z_k, ca.DM.zeros(NZ))]  # (the rollout's state, the prediction's deviation from it without v)
        zr, cr = z_k, ca.DM.zeros(NZ)
        for i in range(N):
            if gs.rollout:  # RTI: about the rollout from the estimate with the last update's corrections
                active = ROW.get(col[i], "active")
                dup = du0 if i == 0 else du_prev[:, i] * active
                zn, A, B, _ = self.sm.step_jac(zr, ROW.get(col[i], "uref") + dup, theta, ref.h)
                cr = ca.mtimes(A, cr) - (ca.mtimes(B, dup) if i > 0 else 0)
                Sn = ca.mtimes(A, S)
                if i > 0:
                    Sn += ca.mtimes(ca.mtimes(B, self.Fsel) * active, E[self.block_of[i]])
                zr, S = zn, Sn
                r = zr + cr - ROW.get(col[i + 1], "zl")
                states.append((r, S))
                lins.append((zr, cr))
                continue
            if gs.relinearise:  # about the plan's states and jerks on the estimated machine
                zn, A, B, _ = self.sm.step_jac(ROW.get(col[i], "zl"), ROW.get(col[i], "uref"), theta, ref.h)
                rn = ca.mtimes(A, r) + zn - ROW.get(col[i + 1], "zl")
            else:  # the plan's linearisation on the told machine, the estimate to first order
                A, B = ROW.get(col[i], "A"), ROW.get(col[i], "B")
                rn = ca.mtimes(A, r) + ca.mtimes(ROW.get(col[i], "Pe"), e) + ROW.get(col[i], "d")
            Sn = ca.mtimes(A, S)
            if i == 0:
                rn += ca.mtimes(B, du0)
            else:
                Bf = ca.mtimes(B, self.Fsel) * ROW.get(col[i], "active")
                Sn += ca.mtimes(Bf, E[self.block_of[i]])
            r, S = rn, Sn
            states.append((r, S))
        return states, lins

    def build(self, k, z_k, e, du0, du_prev=None):
        """(NamedQP, {"us": u_s, "N": both supports' normal forces [N]} predicted at the row points as (c, G):
        y = c + G v). ``du_prev`` (3, horizon): the last update's jerk corrections of periods k .. k + horizon - 1
        (the linearisation's with ``GeneratedSettings.rollout``)."""
        gs, ref, s = self.gs, self.ref, self.gs.mpc
        N, nf = gs.horizon, self.nf
        qp = NamedQP(self.variables)
        nv = qp.nv
        pts = ca.repmat(k, 1, N + 1) + ca.DM(np.arange(N + 1, dtype=float)).T
        rows = self.tab(pts)
        col = [rows[:, i] for i in range(N + 1)]
        E = {}
        for b in range(len(gs.blocks)):
            sel = ca.DM.zeros(nf, nv)
            sl = qp.index(f"jerk_{b}")
            for i in range(nf):
                sel[i, sl.start + i] = 1.0
            E[b] = sel
        theta = self.theta_nominal * (1.0 + e)
        states, lins = self._predict(col, z_k, e, theta, du0, du_prev, E, nv)
        e_safe = ca.DM.zeros(1, nv)
        e_safe[0, qp.index("safety_slack").start] = 1.0
        e_lim = ca.DM.zeros(1, nv)
        e_lim[0, qp.index("limit_slack").start] = 1.0
        points = list(range(gs.row_every, N + 1, gs.row_every))
        T = ref.K * ref.h
        groups = {name: ([], []) for name in ("u_s_floor", "N_A_floor", "N_B_floor")}
        speed = {f"{OUTPUTS[i]}_{side}": ([], []) for i in (3, 4, 5) for side in ("max", "min")}
        task = [c + off for c in self.free for off in (0, 3)]
        path_M, path_c, task_M, task_c = [], [], [], []
        bound_rows = [c + off for c in self.free for off in (0, 3, 6)]
        spans = {j: (max(ref.hi[j] - ref.lo[j], 1e-9) if np.isfinite(ref.hi[j] - ref.lo[j]) else 1.0)
                 for j in bound_rows}
        limit = ([], [])  # rows G v + c <= 0: the task state's bounds, relative to their span
        for i in points:
            r, S = states[i]
            if gs.rollout:
                y, C = self.sm.outputs_jac(lins[i][0], theta)
                oc = y + ca.mtimes(C, lins[i][1])
            elif gs.relinearise:
                y, C = self.sm.outputs_jac(ROW.get(col[i], "zl"), theta)
                oc = y + ca.mtimes(C, r)
            else:
                y, C, De = ROW.get(col[i], "y"), ROW.get(col[i], "C"), ROW.get(col[i], "De")
                oc = y + ca.mtimes(C, r) + ca.mtimes(De, e)
            oG = ca.mtimes(C, S)
            groups["u_s_floor"][0].append(oG[0, :] + e_safe)
            groups["u_s_floor"][1].append(oc[0])
            for j, name in ((1, "N_A_floor"), (2, "N_B_floor")):
                groups[name][0].append(oG[j, :] / self.weight + e_safe)
                groups[name][1].append(oc[j] / self.weight)
            for j in (3, 4, 5):
                speed[f"{OUTPUTS[j]}_max"][0].append(oG[j, :] - e_lim)
                speed[f"{OUTPUTS[j]}_max"][1].append(oc[j])
                speed[f"{OUTPUTS[j]}_min"][0].append(oG[j, :] + e_lim)
                speed[f"{OUTPUTS[j]}_min"][1].append(oc[j])
            if gs.task_rows and i % gs.task_every == 0:  # the task state within its bounds (soft, on the limit
                # slack), as the Python MPC's
                zt = ROW.get(col[i], "zl") + r
                for j in bound_rows:
                    span = spans[j]
                    if np.isfinite(ref.hi[j]):
                        limit[0].append((S[j, :] - e_lim) / span)
                        limit[1].append((zt[j] - ref.hi[j]) / span)
                    if np.isfinite(ref.lo[j]):
                        limit[0].append((-S[j, :] - e_lim) / span)
                        limit[1].append((ref.lo[j] - zt[j]) / span)
            path_M.append(oG[6, :])
            path_c.append(oc[6] - ROW.get(col[i], "psi_target"))
            tref = ca.DM(TASK_REF[task])
            task_M.append(S[task, :] / ca.repmat(tref, 1, nv))
            task_c.append(r[task] / tref)
        lim = ref.joint_speed
        floors = {"u_s_floor": ref.u_min + s.us_margin, "N_A_floor": s.force_floor / self.weight,
                  "N_B_floor": s.force_floor / self.weight}
        for name, (Gs, cs) in groups.items():
            qp.add_rows(name, ca.vertcat(*Gs), ca.vertcat(*cs), floors[name], BIG)
        for name, (Gs, cs) in (speed.items() if gs.speed_rows else ()):
            lo, hi = (-BIG, lim) if name.endswith("max") else (-lim, BIG)
            qp.add_rows(name, ca.vertcat(*Gs), ca.vertcat(*cs), lo, hi)
        if limit[0]:
            qp.add_rows("task_bounds", ca.vertcat(*limit[0]), ca.vertcat(*limit[1]), -BIG, 0.0)
        r, S = states[N]
        Wf = ROW.get(col[N], "Wf")
        shift = self.rest(e) - self.z_rest  # the estimated machine's rest (``rest``) off the told one's
        M_go, c_go = ca.mtimes(Wf.T, S), ca.mtimes(Wf.T, r)
        g_drift = 2 * ca.mtimes(S.T, ca.mtimes(ROW.get(col[N], "Ee"), e))  # the parameters' drift after the window
        if gs.end_tail:  # the window's end after t_f: the tail's swing on the estimated machine
            M_end, c_end = self._end_cost(theta, e, r - shift, S)
            pad = M_end.shape[0] - NZ
            past = k + N >= ref.K
            M_go = ca.if_else(past, M_end, ca.vertcat(M_go, ca.MX(pad, nv)))
            g_drift = ca.if_else(past, ca.MX(nv, 1), g_drift)
            c_go = ca.if_else(past, c_end, ca.vertcat(c_go, ca.MX(pad, 1)))
        qp.add_cost("cost_to_go", 1.0, M_go, c_go)
        qp.add_quadratic("cost_to_go_drift", ca.MX(nv, nv), g_drift)
        qp.add_cost("swing_path", gs.w_path / PSI_REF**2 / len(points), ca.vertcat(*path_M), ca.vertcat(*path_c))
        qp.add_cost("task", s.w_task * gs.row_every * ref.h / T, ca.vertcat(*task_M), ca.vertcat(*task_c))
        start = 1
        for b, n in enumerate(gs.blocks):
            qp.add_cost(f"jerk_{b}", s.w_jerk * n * ref.h / T, E[b], ca.DM.zeros(nf))
            per = [col[i] for i in range(start, start + n)]
            lo = per[0][[ROW.fields["dulo"][0] + c for c in self.free]]
            hi = per[0][[ROW.fields["duhi"][0] + c for c in self.free]]
            for c in per[1:]:
                lo = ca.fmax(lo, c[[ROW.fields["dulo"][0] + c_ for c_ in self.free]])
                hi = ca.fmin(hi, c[[ROW.fields["duhi"][0] + c_ for c_ in self.free]])
            qp.bound(f"jerk_{b}", lo, hi)
            start += n
        qp.add_linear("safety_slack", s.slack_weight, "safety_slack")
        qp.add_linear("limit_slack", s.slack_weight, "limit_slack")
        qp.bound("safety_slack", 0.0, BIG)
        qp.bound("limit_slack", 0.0, BIG)
        us_G = ca.vertcat(*groups["u_s_floor"][0]) - ca.repmat(e_safe, len(points), 1)
        n_G = (ca.vertcat(*groups["N_A_floor"][0], *groups["N_B_floor"][0])
               - ca.repmat(e_safe, 2 * len(points), 1)) * self.weight
        n_c = ca.vertcat(*groups["N_A_floor"][1], *groups["N_B_floor"][1]) * self.weight
        return qp, {"us": (ca.vertcat(*groups["u_s_floor"][1]), us_G), "N": (n_c, n_G)}


def _estimator_function(base, sm, filt, delay: float) -> ca.Function:
    """``sf_estimate(k, measurement, x, P, c0, c1, c2, lag) -> x, P, xp_k, finite, learn, gust, tracking, lag``:
    the lag identifier, the filter's predict and update at the measurement's time and its forecast to t_k."""
    ref, model, h, lag = base.reference, base.model, base.period, base.settings.lag
    theta_n = np.asarray(model.scenario_values, float)
    ks, m = ca.SX.sym("k"), ca.SX.sym("measurement", 6)
    xs, Ps = ca.SX.sym("x", NS), ca.SX.sym("P", NS, NS)
    cs = [ca.SX.sym(f"c{i}", CMD.size) for i in range(3)]
    fin = 1
    for i in range(6):
        fin = ca.logic_and(fin, ca.fabs(m[i]) < 1e300)  # false for nan and inf (x - x == 0 simplifies to true)
    mo = ca.if_else(fin, m, ca.DM.zeros(6))
    off = h - delay
    tk = [CMD.get(c, "task") for c in cs]
    uk = [CMD.get(c, "jerk") for c in cs]
    na = max(1, math.ceil(delay / 0.01 - 1e-9)) if filt.lagged else 1
    nb = max(1, math.ceil(off / 0.01 - 1e-9)) if filt.lagged else 1
    x, P = filt.predict(xs, Ps, _cubic(tk[0], uk[0], off), uk[0], (ks >= 2) * delay, na)
    x, P = filt.predict(x, P, tk[1], uk[1], (ks >= 1) * off, nb)
    lag_in = ca.SX.sym("lag", LAG.size)
    t_m = ca.fmax(ks * h - delay, 0.0)
    lag_out = lag_observe(lag, setpoint_function(model.ik_rates), lag_in, ks, t_m, mo[3:6], cs[0], cs[1], h, fin)
    arm = ca.if_else(ks >= 1, _cubic(tk[1], uk[1], off), tk[2])
    q_arm = model.ik_rates(arm[0:3], arm[3:6], arm[6:9])[0]
    tracking = ca.mmax(ca.fabs(mo[3:6] - q_arm))
    known = ca.logic_or(LAG.get(lag_out, "identified"), float(lag.prior > 0))
    # the filter's arm is the commanded chain: true while the set-points' lead is the identified lag
    led = ca.fabs(CMD.get(cs[1], "lead") - LAG.get(lag_out, "tau")) < LEAD_TOLERANCE
    learn = ca.logic_and(ca.logic_and(known, led), tracking <= lag.tolerance + 4.0 * lag.joint_noise)
    xu, Pu, gust, only = filt.update(x, P, mo[0:3], learn)
    use = ca.logic_and(fin, ks >= 1)
    x, P = ca.if_else(use, xu, x), ca.if_else(use, Pu, P)
    heave = rest_state(model, np.asarray(model.ik_rates(ref.zs[0, 0:3], np.zeros(3), np.zeros(3))[0]).ravel(),
                       theta_n)[2]
    x_init = ca.vertcat(mo[0], mo[2], heave, mo[1], base.request.initial_swing_rate, 0.0, ca.DM.zeros(NE + 1))
    x = ca.if_else(ks == 0, x_init, x)
    P = ca.if_else(ks == 0, ca.DM(filt.P0), P)
    zf = sm.step(ca.vertcat(_cubic(tk[1], uk[1], off), x[:NXP]), uk[1], filt.theta(x), delay)
    xp_k = ca.if_else(ks >= 1, zf[9:], x[:NXP])
    return ca.Function("sf_estimate", [ks, m, xs, Ps, *cs, lag_in], [x, P, xp_k, fin, learn,
                                                                          ca.logic_and(gust, use), tracking, lag_out])


def _command_function(base) -> ca.Function:
    """``sf_command(k, c_k, du, uref, failed, tau) -> command of period k + 1, guarded``: the last guard, the
    landing after t_f, the brake after a sensor failure, the set-points' lead following the lag ``tau``."""
    ref, model, h, lag = base.reference, base.model, base.period, base.settings.lag
    ks = ca.SX.sym("k")
    c2 = ca.SX.sym("c2", CMD.size)
    tk2, uk2 = CMD.get(c2, "task"), CMD.get(c2, "jerk")
    du1, uref1 = ca.SX.sym("du", NU), ca.SX.sym("uref", NU)
    failed = ca.SX.sym("failed")
    x0 = _cubic(tk2, uk2, h)
    jerk, guarded = _guard(x0, uref1, du1, ref, h, model, base.limits)
    land = _jerk_maps(h, LANDING_PERIODS)
    dev = x0 - ca.DM(ref.zs[-1, :9])
    steps = ca.fmax(ref.K + LANDING_PERIODS - (ks + 1), 3)  # (as command.land_jerk's periods, at least 3)
    u_land = ca.DM.zeros(3)
    for n in range(3, LANDING_PERIODS + 1):
        jerk_n = ca.vertcat(*[ca.dot(ca.DM(land[n - 1]), dev[[c, c + 3, c + 6]]) for c in range(3)])
        u_land = ca.if_else(steps == n, jerk_n, u_land)
    ulo, uhi = np.where(np.isfinite(ref.ulo), ref.ulo, -BIG), np.where(np.isfinite(ref.uhi), ref.uhi, BIG)
    u_land = ca.fmin(ca.fmax(u_land, ulo), uhi)
    u_brake = brake_expression(x0, h, ref.ulo, ref.uhi)
    motion = ks + 1 < ref.K
    jerk = ca.if_else(failed, u_brake, ca.if_else(motion, jerk, u_land))
    guarded = ca.logic_and(ca.logic_and(guarded, motion), ca.logic_not(failed))
    tau = ca.SX.sym("tau")
    lead = CMD.get(c2, "lead") + CMD.get(c2, "lead_rate") * h  # the lead follows the lag at a bounded rate
    most = lag.lead_rate * h
    cmd = CMD.pack({"task": x0, "jerk": jerk, "lead": lead, "lead_rate": ca.fmin(ca.fmax(tau - lead, -most), most) / h})
    return ca.Function("sf_command", [ks, c2, du1, uref1, failed, tau], [cmd, guarded])


#: the monitor's stop reasons (bits of the diagnostics' ``reasons``)
REASONS = ("predicted min u_s", "estimated ceiling", "a support's predicted load", "the QP cannot keep u_s")


def _ceiling_function(base) -> ca.Function:
    """u_s at rest in the end pose as a function of the relative parameter errors e (4,): exact in the mass
    error on a grid (linear interpolant, -0.8 .. 2), first order in the others (``limiter.rest_ceiling``), and its
    gradient (1, 4)."""
    model, sm, ref = base.model, base.step_model, base.reference
    theta = np.asarray(model.scenario_values, float)
    pose = ref.zs[-1, 0:3]
    grid = np.linspace(-0.8, 2.0, 57)
    values = [rest_ceiling(model, sm, pose, theta * (1 + np.r_[g, 0.0, 0.0, 0.0])) for g in grid]
    c0 = rest_ceiling(model, sm, pose, theta)
    grad = [(rest_ceiling(model, sm, pose, theta * (1 + 1e-4 * np.eye(NTH)[i])) - c0) / 1e-4 for i in (1, 2, 3)]
    tab = ca.interpolant("sf_ceiling", "linear", [grid], values)
    e = ca.MX.sym("e", NTH)
    value = tab(e[0]) + ca.dot(ca.DM(grad), e[1:])
    return ca.Function("sf_ceiling_of", [e], [value, ca.jacobian(value, e)])


def _monitor(base, ceiling, k, e, cov, us_min, n_min, soft, since, stopped) -> dict:
    """The stability limiter's stop (``limiter.StabilityMonitor.assess`` without its lower bounds and warnings):
    after the grace, the estimate of the window's predicted min u_s below u_min + stop_margin or of the end
    pose's ceiling below u_min + ceiling_margin, a support's predicted load at the tyre floor, or the QP unable
    to keep u_s, for ``persistence`` s on end; a stop stays (the command brakes to rest)."""
    ls, ref, h = base.settings.limiter, base.reference, base.period
    t = k * h
    settled = ca.logic_and(t >= ls.settled_grace - 1e-9, ca.sqrt(cov[0, 0]) < ls.settled)
    judged = ca.logic_or(t >= ls.grace - 1e-9, settled)
    ceil, grad = ceiling(e)  # (its lower bound at ``confidence`` standard deviations, first order)
    ceil_low = ceil - ls.confidence * ca.sqrt(ca.fmax(ca.mtimes([grad, cov, grad.T]), 0.0))
    floor = ref.u_min + ls.stop_margin
    # the window's predictions count while its QP plans the motion (as the Python MPC's: none once fewer than
    # three periods are left, ``frozen``, nor in the landing after t_f, where the solution is not used)
    planning = k + 1 <= ref.K - 3
    us_min = ca.if_else(planning, us_min, BIG)
    bits = [us_min < floor, ceil < ref.u_min + ls.ceiling_margin, ca.logic_and(planning, n_min <= ls.tyre_floor),
            ca.logic_and(planning, soft)]
    reasons = sum(ca.if_else(b, 2.0**i, 0.0) for i, b in enumerate(bits))
    lasting = ca.logic_and(judged, reasons > 0)
    since = ca.if_else(lasting, ca.if_else(since < 0, t, since), -1.0)
    now = ca.logic_and(lasting, t - since >= ls.persistence - 1e-9)
    stopped = ca.logic_or(stopped, ca.logic_and(now, float(ls.act)))
    # warn: the ceiling's lower bound, or the window's predicted min u_s (its estimate), within warn_margin
    near = ca.logic_or(ceil_low < ref.u_min + ls.warn_margin, us_min < ref.u_min + ls.warn_margin)
    warn = ca.logic_and(ca.logic_and(judged, ca.logic_not(stopped)), ca.logic_or(near, lasting))
    return {"stopped": stopped, "since": since, "ceiling": ceil, "ceiling_low": ceil_low, "warn": warn,
            "reasons": ca.if_else(judged, reasons, 0.0)}


def build_update(base, delay: float = 0.0, gs: GeneratedSettings | None = None) -> tuple:
    """The update Function of a ``Controller`` ``base`` (its plan, reference, model and settings).

    Returns (Function ``sf_controller_update(k, measurement (6,), memory) -> (command, memory, diagnostics)``,
    the memory's ``Layout``, its initial value (numpy), the plan's table (n, ROW.size)).
    """
    gs = gs or GeneratedSettings(mpc=base.settings.mpc)
    ref, model, h = base.reference, base.model, base.period
    delay = float(delay)
    if not 0.0 <= delay <= h:
        raise SwingfreeError(f"the sensors' delay {delay} s: the generated controller expects one in [0, {h}] s "
                             "(at most one control period)")
    sm = StepModel.build(model, h, compiled=False)
    table = plan_table(base.step_model, model, ref, gs)
    tab = ca.interpolant("sf_plan", "linear", [np.arange(table.shape[0], dtype=float)], table.ravel())
    qb = _QPBuilder(tab, ref, model, gs, sm)
    theta_n = np.asarray(model.scenario_values, float)
    lag = base.settings.lag
    filt = _Filter(sm, theta_n, base.settings.estimator, lagged=lag.prior > 0)
    ceiling = _ceiling_function(base)
    estimate = _estimator_function(base, sm, filt, delay)
    command = _command_function(base)
    # --- the QP's size, then the memory
    km, zm, em, dm = ca.MX.sym("k"), ca.MX.sym("z", NZ), ca.MX.sym("e", NE), ca.MX.sym("du0", NU)
    wm = ca.MX.sym("du_prev", NU, gs.horizon)
    qp0, _ = qb.build(km, zm, em, dm, wm)
    nv, nc = qp0.nv, sum(r.G.shape[0] for r in qp0.rows)
    MEM = Layout([("x", NS), ("P", (NS, NS)), ("c0", CMD.size), ("c1", CMD.size), ("c2", CMD.size),
                  ("du_plan", (NU, 3)), ("du_window", (NU, gs.horizon)), ("lag", LAG.size), ("since", 1),
                  ("stopped", 1), ("failed", 1)])
    # --- the update (MX)
    k, meas, mem = ca.MX.sym("k"), ca.MX.sym("measurement", 6), ca.MX.sym("memory", MEM.size)
    c = [MEM.get(mem, f"c{i}") for i in range(3)]
    x, P, xp_k, fin, learn, gust, tracking, lag_out = estimate(k, meas, MEM.get(mem, "x"), MEM.get(mem, "P"), *c,
                                                               MEM.get(mem, "lag"))
    tau = LAG.get(lag_out, "tau")
    failed = ca.logic_or(MEM.get(mem, "failed"), ca.logic_not(fin))
    e = x[NXP:NXP + NE]
    row_k = tab(k)
    z_k = ca.vertcat(CMD.get(c[2], "task"), xp_k)
    du0 = CMD.get(c[2], "jerk") - ROW.get(row_k, "uref")
    qp, pred = qb.build(k, z_k, e, du0, MEM.get(mem, "du_window"))
    sol = ipm(qp.standard(), gs.ipm)
    v = sol["v"]
    # the corrections of periods k + 1 .. k + horizon (the next update's linearisation with ``rollout``)
    window = [ca.mtimes(qb.Fsel, v[qp.index(f"jerk_{qb.block_of[i]}")]) * ROW.get(tab(k + i), "active")
              for i in range(1, gs.horizon)]
    window = ca.horzcat(*window, ca.DM.zeros(NU, 1))
    us_min = ca.mmin(pred["us"][0] + ca.mtimes(pred["us"][1], v))
    n_min = ca.mmin(pred["N"][0] + ca.mtimes(pred["N"][1], v))
    plan = ca.horzcat(*[ca.mtimes(qb.Fsel, v[qp.index(f"jerk_{qb.block_of[i]}")])
                        for i in (1, 2, 3)])  # periods k+1..k+3
    kept = MEM.get(mem, "du_plan")
    kept = ca.horzcat(kept[:, 1:], ca.DM.zeros(NU, 1))
    frozen = k + 1 > ref.K - 3  # fewer than three periods left: the last solve's corrections (as the MPC)
    plan = ca.if_else(frozen, kept, plan)
    du1 = plan[:, 0]
    uref1 = ROW.get(tab(k + 1), "uref")
    slack = ca.vertcat(v[qp.index("safety_slack")], v[qp.index("limit_slack")])
    cap = gs.mpc.us_margin - gs.mpc.hard_margin
    sigma = ca.sqrt(ca.diag(P)[NXP:NXP + NE])
    cov = P[NXP:NXP + NE, NXP:NXP + NE]  # the relative parameter errors' covariance
    monitor = _monitor(base, ceiling, k, e, cov, us_min, n_min, slack[0] > cap + 1e-6, MEM.get(mem, "since"),
                       MEM.get(mem, "stopped"))
    cmd, guarded = command(k, c[2], du1, uref1, ca.logic_or(failed, monitor["stopped"]), tau)
    status = ca.if_else(failed, 4, ca.if_else(k + 1 >= ref.K - 3, 3, ca.if_else(slack[0] > cap + 1e-6, 2,
                                                                              ca.if_else(sol["primal"] > PRIMAL_TOL,
                                                                                         1, 0))))
    theta = filt.thn * (1.0 + e)
    diag = DIAG.pack({"lag": tau, "theta": theta, "sigma": sigma, "bias": x[NS - 1], "xp": xp_k, "status": status,
                      "slack": slack, "primal": sol["primal"], "us_min": us_min, "n_min": n_min,
                      "ceiling": monitor["ceiling"], "ceiling_low": monitor["ceiling_low"], "warn": monitor["warn"],
                      "stop": monitor["stopped"], "reasons": monitor["reasons"],
                      "guarded": guarded, "learn": learn, "gust": gust, "tracking": tracking})
    mem_out = MEM.pack({"x": x, "P": P, "c0": c[1], "c1": c[2], "c2": cmd, "du_plan": plan, "du_window": window,
                        "lag": lag_out, "since": monitor["since"], "stopped": monitor["stopped"], "failed": failed})
    fn = ca.Function("sf_controller_update", [k, meas, mem], [cmd, mem_out, diag],
                     ["k", "measurement", "memory"], ["command", "memory_out", "diagnostics"])
    c0 = CMD.pack({"task": ref.zs[0, :9], "jerk": ref.us[0], "lead": float(lag.prior), "lead_rate": 0.0},
                  module=np)
    mem0 = MEM.pack({"x": np.zeros(NS), "P": filt.P0, "c0": c0, "c1": c0, "c2": c0, "du_plan": np.zeros((NU, 3)),
                     "du_window": np.zeros((NU, gs.horizon)), "lag": lag_initial(lag), "since": -1.0, "stopped": 0.0,
                     "failed": 0.0}, module=np)
    solve = ca.Function("sf_qp", [km, zm, em, dm, wm], [ipm(qp0.standard(), gs.ipm)["v"]])
    return fn, MEM, mem0, table, {"nv": nv, "nc": nc, "rows": qp.row_slices(), "costs": qp.costs,
                                  "status": STATUS, "builder": qb, "parts": {"estimate": estimate, "command": command,
                                                              "qp": solve}}
