"""The generated controller (#19 part 2): each part against an independent oracle, and the closed loop."""

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from swingfree.closedloop import make_controller, run_closed_loop, run_summary
from swingfree.control.command import brake_jerk
from swingfree.control.estimate import NS, ParameterEstimator
from swingfree.control.generated import BRAKE_PERIODS, CMD, DIAG, ROW, GeneratedSettings, _Filter
from swingfree.control.generated_controller import GeneratedController
from swingfree.control.qp import IPMSettings, NamedQP, ipm
from swingfree.control.stepmodel import StepModel
from swingfree.errors import SwingfreeError
from swingfree.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fig5b():
    problem = load_problem(ROOT / "problems" / "closed_loop_fig5b.toml")
    base = make_controller(problem)
    return problem, base, GeneratedController(base, problem.closed_loop.sensors.delay, compiled=False)


def test_the_interior_point_solve_equals_qpoases_on_the_named_qp(fig5b):
    """The window's QP at a swing the plan does not have: the fixed-iteration IPM (generated as C) and qpOASES
    (an active-set code, not generatable) give the same minimiser."""
    _, base, g = fig5b
    qb = g.info["builder"]
    k = 60
    z = ROW.get(g.table[k], "zl").copy()
    z[10] += math.radians(2.0)
    syms = [ca.MX.sym(n, m) for n, m in (("k", 1), ("z", 15), ("e", 4), ("du0", 3), ("w", (3, 24)))]
    qp, _ = qb.build(*syms)
    M = qp.matrices()
    F = ca.Function("F", syms, [M[n] for n in ("h", "g", "a", "lba", "uba")])
    H, grad, A, lba, uba = (np.asarray(v, float) for v in F(k, z, np.zeros(4), np.zeros(3), np.zeros((3, 24))))
    solver = ca.conic("oracle", "qpoases", {"h": ca.Sparsity.dense(*H.shape), "a": ca.Sparsity.dense(*A.shape)},
                      {"printLevel": "none"})
    ref = np.asarray(solver(h=H, g=grad, a=A, lba=lba, uba=uba)["x"]).ravel()
    assert solver.stats()["success"]
    v = np.asarray(g.info["parts"]["qp"](k, z, np.zeros(4), np.zeros(3), np.zeros((3, 24)))).ravel()
    assert np.max(np.abs(v - ref)) < 1e-7 * max(1.0, np.max(np.abs(ref)))
    assert np.max(np.abs(v[:-2])) > 1e-3  # it does correct the swing
    # every row is named; the stability rows are where their name says
    rows = qp.row_slices()
    assert {"u_s_floor", "N_A_floor", "N_B_floor", "jerk_0", "safety_slack"} <= set(rows)
    us = rows["u_s_floor"]
    assert np.all(A[us] @ v >= lba.ravel()[us] - 1e-9)
    assert "task_bounds" in rows  # the task state's bounds are the QP's (the guard alone fought it)


@pytest.mark.parametrize("before_end", [12, 6])
def test_the_ipm_equals_qpoases_in_the_end_phase_and_stays_finite(fig5b, before_end):
    """The window reaching past t_f (its terminal cost the estimated machine's tail) with a swing and a parameter
    error: the IPM's 25 steps (and 80: a converged iterate is kept, its next step would be nan) equal qpOASES."""
    _, base, g = fig5b
    qb, K = g.info["builder"], base.reference.K
    k = K - before_end
    z = ROW.get(g.table[k], "zl").copy()
    z[10] += math.radians(1.5)
    e = np.array([0.05, -0.1, 0.2, 0.0])
    syms = [ca.MX.sym(n, m) for n, m in (("k", 1), ("z", 15), ("e", 4), ("du0", 3))]
    wm = ca.MX.sym("w", 3, 24)
    qp, _ = qb.build(*syms, wm)
    M = qp.matrices()
    F = ca.Function("F", [*syms, wm], [M[n] for n in ("h", "g", "a", "lba", "uba")]
                    + [ipm(qp.standard(), IPMSettings(iterations=n))["v"] for n in (25, 80)])
    out = [np.asarray(v, float) for v in F(k, z, e, np.zeros(3), np.zeros((3, 24)))]
    H, grad, A, lba, uba = out[:5]
    solver = ca.conic("oracle", "qpoases", {"h": ca.Sparsity.dense(*H.shape), "a": ca.Sparsity.dense(*A.shape)},
                      {"printLevel": "none"})
    ref = np.asarray(solver(h=H, g=grad, a=A, lba=lba, uba=uba)["x"]).ravel()
    assert solver.stats()["success"]
    for v in out[5:]:
        assert np.all(np.isfinite(v))
        assert np.max(np.abs(v.ravel() - ref)) < 1e-6 * max(1.0, np.max(np.abs(ref)))


