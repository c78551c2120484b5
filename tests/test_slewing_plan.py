"""Planning slewing lifts (issue 20, part 5): the motions, the OCP's point function against the model, the
layout, the failure statuses, the plan itself re-simulated, and the over-side chart rows (part 6)."""

import functools
import math
from dataclasses import replace

import numpy as np
import pytest

from swingfree.chart import HYDRAULIC_SHARE, TIPPING_SHARE, hydraulic_capacity, machine_hydraulics
from swingfree.chart import tipping_load as planar_tipping_load
from swingfree.errors import ProblemError, SwingfreeError
from swingfree.plan.result import PlanStatus
from swingfree.plan.settings import SolverOptions
from swingfree.problem import load_problem, problem_from_dict
from swingfree.slewing import kinematics as kin3
from swingfree.slewing.motion import CubicSplineMotion, JointQuinticMotion
from swingfree.slewing.ocp import NA, NP, NX, ROW_NAMES, Layout, SlewingPlanSettings, point_function
from swingfree.slewing.plan import ResimSummary, baseline_motion, binding, joint_targets, plan_slewing
from swingfree.slewing.rating import slewed_rating, static_stability
from swingfree.slewing.simulate import simulate_slewing, slewing_model

from .test_problem_cli import ROOT

PLAN = ROOT / "problems" / "slewing_plan.toml"
#: the tests' planner: interpreted derivatives (no compile on a fresh CI machine; ~9 s a solve instead of ~4)
TEST_SETTINGS = SlewingPlanSettings(N=30, solver=SolverOptions(max_iter=300, compiled=False))


def test_joint_quintic_motion_rests_at_both_ends_and_its_closed_form_is_its_samples():
    qa0, qaf = np.array([0.8, -1.5, 3.0, 0.0]), np.array([0.6, -1.2, 2.4, 1.57])
    m = JointQuinticMotion(qa0, qaf, 8.0)
    ts = np.array([-1.0, 0.0, 2.3, 4.0, 7.9, 8.0, 9.0])
    q, qd, qdd = m.evaluate(ts)
    assert np.allclose(q[:2], qa0) and np.allclose(q[-2:], qaf)
    assert np.allclose(qd[[0, 1, -2, -1]], 0.0) and np.allclose(qdd[[0, 1, -2, -1]], 0.0)
    assert np.allclose(q[3], 0.5 * (qa0 + qaf))                       # a quintic is symmetric about its middle
    for t, row in zip(ts, q):
        assert np.allclose(np.asarray(m.symbolic(t)[0]).ravel(), row, atol=1e-14)
    with pytest.raises(SwingfreeError, match="t_f > 0"):
        JointQuinticMotion(qa0, qaf, 0.0)


def test_cubic_spline_motion_is_c2_its_rates_are_its_derivatives_and_it_rests_after_t_f():
    rng = np.random.default_rng(3)
    n, t_f = 8, 4.0
    us = rng.normal(size=(n, NA))
    x0 = np.r_[rng.normal(size=NA), np.zeros(2 * NA)]
    m = CubicSplineMotion(np.tile(x0, (n + 1, 1)), us, t_f)     # only node 0 and the jerks define it
    ts = np.linspace(0.01, t_f - 0.01, 57)
    q, qd, qdd = m.evaluate(ts)
    eps = 1e-6
    qp, qdp, _ = m.evaluate(ts + eps)
    qm, qdm, _ = m.evaluate(ts - eps)
    assert np.allclose((qp - qm) / (2 * eps), qd, atol=1e-7)
    assert np.allclose((qdp - qdm) / (2 * eps), qdd, atol=1e-7)
    nodes = np.arange(1, n) * t_f / n                                 # continuity of q, qd, qdd at the nodes
    for a, b in zip(m.evaluate(nodes - 1e-9), m.evaluate(nodes + 1e-9)):
        assert np.max(np.abs(a - b)) < 1e-7
    for t, row in zip(ts, q):
        assert np.allclose(np.asarray(m.symbolic(t)[0]).ravel(), row, atol=1e-12)
    after = m.evaluate([t_f + 0.5])
    assert np.allclose(after[0], m.xs[-1][:NA]) and np.allclose(after[1], 0) and np.allclose(after[2], 0)


