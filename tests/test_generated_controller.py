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
    syms = [ca.MX.sym(n, m) for n, m in (("k", 1), ("z", 15), ("e", 4), ("du0", 3))]
    qp, _ = qb.build(*syms)
    M = qp.matrices()
    F = ca.Function("F", syms, [M[n] for n in ("h", "g", "a", "lba", "uba")])
    H, grad, A, lba, uba = (np.asarray(v, float) for v in F(k, z, np.zeros(4), np.zeros(3)))
    solver = ca.conic("oracle", "qpoases", {"h": ca.Sparsity.dense(*H.shape), "a": ca.Sparsity.dense(*A.shape)},
                      {"printLevel": "none"})
    ref = np.asarray(solver(h=H, g=grad, a=A, lba=lba, uba=uba)["x"]).ravel()
    assert solver.stats()["success"]
    v = np.asarray(g.info["parts"]["qp"](k, z, np.zeros(4), np.zeros(3))).ravel()
    assert np.max(np.abs(v - ref)) < 1e-7 * max(1.0, np.max(np.abs(ref)))
    assert np.max(np.abs(v[:-2])) > 1e-3  # it does correct the swing
    # every row is named; the stability rows are where their name says
    rows = qp.row_slices()
    assert {"u_s_floor", "N_A_floor", "N_B_floor", "jerk_0", "safety_slack"} <= set(rows)
    us = rows["u_s_floor"]
    assert np.all(A[us] @ v >= lba.ravel()[us] - 1e-9)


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
        GeneratedSettings(horizon=24, blocks=(2, 2, 19))
    with pytest.raises(SwingfreeError, match="GeneratedSettings.row_every"):
        GeneratedSettings(row_every=5)
    with pytest.raises(SwingfreeError, match="IPMSettings.iterations"):
        IPMSettings(iterations=0)
    with pytest.raises(SwingfreeError, match="GeneratedSettings.w_end"):
        GeneratedSettings(w_end=-1.0)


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