def test_the_rollout_model_is_the_baked_one_on_the_told_machine(fig5b):
    """On the plan, on the told machine, with no corrections planned, the RTI rollout's linearisation is the plan's
    own: the two builders' QPs are the same (the rollout recomputes in the Function what the table bakes)."""
    from dataclasses import replace

    from swingfree.control.update import _QPBuilder

    _, base, g = fig5b
    qb = g.info["builder"]
    rti = _QPBuilder(qb.tab, qb.ref, base.model, replace(qb.gs, rollout=True), qb.sm)
    k = 100
    args = [k, ROW.get(g.table[k], "zl"), np.zeros(4), np.zeros(3), np.zeros((3, 24))]
    mats = []
    for b in (rti, qb):
        syms = [ca.MX.sym(n, m) for n, m in (("k", 1), ("z", 15), ("e", 4), ("du0", 3), ("w", (3, 24)))]
        M = b.build(*syms)[0].matrices()
        F = ca.Function("F", syms, [M[n] for n in ("h", "g", "a", "lba")])
        mats.append([np.asarray(v, float) for v in F(*args)])
    for x, y in zip(*mats):
        assert np.max(np.abs(x - y)) <= 1e-6 * max(1.0, np.max(np.abs(y)))
    assert rti.gs.rollout and not qb.gs.rollout and np.max(np.abs(mats[0][1])) > 0


def test_the_cost_to_go_linear_term_is_the_affine_lq_value_gradient():
    """``cost_to_go``'s (W, E) against a brute-force least squares of the same affine LQ problem (random stable
    A, B, drift Pe e per period, the end's rest moved by X e): the value's gradient at r = 0 is 2 E e, its Hessian
    2 W."""
    from types import SimpleNamespace

    from swingfree.control.generated import cost_to_go

    rng = np.random.default_rng(3)
    K, nz = 5, 15
    ref = SimpleNamespace(K=K, h=0.05, free=(1, 2))
    gs = GeneratedSettings()
    A = np.array([np.eye(nz) + 0.1 * rng.standard_normal((nz, nz)) for _ in range(K + 2)])
    B = rng.standard_normal((K + 2, nz, 3))
    Pe = rng.standard_normal((K + 2, nz, 4))
    X = rng.standard_normal((nz, 4))
    usc = np.array([1.0, 5.0, 1.0])
    W_tail = np.eye(6) * 1e-6
    W, E = cost_to_go(A, B, ref, usc, W_tail, gs, Pe, X)
    e = rng.standard_normal(4)
    # the same costs (cost_to_go's Q, R, Q_end)
    T = K * ref.h
    s = gs.mpc
    from swingfree.control.mpc import PSI_REF, TASK_REF
    Q, Q_end = np.zeros((nz, nz)), np.zeros((nz, nz))
    Q_end[9:, 9:] = s.w_swing / PSI_REF**2 * W_tail
    for c in ref.free:
        for off in (0, 3):
            Q[c + off, c + off] = s.w_task * ref.h / T / TASK_REF[c + off] ** 2
        for off in (0, 3, 6):
            Q_end[c + off, c + off] += gs.w_end / TASK_REF[c + off] ** 2
    R = s.w_jerk * ref.h / T * np.eye(2)

    def value(r0):
        # the states as affine functions of the stacked jerks u (K * 2): r_j = a_j + M_j u
        a, Mj = r0.copy(), np.zeros((nz, 2 * K))
        rows, rhs = [], []
        for j in range(K):
            Lq = np.sqrt(Q)  # (Q is diagonal)
            rows.append(Lq @ Mj)
            rhs.append(-Lq @ a)
            Bf = B[j][:, [1, 2]] * usc[[1, 2]]
            a = A[j] @ a + Pe[j] @ e
            Mj = A[j] @ Mj
            Mj[:, 2 * j:2 * j + 2] += Bf
        Lr = np.sqrt(R[0, 0])
        rows.append(Lr * np.eye(2 * K))
        rhs.append(np.zeros(2 * K))
        lam, V = np.linalg.eigh(Q_end)
        Lf = (V * np.sqrt(np.maximum(lam, 0))).T
        rows.append(Lf @ Mj)
        rhs.append(-Lf @ (a - X @ e))
        G, b = np.vstack(rows), np.concatenate(rhs)
        u = np.linalg.lstsq(G, b, rcond=None)[0]
        return float(np.sum((G @ u - b) ** 2))

    d = 1e-3
    grad = np.array([(value(d * np.eye(nz)[i]) - value(-d * np.eye(nz)[i])) / (2 * d) for i in range(nz)])
    assert grad == pytest.approx(2 * E[0] @ e, rel=1e-5, abs=1e-6 * np.max(np.abs(grad)))
    hess = (value(d * np.eye(nz)[0]) + value(-d * np.eye(nz)[0]) - 2 * value(np.zeros(nz))) / d**2
    assert hess == pytest.approx(2 * W[0][0, 0], rel=1e-4)