def test_a_shaped_joint_quintic_is_the_sum_of_its_delayed_copies_and_ends_at_t_f(problem):
    """The shaper peers: sum_i A_i q(t - t_i) of the quintic shortened by the shaper, rest to rest in t_f."""
    zv = baseline_motion(problem, "ZV")
    half = math.pi / math.sqrt(problem.model.params.g / problem.model.params.L6x)
    assert zv.delays == (0.0, pytest.approx(half)) and zv.amplitudes == (0.5, 0.5)
    qa0, qaf = joint_targets(problem)
    ref = JointQuinticMotion(qa0, qaf, problem.t_f - half)
    ts = np.linspace(0.0, problem.t_f + 1.0, 61)
    for got, a, b in zip(zv.evaluate(ts), ref.evaluate(ts), ref.evaluate(ts - half)):
        assert np.allclose(got, 0.5 * a + 0.5 * b, atol=1e-13)
    q, qd, qdd = zv.evaluate([problem.t_f])
    assert np.allclose(q, qaf) and np.allclose(qd, 0) and np.allclose(qdd, 0)
    assert np.allclose(np.asarray(zv.symbolic(3.3)[1]).ravel(), zv.evaluate([3.3])[1][0], atol=1e-13)
    with pytest.raises(SwingfreeError, match="longer than t_f"):
        baseline_motion(replace(problem, t_f=2.0), "ZVD")


@pytest.mark.parametrize("change, message", [
    ({"N": 1}, r"SlewingPlanSettings.N must be a whole number >= 2"),
    ({"scheme": "gauss"}, r"SlewingPlanSettings.scheme must be 'radau' or 'legendre'"),
    ({"joint_speed": 0.0}, r"SlewingPlanSettings.joint_speed must be a finite number > 0"),
    ({"min_tyre_force": -1.0}, r"SlewingPlanSettings.min_tyre_force must be a finite number >= 0"),
])
def test_bad_planner_settings_name_the_field(change, message):
    with pytest.raises(SwingfreeError, match=message):
        SlewingPlanSettings(**change)


@pytest.fixture(scope="module")
def problem():
    return load_problem(PLAN)


@pytest.fixture(scope="module")
def model(problem):
    return slewing_model(problem)


def test_the_point_function_is_the_model_on_bilateral_tyres(model):
    """Independent oracle: with the passive accelerations of the model's own explicit right-hand side
    (``passive_outputs``, a 5x5 solve of the Kane form) the OCP's implicit residual vanishes, its u_s is the
    model's, and its stability rows are M_res - z M_ov of the model's per-edge moments (smoothing 0+)."""
    point = point_function(model, smoothing=1e-6)
    rng = np.random.default_rng(7)
    q_eq = model.equilibrium([0.7, -1.4, 2.8, 0.4])
    for _ in range(5):
        qa = np.array([0.7, -1.4, 2.8, 0.4]) + rng.uniform(-0.2, 0.2, NA)
        xp = np.r_[q_eq[list(kin3.PASSIVE)] + rng.uniform(-0.01, 0.01, NP) * [1, 20, 1, 1, 20],
                   rng.uniform(-0.1, 0.1, NP)]
        qad, qadd = rng.uniform(-0.3, 0.3, NA), rng.uniform(-0.3, 0.3, NA)
        a = np.asarray(model.passive_outputs(xp, qa, qad, qadd, np.ones(4))[0]).ravel()
        x = np.r_[qa, qad, qadd, xp]
        z = 0.9
        res, path, _, _, us, _ = (np.asarray(v).ravel() for v in point(x, a, rng.normal(size=NA),
                                                                       model.scenario_values, z))
        assert np.max(np.abs(res)) < 1e-9
        q, qd, qdd = (model.full_q(p, b) for p, b in ((xp[:NP], qa), (xp[NP:], qad), (a, qadd)))
        e = model.edge_stability(q, qd, qdd)
        assert us[0] == pytest.approx(e["us"].min(), rel=1e-9)
        assert np.allclose(path[:4], (e["m_res"] - z * e["m_ov"]) * 1e-5, rtol=1e-8, atol=1e-8)
        assert np.allclose(path[4:8], -model.support_forces(q, qd, unilateral=False) * 1e-5, rtol=1e-9)


