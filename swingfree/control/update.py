"""``build_update``: the generated controller's update Function (see ``generated`` for its parts).

The QP is declared by name (``qp.NamedQP``): the variables ``jerk_b`` (one block of jerk corrections per
entry of ``GeneratedSettings.blocks``, in units of the jerk limits), ``safety_slack`` and ``limit_slack``;
the rows ``u_s_floor``, ``N_A_floor``, ``N_B_floor``, ``theta{2,3,4}_d_max``/``_min`` at every row point of
the window and the box rows of each block; the costs ``cost_to_go`` (at the window's end: the unconstrained
LQ cost of the rest of the motion, with the swing after t_f and the task state off the plan's end at rest as a
heavy penalty, not an equality, so that the QP is always feasible), ``swing_path``, ``jerk_b``, ``task``,
``safety_slack``, ``limit_slack``.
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
    usc_of,
)
from .mpc import PSI_REF, TASK_REF
from .qp import BIG, Layout, NamedQP, ipm
from .stepmodel import NTH, NU, NZ, OUTPUTS, StepModel, rest_state

#: the filter learns the parameters only while the set-points' lead is within this of the identified lag [s]
LEAD_TOLERANCE = 2e-3
#: the primal residual (scaled rows) above which a solve counts as inaccurate
PRIMAL_TOL = 1e-3


def _rest_sensitivity(model, ref, theta) -> np.ndarray:
    """d xp_rest / d e (6, 4): the end pose's rest state per relative parameter error (differences)."""
    qa = np.asarray(model.ik_rates(ref.zs[-1, 0:3], np.zeros(3), np.zeros(3))[0]).ravel()
    x0 = rest_state(model, qa, theta)
    out = np.zeros((NXP, NTH))
    for i in range(NTH):
        de = 1e-5
        out[:, i] = (rest_state(model, qa, theta * (1 + de * np.eye(NTH)[i])) - x0) / de
    return out