def test_the_ipm_solves_a_small_qp_with_an_equality_exactly():
    """min (v0 - 2)^2 + (v1 - 1)^2 s.t. v0 + v1 = 1, v0 <= 0.8: by hand v = (0.8, 0.2)."""
    qp = NamedQP([("v", 2)])
    qp.add_cost("target", 1.0, ca.MX(ca.DM.eye(2)), ca.MX(ca.DM([-2.0, -1.0])))
    qp.add_rows("sum", ca.MX(ca.DM([[1.0, 1.0]])), 0.0, 1.0, 1.0)
    qp.bound("v", ca.MX(ca.DM([-5.0, -5.0])), ca.MX(ca.DM([0.8, 5.0])))
    sol = ipm(qp.standard(), IPMSettings(iterations=30))
    v = np.asarray(ca.Function("f", [], [sol["v"]])()["o0"]).ravel()
    assert v == pytest.approx([0.8, 0.2], abs=1e-9)


def test_the_filter_as_expressions_equals_the_python_filter(fig5b):
    """One predict and one update of the generated filter against ``ParameterEstimator`` (numpy)."""
    _, base, _ = fig5b
    model, h = base.model, base.period
    sm = StepModel.build(model, h, compiled=False)
    theta = np.asarray(model.scenario_values, float)
    settings = base.settings.estimator
    filt = _Filter(sm, theta, settings, lagged=False)
    ref = base.reference
    xp0 = ref.zs[20, 9:].copy()
    py = ParameterEstimator(sm, theta, xp0, settings)
    py.x[6:10] = [0.05, -0.03, 0.1, 0.0]  # some parameter errors
    x0, P0 = py.x.copy(), py.P.copy()
    xs, Ps = ca.SX.sym("x", NS), ca.SX.sym("P", NS, NS)
    task, jerk, y = ca.SX.sym("task", 9), ca.SX.sym("jerk", 3), ca.SX.sym("y", 3)
    xp, Pp = filt.predict(xs, Ps, task, jerk, h, 1)
    xu, Pu, _, _ = filt.update(xp, Pp, y, True)
    f = ca.Function("f", [xs, Ps, task, jerk, y], [xu, Pu])
    meas = np.array([xp0[0] + 1e-4, xp0[3] - 2e-4, xp0[1] + 0.002])
    x1, P1 = (np.asarray(v, float) for v in f(x0, P0, ref.zs[20, :9], ref.us[20], meas))
    py.predict([(ref.zs[20, :9], ref.us[20], h)])
    py.update(meas, learn=True)
    assert np.max(np.abs(x1.ravel() - py.x)) < 1e-10
    assert np.max(np.abs(P1 - py.P)) < 1e-10 * np.max(np.abs(py.P))