def test_layout_packs_and_unpacks_and_names_every_row():
    lay = Layout.of(5, 3)
    rng = np.random.default_rng(0)
    sol = {"xs": rng.normal(size=(6, NX)), "ac": rng.normal(size=(15, NP)), "us": rng.normal(size=(5, NA)), "z": 1.1}
    back = lay.unpack(lay.pack(**sol))
    for key in ("xs", "ac", "us"):
        assert np.allclose(back[key], sol[key])
    assert back["z"] == 1.1
    assert lay.nw == 6 * NX + 5 * (3 * NP + NA) + 1
    assert lay.row_kind.size == 5 * (NX + 3 * NP + 3 * len(ROW_NAMES)) + NP


def test_binding_names_the_most_violated_row_and_its_time():
    kind = np.array([-1, -1, 0, 5, 9, 5, -1])
    times = np.array([0.1, 0.1, 0.2, 0.2, 0.2, 0.3, 8.0])
    assert binding(kind, np.zeros(7), times) == "none"
    assert binding(kind, np.array([0, 0, 0, 0.01, 0, 0.2, 0]), times) == "tyre-load-BR at t = 0.30 s (violation 0.2)"
    assert binding(kind, np.array([0, 0, 0, 0, 0, 0, 1e-3]), times).startswith("dynamics at t = 8.00 s")


def test_a_floor_above_the_ceiling_is_infeasible_without_a_solve(problem):
    p = replace(problem, plan=replace(problem.plan, u_min=1.5))
    plan = plan_slewing(p, TEST_SETTINGS)
    assert plan.status is PlanStatus.INFEASIBLE and plan.binding == "stability"
    assert "above the stability ceiling 1.3244" in plan.message and plan.motion is None
    with pytest.raises(SwingfreeError, match="not a slewing problem"):
        plan_slewing(load_problem(ROOT / "problems" / "paper_fig5b.toml"))


def test_the_issues_cell_is_infeasible_at_rest_naming_the_unloaded_tyre(problem):
    """2.5 t at 5 m slewed 90 deg: the right front tyre pulls at rest in the end pose (bilateral equilibrium),
    so no plan that keeps the four tyres down ends there: refused before a planner is built (a solve needs 250
    iterations to prove it), naming the tyre; the CLI's suggestion is the row's."""
    p = replace(problem, task=((5.0, 2.0, math.pi), (5.0, 0.0, math.pi)))
    plan = plan_slewing(p, TEST_SETTINGS)
    assert plan.status is PlanStatus.INFEASIBLE and plan.binding == "tyre-load-BR at t = 8.00 s (at rest)"
    assert "tyre BR carries -11.3 kN at rest in the end pose" in plan.message and plan.ceiling < 1.0
    assert "shorten the radius" in plan.suggestion


@functools.lru_cache(maxsize=1)
def slewing_plan():
    """The plan of problems/slewing_plan.toml with the tests' planner, solved once per test session."""
    return plan_slewing(load_problem(PLAN), TEST_SETTINGS)


@pytest.fixture(scope="module")
def planned():
    return slewing_plan()