class _QPBuilder:
    """The window's condensed QP from the plan's table (MX expressions of k, z_k, e and the committed jerk)."""

    def __init__(self, tab, ref, model, gs: GeneratedSettings):
        self.tab, self.ref, self.gs = tab, ref, gs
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
        self.Xe = ca.DM(_rest_sensitivity(model, ref, np.asarray(model.scenario_values, float)))
        self.weight = max(model.params.m5 * model.params.g, 1.0)

    def build(self, k, z_k, e, du0):
        """(NamedQP, u_s prediction (c, G) at the row points)."""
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
        r = z_k - ROW.get(col[0], "zl")
        S = ca.MX(NZ, nv)
        states = [(r, S)]
        for i in range(N):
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
        for i in points:
            r, S = states[i]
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
        r, S = states[N]
        Wf = ROW.get(col[N], "Wf")
        shift = ca.vertcat(ca.DM.zeros(9), ca.mtimes(self.Xe, e))  # the estimated machine's rest, to first order
        qp.add_cost("cost_to_go", 1.0, ca.mtimes(Wf.T, S), ca.mtimes(Wf.T, r - shift))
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
        return qp, (ca.vertcat(*groups["u_s_floor"][1]), us_G)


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
    land = _jerk_maps(h)
    dev = x0 - ca.DM(ref.zs[-1, :9])
    steps = ref.K + 3 - (ks + 1)
    landing = [ca.vertcat(*[ca.dot(ca.DM(g), dev[[c, c + 3, c + 6]]) for c in range(3)]) for g in land]
    u_land = ca.if_else(steps >= 3, landing[2], ca.if_else(steps == 2, landing[1],
                                                             ca.if_else(steps == 1, landing[0], ca.DM.zeros(3))))
    u_brake = brake_expression(x0, h, ref.ulo, ref.uhi)
    motion = ks + 1 < ref.K
    jerk = ca.if_else(failed, u_brake, ca.if_else(motion, jerk, u_land))
    guarded = ca.logic_and(ca.logic_and(guarded, motion), ca.logic_not(failed))
    tau = ca.SX.sym("tau")
    lead = CMD.get(c2, "lead") + CMD.get(c2, "lead_rate") * h  # the lead follows the lag at a bounded rate
    most = lag.lead_rate * h
    cmd = CMD.pack({"task": x0, "jerk": jerk, "lead": lead, "lead_rate": ca.fmin(ca.fmax(tau - lead, -most), most) / h})
    return ca.Function("sf_command", [ks, c2, du1, uref1, failed, tau], [cmd, guarded])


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
    qb = _QPBuilder(tab, ref, model, gs)
    theta_n = np.asarray(model.scenario_values, float)
    lag = base.settings.lag
    filt = _Filter(sm, theta_n, base.settings.estimator, lagged=lag.prior > 0)
    estimate = _estimator_function(base, sm, filt, delay)
    command = _command_function(base)
    # --- the QP's size, then the memory
    km, zm, em, dm = ca.MX.sym("k"), ca.MX.sym("z", NZ), ca.MX.sym("e", NE), ca.MX.sym("du0", NU)
    qp0, _ = qb.build(km, zm, em, dm)
    nv, nc = qp0.nv, sum(r.G.shape[0] for r in qp0.rows)
    MEM = Layout([("x", NS), ("P", (NS, NS)), ("c0", CMD.size), ("c1", CMD.size), ("c2", CMD.size),
                  ("du_plan", (NU, 3)), ("lag", LAG.size), ("failed", 1)])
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
    qp, (us_c, us_G) = qb.build(k, z_k, e, du0)
    sol = ipm(qp.standard(), gs.ipm)
    v = sol["v"]
    plan = ca.horzcat(*[ca.mtimes(qb.Fsel, v[qp.index(f"jerk_{b}")]) for b in range(3)])  # periods k+1..k+3
    kept = MEM.get(mem, "du_plan")
    kept = ca.horzcat(kept[:, 1:], ca.DM.zeros(NU, 1))
    frozen = k + 1 > ref.K - 3  # fewer than three periods left: the last solve's corrections (as the MPC)
    plan = ca.if_else(frozen, kept, plan)
    du1 = plan[:, 0]
    uref1 = ROW.get(tab(k + 1), "uref")
    cmd, guarded = command(k, c[2], du1, uref1, failed, tau)
    slack = ca.vertcat(v[qp.index("safety_slack")], v[qp.index("limit_slack")])
    cap = gs.mpc.us_margin - gs.mpc.hard_margin
    status = ca.if_else(failed, 4, ca.if_else(k + 1 >= ref.K - 3, 3, ca.if_else(slack[0] > cap + 1e-6, 2,
                                                                              ca.if_else(sol["primal"] > PRIMAL_TOL,
                                                                                         1, 0))))
    theta = filt.thn * (1.0 + e)
    sigma = ca.sqrt(ca.diag(P)[NXP:NXP + NE])
    diag = DIAG.pack({"lag": tau, "theta": theta, "sigma": sigma, "bias": x[NS - 1], "xp": xp_k, "status": status,
                      "slack": slack, "primal": sol["primal"], "us_min": ca.mmin(us_c + ca.mtimes(us_G, v)),
                      "guarded": guarded, "learn": learn, "gust": gust, "tracking": tracking})
    mem_out = MEM.pack({"x": x, "P": P, "c0": c[1], "c1": c[2], "c2": cmd, "du_plan": plan, "lag": lag_out,
                        "failed": failed})
    fn = ca.Function("sf_controller_update", [k, meas, mem], [cmd, mem_out, diag],
                     ["k", "measurement", "memory"], ["command", "memory_out", "diagnostics"])
    c0 = CMD.pack({"task": ref.zs[0, :9], "jerk": ref.us[0], "lead": float(lag.prior), "lead_rate": 0.0},
                  module=np)
    mem0 = MEM.pack({"x": np.zeros(NS), "P": filt.P0, "c0": c0, "c1": c0, "c2": c0, "du_plan": np.zeros((NU, 3)),
                     "lag": lag_initial(lag), "failed": 0.0}, module=np)
    solve = ca.Function("sf_qp", [km, zm, em, dm], [ipm(qp0.standard(), gs.ipm)["v"]])
    return fn, MEM, mem0, table, {"nv": nv, "nc": nc, "rows": qp.row_slices(), "costs": qp.costs,
                                  "status": STATUS, "builder": qb, "parts": {"estimate": estimate, "command": command,
                                                              "qp": solve}}


class _Count:
    """What ``closedloop.run_summary`` reads of the Python controller's MPC and lag identifier."""

    def __init__(self, **values):
        self.__dict__.update(values)