def test_settings_are_checked_by_name():
    with pytest.raises(SwingfreeError, match="GeneratedSettings.blocks"):
        GeneratedSettings(horizon=24, blocks=(2, 2, 18))
    with pytest.raises(SwingfreeError, match="GeneratedSettings.ctg_jerk"):
        GeneratedSettings(ctg_jerk=0.0)
    with pytest.raises(SwingfreeError, match="GeneratedSettings.row_every"):
        GeneratedSettings(row_every=5)
    with pytest.raises(SwingfreeError, match="IPMSettings.iterations"):
        IPMSettings(iterations=0)
    with pytest.raises(SwingfreeError, match="GeneratedSettings.w_end"):
        GeneratedSettings(w_end=-1.0)
    with pytest.raises(SwingfreeError, match="GeneratedSettings.task_every"):
        GeneratedSettings(task_every=6)
    with pytest.raises(SwingfreeError, match="GeneratedSettings.rollout"):
        GeneratedSettings(rollout="yes")
    with pytest.raises(SwingfreeError, match="IPMSettings.mu_floor"):
        IPMSettings(mu_floor=-1.0)


def test_a_sensor_failure_brakes_the_arm_to_rest(fig5b):
    """From a nominal run, a measurement that is not finite: status failed (sticky) and each command's jerk that
    of ``command.brake_jerk`` (the Python controller's stop) from its task state, until the arm is at rest."""
    _, base, g = fig5b
    ref, h = base.reference, base.period
    memory = g.memory0.copy()
    q = lambda z: np.asarray(base.model.ik_rates(z[0:3], z[3:6], z[6:9])[0]).ravel()  # noqa: E731
    cmds = []
    for k in range(140):
        z = ref.zs[max(k - 1, 0)]  # the sensors' delay: one period
        values = np.r_[z[9], z[12], z[10], q(z)] if k < 40 else np.full(6, np.nan)
        cmd, memory, diag = (a.copy() for a in g._update(float(k), values, memory))
        cmds.append((cmd, diag))
    status = [int(d[DIAG.fields["status"][0]]) for _, d in cmds]
    assert all(s != 4 for s in status[:40]) and all(s == 4 for s in status[40:])
    for cmd, _ in cmds[40:]:
        x0 = CMD.get(cmd, "task")
        assert CMD.get(cmd, "jerk") == pytest.approx(brake_jerk(x0, h, BRAKE_PERIODS, ref.ulo, ref.uhi), abs=1e-9)
    rates = np.array([CMD.get(c, "task")[3:9] for c, _ in cmds])
    assert np.max(np.abs(rates[38])) > 0.5  # moving when the sensor fails
    assert np.max(np.abs(rates[-1])) < 1e-3  # at rest at the end


def test_the_closed_loop_meets_the_targets_on_the_real_bench(fig5b):
    """Fig. 5b's lift on the real bench (sling 10 % longer and elastic, 0.2 s servos told 0.15 s, a 300 N gust,
    noisy biased sensors, 50 ms delay) with the generated controller: ok, swing-free, above u_min, estimates."""
    problem, base, g = fig5b
    run = run_closed_loop(problem, controller=g)
    s = run_summary(run)
    assert s["status"] == "ok", s["message"]
    assert s["residual_swing_deg"] < 0.2
    assert s["min_us_dyn"] >= base.reference.u_min
    assert s["estimates"]["sling_length"] == pytest.approx(1.65, rel=0.02)
    assert s["estimates"]["actuator_lag_s"] == pytest.approx(0.2, abs=0.005)
    assert s["estimates"]["sensor_bias_deg"] == pytest.approx(0.3, abs=0.05)
    assert s["qp_failures"] == 0