def test_the_slewing_plan_is_swing_free_at_the_side_ceiling_and_beats_each_joints_quintic(problem, model, planned):
    """The issue's targets on the nearest feasible cell (problems/slewing_plan.toml), re-simulated on the
    unilateral 3-D simulator: residual spherical swing <= 0.01 deg, min u_s within 0.5 % of the ceiling (the
    over-side u_s at rest in the end pose), every tyre on the ground; the baseline swings and tips more."""
    assert planned.status is PlanStatus.SUCCESS, planned.message
    s = planned.resim_summary
    assert s.residual_swing_deg <= 0.01
    assert s.min_us_dyn >= 0.995 * planned.ceiling and s.critical_edge == "left"
    assert not s.liftoffs and planned.z <= planned.ceiling + 1e-9
    qa0, qaf = joint_targets(problem)
    assert np.allclose(planned.motion.evaluate([0.0])[0], qa0) and np.allclose(planned.motion.evaluate([9.0])[0], qaf)
    _, qd, qdd = planned.motion.evaluate(np.linspace(0, planned.t_f, 400))
    p = model.params
    assert np.abs(qd[:, 3]).max() <= p.slew_rate_max + 1e-6 and np.abs(qdd[:, 3]).max() <= p.slew_acc_max + 1e-6
    base = ResimSummary.of(simulate_slewing(model, baseline_motion(problem), planned.t_f + 3.0, x0=planned.x0))
    assert base.residual_swing_deg > 1.0 and base.min_us_dyn < s.min_us_dyn - 0.02
    # the best shaper peer (ZV) halves the residual swing, no more: joint-space shaping leaves the centrifugal
    # excitation (theta0_d^2) alone, and its shortened quintic lifts the rear right tyre
    zv = ResimSummary.of(simulate_slewing(model, baseline_motion(problem, "ZV"), planned.t_f + 3.0, x0=planned.x0))
    assert 0.1 < zv.residual_swing_deg < base.residual_swing_deg and zv.min_us_dyn < s.min_us_dyn


def test_the_over_side_rating_is_below_the_over_front_one(problem):
    """The chart's slewed rows (part 6) on the 3-D machine: at slew 0 its polygon's tipping load is the planar
    one (the front edge, the reduction), over the side (90 deg) and the rear (180 deg) the rated load is lower."""
    chart = problem_from_dict({"payload": {"mass": 2500.0, "sling_length": 1.5},
                               "chart": {"radii": [5.0], "heights": [1.0], "slew_deg": [0.0, 90.0, 180.0]}})
    assert chart.chart["slews"] == (0.0, math.pi / 2, math.pi)
    m3 = slewing_model(chart)
    qa = chart.model.inverse_kinematics(5.0, 0.0, math.pi)
    hyd, _ = hydraulic_capacity(chart.model, qa, machine_hydraulics(chart))
    front = slewed_rating(m3, qa, 0.0, hyd, TIPPING_SHARE, HYDRAULIC_SHARE)
    assert front["tipping_kg"] == pytest.approx(planar_tipping_load(chart.model, qa), rel=1e-9)
    assert front["tipping_edge"] == "front"
    side = slewed_rating(m3, qa, math.pi / 2, hyd, TIPPING_SHARE, HYDRAULIC_SHARE)
    rear = slewed_rating(m3, qa, math.pi, hyd, TIPPING_SHARE, HYDRAULIC_SHARE)
    assert side["tipping_edge"] == "left" and rear["tipping_edge"] == "rear"
    assert side["rated_static_kg"] < rear["rated_static_kg"] < front["rated_static_kg"]
    assert 1.0 < side["us_static_at_rated"] < 1 / TIPPING_SHARE
    qa_side = np.r_[qa, math.pi / 2]
    assert static_stability(m3, qa_side, side["tipping_kg"]) == pytest.approx(1.0, abs=1e-9)   # its definition


@pytest.mark.parametrize("value, message", [
    ("[200.0]", r"\[chart\] slew_deg = \[200.0\] is out of range"),
    ("[]", r"\[chart\] slew_deg = \[\] is out of range"),
    ("[0.0, 0.0]", r"\[chart\] slew_deg = \[0.0, 0.0\] is out of range"),
    ('"side"', r"\[chart\] slew_deg = 'side': wrong type"),
])
def test_bad_chart_slew_angles_name_the_field(value, message):
    import tomllib

    data = tomllib.loads(f"[payload]\nmass = 2500.0\n[chart]\nradii = [5.0]\nheights = [1.0]\nslew_deg = {value}\n")
    with pytest.raises(ProblemError, match=message):
        problem_from_dict(data)