class GeneratedController:
    """The closed-loop controller whose whole update is the generated Function (``build_update``), called
    compiled through ``fastcall.DirectBuffer``; the interface of ``controller.Controller`` that the bench
    (``closedloop.run_closed_loop``, ``run_summary``) uses.

    Parameters
    ----------
    base : Controller
        The Python controller of the same problem: its nominal plan, reference, model and settings.
    delay : float
        The sensors' fixed delay [s] (``[sensors] delay_s``), in [0, period].
    settings : GeneratedSettings, optional
    compiled : bool
        Compile the Function to C (cached in ``jitcache.cache_dir()``); False: CasADi's virtual machine.
    """

    def __init__(self, base, delay: float = 0.0, settings: GeneratedSettings | None = None, compiled: bool = True):
        from ..fastcall import DirectBuffer
        from ..jitcache import compiled_functions

        self.base = base
        self.model, self.request, self.plan, self.reference = base.model, base.request, base.plan, base.reference
        self.settings, self.limits, self.delay = base.settings, base.limits, float(delay)
        self.generated_settings = settings or GeneratedSettings(mpc=base.settings.mpc)
        fn, self.layout, self.memory0, self.table, self.info = build_update(base, delay, self.generated_settings)
        self.function = fn
        self.memory = self.memory0.copy()
        lib = compiled_functions([fn], compiled, what="the generated controller", prefix="controller")[0]
        self._update = DirectBuffer(lib)
        self.commands = [base.first_command]
        self.history = []     #: one dict per update: t, theta, sigma, bias, xp, status, slack, ...
        self.guarded = 0      #: commands changed by the last guard
        self.failure: str | None = None
        self.lag = _Count(tau=float(base.settings.lag.prior))
        self.mpc = _Count(failures=0, soft=0)
        self.theta_nominal = np.asarray(self.model.scenario_values, float)

    @property
    def period(self) -> float:
        return self.settings.period

    @property
    def first_command(self):
        return self.commands[0]

    @property
    def theta(self) -> np.ndarray:
        """The current estimate of (m5 [kg], L6x [m], k [N/m], b [Ns/m])."""
        return self.history[-1]["theta"] if self.history else self.theta_nominal

    @property
    def bias(self) -> float:
        return float(self.history[-1]["bias"]) if self.history else 0.0

    @property
    def aborted(self) -> bool:
        return False

    def limiter_report(self) -> dict:
        """The limiter's record (the generated controller has no limiter yet: level ok, nothing stopped)."""
        return {"level": "ok", "first_warn_t": None, "first_stop_t": None, "reason": "", "warn_count": 0,
                "warn_episodes": 0, "min_ceiling_estimate": None, "min_ceiling_lower_bound": None, "levels": [],
                "aborted": False, "manoeuvre": None, "soft_qps": int(self.mpc.soft)}

    def step(self, k: int, values) -> tuple:
        """One call of the generated update: (command (14,), diagnostics) for the measurement ``values`` (6,)."""
        cmd, mem, diag = self._update(float(k), values, self.memory)
        self.memory = mem.copy()
        return cmd.copy(), diag.copy()

    def update(self, measurement):
        """One control update at t_k = k h; returns the command of period k + 1 (a ``Command``)."""
        from .command import Command

        h, k = self.period, len(self.history)
        if not measurement.t <= k * h + 1e-9:
            raise SwingfreeError(f"measurement from t = {measurement.t} s at the update of t = {k * h} s: "
                                 "a measurement cannot come from the future")
        if self.failure is None:
            self.failure = measurement.problem()
        values = np.r_[measurement.values, np.asarray(measurement.joints, float).ravel()]
        cmd, diag = self.step(k, values)
        get = self.layout.get
        status = STATUS[int(round(float(DIAG.get(diag, "status")[0])))]
        guarded = bool(DIAG.get(diag, "guarded")[0] > 0.5)
        self.guarded += int(guarded)
        self.lag.tau = float(DIAG.get(diag, "lag")[0])
        self.mpc.failures += int(status == "inaccurate")
        self.mpc.soft += int(status == "soft")
        command = Command((k + 1) * h, (k + 2) * h, CMD.get(cmd, "task").copy(), CMD.get(cmd, "jerk").copy(),
                          self.model.ik_rates, guarded, float(CMD.get(cmd, "lead")[0]),
                          float(CMD.get(cmd, "lead_rate")[0]))
        self.commands.append(command)
        del get
        self.history.append({"t": k * h, "theta": DIAG.get(diag, "theta").copy(),
                             "sigma": DIAG.get(diag, "sigma").copy(), "bias": float(DIAG.get(diag, "bias")[0]),
                             "xp": DIAG.get(diag, "xp").copy(), "status": status,
                             "slack": float(DIAG.get(diag, "slack")[0]), "primal": float(DIAG.get(diag, "primal")[0]),
                             "us_min": float(DIAG.get(diag, "us_min")[0]), "learn": bool(DIAG.get(diag, "learn")[0]),
                             "gust": bool(DIAG.get(diag, "gust")[0]), "lag": self.lag.tau, "limiter": "ok"})
        return command