def test_the_monitor_warns_on_the_ceilings_lower_bound(fig5b):
    """The monitor's warn level: the ceiling's lower bound is the estimate less ``confidence`` standard deviations
    (its gradient by central differences of the ceiling, the covariance of the errors), and it warns when that
    bound (or the predicted min u_s) comes within ``warn_margin`` of u_min, after the grace, without stopping."""
    from swingfree.control.update import _ceiling_function, _monitor

    _, base, _ = fig5b
    ls, u_min = base.settings.limiter, base.reference.u_min
    ceiling = _ceiling_function(base)
    k, e, cov, us = ca.MX.sym("k"), ca.MX.sym("e", 4), ca.MX.sym("cov", 4, 4), ca.MX.sym("us")
    m = _monitor(base, ceiling, k, e, cov, us, ca.MX(1e5), ca.MX(0), ca.MX(-1.0), ca.MX(0))
    f = ca.Function("f", [k, e, cov, us], [m["ceiling"], m["ceiling_low"], m["warn"], m["stopped"]])
    e0 = np.array([0.12, 0.05, -0.1, 0.0])  # (the mass error mid-cell of the ceiling's grid)
    cov0 = np.diag([0.05, 0.02, 0.1, 0.2]) ** 2
    c, low, _, _ = (float(v) for v in f(40, e0, cov0, 2.0))
    d = 1e-5
    grad = np.array([(float(ceiling(e0 + d * np.eye(4)[i])[0]) - float(ceiling(e0 - d * np.eye(4)[i])[0])) / (2 * d)
                     for i in range(4)])
    assert low == pytest.approx(c - ls.confidence * math.sqrt(grad @ cov0 @ grad), rel=1e-6)
    assert low < c
    # a covariance that brings the lower bound within the margin warns (after the grace), and stops nothing
    wide = np.diag([1.0, 0.0, 0.0, 0.0]) * ((c - u_min - 0.5 * ls.warn_margin) / (ls.confidence * abs(grad[0]))) ** 2
    assert float(f(40, e0, wide, 2.0)[1]) < u_min + ls.warn_margin
    assert float(f(40, e0, wide, 2.0)[2]) == 1.0 and float(f(40, e0, wide, 2.0)[3]) == 0.0
    assert float(f(40, e0, cov0, 2.0)[2]) == (1.0 if low < u_min + ls.warn_margin else 0.0)
    assert float(f(40, e0, 0 * cov0, u_min + 0.5 * ls.warn_margin)[2]) == 1.0  # the predicted min u_s
    assert float(f(0, e0, wide, 2.0)[2]) == 0.0  # within the grace: nothing


def test_the_ipm_stays_finite_on_the_heavy_lifts_end_phase_qps():
    """The heavy lift's window in its last 2 s, 30 random swings (+-3 deg, +-5 deg/s) and parameter errors
    (+-15 %): every IPM solve is finite and qpOASES' minimiser. (Measured before the fix, the same draws with
    300 trials: 95 nan solves, which the C's fmin/fmax turned into jerks at their limits.)"""
    problem = load_problem(ROOT / "problems" / "closed_loop_heavy.toml")
    base = make_controller(problem)
    g = GeneratedController(base, problem.closed_loop.sensors.delay, compiled=False)
    qb, K = g.info["builder"], base.reference.K
    syms = [ca.MX.sym(n, m) for n, m in (("k", 1), ("z", 15), ("e", 4), ("du0", 3), ("w", (3, 24)))]
    qp, _ = qb.build(*syms)
    M = qp.matrices()
    F = ca.Function("F", syms, [M[n] for n in ("h", "g", "a", "lba", "uba")] + [ipm(qp.standard(), IPMSettings())["v"]])
    solver = ca.conic("oracle", "qpoases", {"h": ca.Sparsity.dense(qp.nv, qp.nv),
                                            "a": ca.Sparsity.dense(M["a"].shape[0], qp.nv)},
                      {"printLevel": "none"})
    rng = np.random.default_rng(0)
    for _ in range(30):
        k = int(rng.integers(K - 40, K - 3))
        z = ROW.get(g.table[k], "zl").copy()
        z[10] += math.radians(rng.uniform(-3, 3))
        z[13] += math.radians(rng.uniform(-5, 5))
        z[9] += rng.uniform(-1e-3, 1e-3)
        e = np.r_[rng.uniform(-0.15, 0.15, 3), 0.0]
        H, grad, A, lba, uba, v = (np.asarray(x, float) for x in F(k, z, e, np.zeros(3), np.zeros((3, 24))))
        assert np.all(np.isfinite(v))
        ref = np.asarray(solver(h=H, g=grad, a=A, lba=lba, uba=uba)["x"]).ravel()
        assert solver.stats()["success"]
        assert np.max(np.abs(v.ravel() - ref)) < 1e-5 * max(1.0, np.max(np.abs(ref)))


@pytest.mark.parametrize("after", [0, 5, 16, 19, 25])
def test_the_landing_is_the_python_controllers(fig5b, after):
    """After t_f the command lands the task state at the plan's end at rest by K + LANDING (at least 3 periods),
    re-planned each period: ``command.land_jerk`` with the Python controller's period count (where its jerks are
    within the limits), not a 3-period dead-beat (measured: -64 and +117 m/s^3 for a 0.03 m/s rate left at t_f,
    24x the jerk limit, a kick that swung the payload)."""
    from swingfree.control.command import land_jerk
    from swingfree.control.controller import LANDING
    from swingfree.control.generated import LANDING_PERIODS, _cubic

    _, base, g = fig5b
    ref, h = base.reference, base.period
    assert LANDING_PERIODS == LANDING
    k = ref.K - 1 + after
    end = ref.zs[-1, :9]
    scale = 1.0 if after < 10 else 0.01  # (near K + LANDING only a small deviation lands in 3 periods)
    task = end + scale * np.r_[0.0, 0.004, -0.001, 0.0, 0.03, 0.004, 0.0, -0.1, 0.02]
    c2 = CMD.pack({"task": task, "jerk": np.zeros(3), "lead": 0.2, "lead_rate": 0.0}, module=np)
    cmd, _ = g.info["parts"]["command"](k, c2, np.zeros(3), np.zeros(3), 0, 0.2)
    x0 = np.asarray(ca.evalf(_cubic(ca.DM(task), ca.DM.zeros(3), h))).ravel()
    want = land_jerk(x0, end, h, ref.ulo, ref.uhi, ref.K + LANDING - (k + 1))
    periods = max(3, ref.K + LANDING - (k + 1))
    plain = land_jerk(x0, end, h, np.full(3, -np.inf), np.full(3, np.inf), periods)
    assert want == pytest.approx(plain, abs=1e-12)  # within the limits: the Python one takes no more periods
    assert np.asarray(CMD.get(np.asarray(cmd).ravel(), "jerk")) == pytest.approx(want, abs=1e-9)


def test_the_monitor_judges_the_windows_predictions_only_while_it_plans(fig5b):
    """A predicted min u_s below the stop floor, a support at the tyre floor or a soft QP count while the QP plans
    the motion; once fewer than three periods are left (the solution frozen, then the landing) they do not, as
    the Python MPC gives no prediction then (measured: two false stops at 11.85 and 12.55 s, both from the
    window's prediction in the landing); the ceiling still counts."""
    from swingfree.control.update import _ceiling_function, _monitor

    _, base, _ = fig5b
    ls, ref = base.settings.limiter, base.reference
    ceiling = _ceiling_function(base)
    k, us, n, soft, e = ca.MX.sym("k"), ca.MX.sym("us"), ca.MX.sym("n"), ca.MX.sym("soft"), ca.MX.sym("e", 4)
    m = _monitor(base, ceiling, k, e, ca.MX(4, 4), us, n, soft, ca.MX(-1.0), ca.MX(0))
    f = ca.Function("f", [k, us, n, soft, e], [m["reasons"]])
    low = ref.u_min + 0.5 * ls.stop_margin
    for bit, args in ((1, (low, 1e5, 0)), (4, (2.0, 0.0, 0)), (8, (2.0, 1e5, 1))):
        assert int(float(f(ref.K - 4, *args, np.zeros(4)))) == bit  # planning
        assert int(float(f(ref.K - 3, *args, np.zeros(4)))) == 0    # frozen
        assert int(float(f(ref.K + 5, *args, np.zeros(4)))) == 0    # landing
    assert int(float(f(ref.K + 5, 2.0, 1e5, 0, np.array([5.0, 0, 0, 0])))) == 2  # the ceiling (a heavy payload)


def test_the_tails_rest_is_the_estimated_machines_exact_rest(fig5b):
    """The rest state the window's tail swing is measured from (``_QPBuilder.rest``) against ``stepmodel.rest_state``
    (scipy's root on the same potential) on machines 15 % / 30 % off the told one: exact with ``exact_rest``; the
    first-order estimate it replaced is a tenth of a degree off in pitch when the tyres are 30 % softer."""
    from swingfree.control.stepmodel import rest_state
    from swingfree.control.update import _QPBuilder

    _, base, g = fig5b
    ref, model = base.reference, base.model
    theta = np.asarray(model.scenario_values, float)
    qa = np.asarray(model.ik_rates(ref.zs[-1, 0:3], np.zeros(3), np.zeros(3))[0]).ravel()
    e = ca.MX.sym("e", 4)
    qb = g.info["builder"]
    first = _QPBuilder(None, ref, model, GeneratedSettings(exact_rest=False), qb.sm)
    exact_fn = ca.Function("exact", [e], [qb.rest(e)])
    first_fn = ca.Function("first", [e], [first.rest(e)])
    for err in ([0.0, 0.0, -0.3, 0.0], [0.15, -0.15, 0.3, -0.5], [-0.15, 0.15, -0.3, 0.0]):
        truth = rest_state(model, qa, theta * (1 + np.array(err)))
        got = np.asarray(exact_fn(err)).ravel()
        assert np.max(np.abs(got[9:] - truth)) < 1e-10
        assert np.allclose(got[:9], ref.zs[-1, :9])
    off = np.asarray(first_fn([0.0, 0.0, -0.3, 0.0])).ravel()[9] - rest_state(model, qa, theta * [1, 1, 0.7, 1])[0]
    assert abs(math.degrees(off)) > 0.05



def test_a_soft_tyre_corner_of_the_real_bench_keeps_its_swing_down():
    """Fig. 5b's real-bench corner m -15 %, L -15 %, k -30 % (as ``scripts/closed_loop_sweep.py``'s ``variants``),
    the worst of session 6's window (1,1,1,2,2,4,4,8 blocks, the first-order rest: 0.92 deg,
    scripts/closed_loop_generated.py --variant): ok, above u_min and under 0.7 deg with this session's blocks of
    4 periods and the exact rest (measured 0.56)."""
    import tomllib

    from swingfree.problem import problem_from_dict

    d = tomllib.loads((ROOT / "problems" / "closed_loop_fig5b.toml").read_text())
    told = d["payload"]["mass"], d["payload"]["sling_length"], d["supports"]["stiffness"], d["supports"]["damping"]
    d["plant"] = {"mass": told[0] * 0.85, "sling_length": told[1] * 0.85, "stiffness": told[2] * 0.7,
                  "damping": 0.5 * told[3], "actuator_time_constant_s": 0.2, "sling_stiffness": 2.0e6}
    d["actuators"] = {"time_constant_s": 0.15}
    d["disturbance"] = {"time": 4.0, "force_N": -300.0, "duration_s": 1.5}
    d["sensors"] = {"rate_hz": 20.0, "delay_s": 0.05, "swing_noise_deg": 0.2, "swing_bias_deg": 0.3,
                    "pitch_noise_deg": 0.02, "pitch_rate_noise_deg_s": 0.1, "joint_noise_deg": 0.05}
    problem = problem_from_dict(d, source="corner m-15% L-15% k-30%")
    base = make_controller(problem)
    g = GeneratedController(base, problem.closed_loop.sensors.delay, compiled=False)
    s = run_summary(run_closed_loop(problem, controller=g))
    assert s["status"] == "ok", s["message"]
    assert s["min_us_dyn"] >= base.reference.u_min
    assert s["residual_swing_deg"] < 0.7
